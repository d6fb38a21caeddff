"""The sweep runner: grid expansion, aggregation, backends, resume, failures, outputs.

One tiny sweep (2 x 2 grid of Kp, Kd; 2 ships; 1 s; TDC) is run once per
module in-process and reused; the other backends and the resume/interrupt
checks compare against it.  Ray is started once per module (num_cpus=1).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from acship.config import ConfigError, config_from_dict
from acship.engine.metrics import metrics_from_arrays
from acship.sweeps import sweep as sw
from acship.sweeps.sweep_plots import Table, auto_kinds

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "research" / "configs" / "case1_tdc.toml"
ABLATIONS = ROOT / "research" / "ablations"

TINY = """
name = "tiny"
base = "{base}"
ships = 2
seed = 3
metrics = ["rmse_x_all", "effort_all"]

[set]
"sim.duration" = 1.0
"disturbance.stochastic_windows" = [[0.0, 1.0]]
"disturbance.stochastic_delta" = [[0.3, 0.3, 0.3]]

[grid]
controller.kp = [1.0, 3.0]
"controller.kd" = [1.0, 3.0]
"""


def _write_sweep(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    base = os.path.relpath(CASE1, folder)  # the base path is relative to the sweep file
    p = folder / name
    p.write_text(text.replace("{base}", base))
    return p


def _rows(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _without_wall_time(out: Path) -> list[tuple]:
    """results.csv less its wall_time column, the one column that differs between runs."""
    rows = _rows(out)
    return [tuple((k, v) for k, v in r.items() if k != "wall_time") for r in rows]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    path = _write_sweep(folder, TINY)
    out = folder / "out"
    res = sw.run_sweep(sw.load_sweep(path), out)
    assert res["ran"] == 4 and res["failed"] == 0
    return path, out


# --------------------------------------------------------------------------
# The sweep file
# --------------------------------------------------------------------------

def test_grid_expansion_order_fixed_overrides_and_axis_tables(tmp_path):
    text = """
base = "{base}"
ships = 3
[set]
sim.duration = 2.0
[grid]
controller.kind = ["tdc", "actdc"]
controller.learner.actor_hidden = [[10], [20], [10, 10]]
[grid.mbar_fraction]
key = "controller.mbar"
values = [0.5, 2.0]
times = [25.8, 33.8, 2.76]
"""
    s = sw.load_sweep(_write_sweep(tmp_path, text))
    assert len(s.cells) == 2 * 3 * 2
    # first key slowest (itertools.product order)
    kinds = [c.overrides["controller.kind"] for c in s.cells]
    assert kinds == ["tdc"] * 6 + ["actdc"] * 6
    assert [c.overrides["controller.learner.actor_hidden"] for c in s.cells[:6:2]] == [[10], [20], [10, 10]]
    # 'times': value v sets the key to v * times, element-wise (study c: Mbar = f diag(M), D1)
    assert s.cells[1].overrides["controller.mbar"] == pytest.approx([51.6, 67.6, 5.52])
    assert s.cells[1].axes["mbar_fraction"] == 2.0
    assert all(c.overrides["sim.duration"] == 2.0 for c in s.cells)
    assert all(c.raw["batch"] == 3 and c.raw["seed"] == 0 for c in s.cells)
    assert s.columns == ["controller.kind", "controller.learner.actor_hidden", "mbar_fraction"]
    assert len({c.cell_id for c in s.cells}) == 12
    for c in s.cells:  # every cell's config is valid
        config_from_dict(c.raw)


def test_cells_crossed_with_grid_and_base_as_axis(tmp_path):
    rel2 = os.path.relpath(CASE1.with_name("case2_tdc.toml"), tmp_path)
    text = f"""
base = "{{base}}"
ships = 2
[grid]
base = ["{{base}}", "{rel2}"]
[[cells]]
label = "retuned"
set = {{ controller.kind = "tdc" }}
grid = {{ controller.kp = [1.0, 4.0] }}
[[cells]]
label = "learning"
set = {{ controller.kind = "actdc" }}
"""
    s = sw.load_sweep(_write_sweep(tmp_path, text))
    assert [(c.label, c.axes.get("controller.kp"), c.axes["base"]) for c in s.cells] == [
        ("retuned", 1.0, "case1_tdc"), ("retuned", 1.0, "case2_tdc"),
        ("retuned", 4.0, "case1_tdc"), ("retuned", 4.0, "case2_tdc"),
        ("learning", None, "case1_tdc"), ("learning", None, "case2_tdc")]
    assert s.cells[1].raw["controller"]["mbar"] == [0.5, 0.4, 0.6]  # case 2's own Mbar (D12)
    assert s.columns == ["label", "controller.kind", "controller.kp", "base"]


@pytest.mark.parametrize("text, match", [
    ("base = '{base}'\nshipz = 2", "unknown key 'shipz'"),
    ("ships = 2", "'base'"),
    ("base = '{base}'\nships = 0", "ships"),
    ("base = '{base}'\n[grid]\ncontroller.kp = []", "grid.controller.kp"),
    ("base = '{base}'\n[set]\nbatch = 4", "'ships' sets the batch"),
    ("base = '{base}'\n[[cells]]\ncontroller.kp = 2", "put config overrides under 'set'"),
    ("base = '{base}'\n[[plots]]\nkind = 'pie'", "plots\\[0\\].kind"),
    ("base = 'nowhere.toml'", "does not exist"),
])
def test_bad_sweep_file_names_the_field(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        sw.load_sweep(_write_sweep(tmp_path, text))


def test_command_line_overrides_apply_to_every_cell_last(tmp_path):
    s = sw.load_sweep(_write_sweep(tmp_path, TINY), ["sim.duration=0.5", "controller.velocity='measured'"],
                      ships=5)
    assert all(c.raw["sim"]["duration"] == 0.5 and c.raw["controller"]["velocity"] == "measured"
               and c.raw["batch"] == 5 for c in s.cells)
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        sw.load_sweep(s.path, ["sim.duration"])
    with pytest.raises(ConfigError, match="same config"):  # setting a grid key collapses the grid
        sw.load_sweep(s.path, ["controller.kp=7"])


def test_cell_id_follows_the_cell_config(tmp_path):
    a = sw.load_sweep(_write_sweep(tmp_path, TINY))
    b = sw.load_sweep(_write_sweep(tmp_path, TINY.replace("seed = 3", "seed = 4"), "other.toml"))
    assert [c.cell_id for c in a.cells] == [c.cell_id for c in sw.load_sweep(a.path).cells]  # stable
    assert not {c.cell_id for c in a.cells} & {c.cell_id for c in b.cells}  # a new seed is a new cell
    assert a.cells[0].cell_id.startswith("kp=1.0_kd=1.0-")


# --------------------------------------------------------------------------
# Aggregation
# --------------------------------------------------------------------------

def test_aggregation_against_hand_computed_example():
    # ships: 1, 2, 4, 5 and one diverged (NaN).  n = 4, mean = 12 / 4 = 3,
    # std (ddof 1) = sqrt((4 + 1 + 1 + 4) / 3) = sqrt(10 / 3) = 1.8257418584,
    # t_{0.975, 3} = 3.1824463053 (tables: 3.182), half width = t std / sqrt(4)
    # = 3.1824463053 * 1.8257418584 / 2 = 5.8103254 / 2 = 2.9051627
    per_ship = {"m": np.array([1.0, 2.0, 4.0, 5.0, np.nan])}
    s = sw.cell_summary(per_ship, ["m", "absent"])["m"]
    assert s["n"] == 4
    assert s["mean"] == pytest.approx(3.0, abs=1e-12)
    assert s["std"] == pytest.approx(math.sqrt(10 / 3), rel=1e-12)
    half = 3.182446305284263 * math.sqrt(10 / 3) / 2
    assert half == pytest.approx(2.9051627, abs=1e-7)
    assert (s["ci_low"], s["ci_high"]) == pytest.approx((3 - half, 3 + half), rel=1e-10)

    cell = sw.Cell(0, "", CASE1, {"controller.kp": [2.0, 2.0, 2.0]}, {"controller.kp": [2.0, 2.0, 2.0]})
    cell.cell_id = "c0"
    rec = {"status": "ok", "columns": sw._columns_of(cell, None, ["controller.kp"]), "ships": 5, "diverged": 1,
           "wall_time": 0.5, "summary": sw.cell_summary(per_ship, ["m", "absent"])}
    rows = sw.cell_rows(cell, rec, ["controller.kp"])
    assert rows[0]["controller.kp"] == "2.0"  # [2, 2, 2] is written as the scalar it broadcasts from
    assert (rows[0]["mean"], rows[0]["n"], rows[0]["ships"], rows[0]["diverged"]) == ("3.0", "4", "5", "1")
    assert float(rows[0]["ci_high"]) == pytest.approx(3 + half, rel=1e-12)
    assert rows[1]["metric"] == "absent" and rows[1]["status"] == "missing" and rows[1]["mean"] == ""


def test_position_rmse_is_combined_over_x_and_y():
    # rmse_pos^2 = mean(e_x^2 + e_y^2) = rmse_x^2 + rmse_y^2: 3, 4 -> 5
    out = sw.derived_metrics({"rmse_x_all": np.array([3.0]), "rmse_y_all": np.array([4.0])})
    assert out["rmse_pos_all"][0] == pytest.approx(5.0)


def test_learner_metrics_from_arrays():
    """critic/actor inner steps per control step, actor saturation, diverged fraction, by hand."""
    from types import SimpleNamespace

    arrays = {"n_critic_steps": np.array([[3.0, 5.0], [1.0, np.nan]]),
              "n_actor_steps": np.array([[70.0, 2.0], [10.0, np.nan]]),
              "u_ac": np.array([[[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[0.0, 0.0, -1.95], [np.nan] * 3]]),
              "diverged_step": np.array([-1, 1])}
    from acship.control.actdc import ACTDCController

    def saturation(learner):  # the controller's own derived metric (Controller.derived_metrics)
        return ACTDCController.derived_metrics(SimpleNamespace(controller=SimpleNamespace(learner=learner)), arrays)

    learner = SimpleNamespace(actor="network", action_scale=2.0)  # saturated: |u_AC| > 0.95 * 2 = 1.9
    out = {**sw.derived_metrics({}, arrays), **saturation(learner)}
    assert out["critic_steps_mean"][0] == pytest.approx(2.0) and np.isnan(out["critic_steps_mean"][1])
    assert out["actor_steps_mean"][0] == pytest.approx(40.0)
    assert out["actor_saturation"][0] == pytest.approx(2 / 6) and np.isnan(out["actor_saturation"][1])
    assert list(out["diverged_frac"]) == [0.0, 1.0]
    assert "actor_saturation" not in saturation(SimpleNamespace(actor="fixed-pd", action_scale=2.0))


def test_paired_delta_rows_against_the_baseline_cell(tmp_path):
    text = TINY.replace("[grid]", """[baseline]
match = { controller.kp = 1.0 }
[grid]""")
    s = sw.load_sweep(_write_sweep(tmp_path, text))
    assert s.baseline == {"match": {"controller.kp": 1.0}, "by": ["controller.kd"]}
    wr = sw.SweepWriter(tmp_path / "out", s)
    ship_values = {(1.0, 1.0): [1.0, 2.0, 3.0], (3.0, 1.0): [2.0, 4.0, 3.0],
                   (1.0, 3.0): [0.0, 0.0, 0.0], (3.0, 3.0): [1.0, np.nan, 5.0]}
    for c in s.cells:
        kp, kd = c.axes["controller.kp"], c.axes["controller.kd"]
        per_ship = {"rmse_x_all": np.array(ship_values[(kp, kd)])}
        wr.records[c.cell_id] = {"status": "ok", "columns": sw._columns_of(c, None, s.columns), "ships": 3,
                                 "diverged": 0, "wall_time": 0.1, "summary": sw.cell_summary(per_ship, s.metrics),
                                 "per_ship": sw._ship_values(per_ship, s.metrics)}
    (tmp_path / "out").mkdir()
    rows = [r for r in wr.write_tables() if r["metric"] == "delta_rmse_x_all"]
    assert len(rows) == 2  # the two kp = 3 cells; a baseline has no delta against itself
    by_kd = {r["controller.kd"]: r for r in rows}
    # kd = 1: differences 1, 2, 0 -> mean 1, std 1, half width t_{0.975,2} / sqrt(3) = 4.3026527 / 1.7320508
    r = by_kd["1.0"]
    assert float(r["mean"]) == pytest.approx(1.0) and float(r["std"]) == pytest.approx(1.0)
    assert float(r["ci_high"]) - 1.0 == pytest.approx(2.4841377, abs=1e-6)
    assert r["baseline"] == s.cells[0].cell_id  # (kp 1, kd 1): the first cell (kd varies fastest)
    # kd = 3: differences 1, NaN, 5 -> the ship that diverged in one cell is left out: n = 2, mean 3
    assert (by_kd["3.0"]["n"], float(by_kd["3.0"]["mean"])) == ("2", 3.0)
    header = (tmp_path / "out" / "results.csv").read_text().splitlines()[0]
    assert header.endswith(",wall_time,baseline")


# --------------------------------------------------------------------------
# A real sweep
# --------------------------------------------------------------------------

def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_results_match_an_independent_recomputation(tiny):
    """results.csv against metrics_from_arrays (numpy) on each cell's trajectory and scipy's t interval."""
    _, out = tiny
    rows = _rows(out)
    assert len(rows) == 4 * 2
    assert [r["controller.kp"] for r in rows[::2]] == ["1.0", "1.0", "3.0", "3.0"]
    assert [r["controller.kd"] for r in rows[::2]] == ["1.0", "3.0", "1.0", "3.0"]
    for r in rows:
        d = out / "cells" / r["cell"]
        assert (d / "done.json").is_file() and (d / "config.toml").is_file()
        z = np.load(d / "trajectory.npz")
        e = z["eta_d"][:, None, :] - z["eta"]  # format version 2: the path once, (S, 3) (acship.io.lean)
        e[..., 2] = _wrap(e[..., 2])
        per_ship = metrics_from_arrays(z["t"], e, z["U"], 0.02, 5.0)[r["metric"]]
        assert per_ship.shape == (2,) and per_ship[0] != per_ship[1]  # the ships differ (own noise)
        lo, hi = stats.t.interval(0.95, 1, loc=per_ship.mean(), scale=per_ship.std(ddof=1) / math.sqrt(2))
        assert float(r["mean"]) == pytest.approx(per_ship.mean(), rel=1e-9)
        assert float(r["std"]) == pytest.approx(per_ship.std(ddof=1), rel=1e-9)
        assert (float(r["ci_low"]), float(r["ci_high"])) == pytest.approx((lo, hi), rel=1e-9)
        assert (r["n"], r["ships"], r["diverged"], r["status"]) == ("2", "2", "0", "ok")
        assert float(r["wall_time"]) > 0
        # the columns are what the cell ran: its resolved config (D12 gains broadcast to 3 axes)
        cfg = tomllib.loads((d / "config.toml").read_text())
        assert cfg["controller"]["kp"] == [float(r["controller.kp"])] * 3
        assert cfg["controller"]["kd"] == [float(r["controller.kd"])] * 3
        assert cfg["batch"] == 2 and cfg["seed"] == 3 and cfg["sim"]["duration"] == 1.0


def test_plots_follow_the_grid_shape(tiny):
    _, out = tiny
    names = sorted(p.name for p in (out / "plots").iterdir())
    assert names == ["heatmap_effort_all.png", "heatmap_rmse_x_all.png", "lines_effort_all.png",
                     "lines_rmse_x_all.png"]
    assert (out / "plots" / names[0]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    def table(values: dict) -> Table:
        cols = list(values)
        n = len(next(iter(values.values())))
        rows = [{"cell": f"c{i}", "metric": "m", "mean": "1", "ci_low": "0", "ci_high": "2",
                 **{k: values[k][i] for k in cols}} for i in range(n)]
        return Table(rows, cols)

    assert auto_kinds(table({"rule": ["paper", "backprop"]})) == [("bars", "rule", None)]
    assert auto_kinds(table({"scale": ["0.0", "1.0", "4.0"]})) == [("lines", "scale", None)]
    assert auto_kinds(table({"kind": ["tdc", "tdc", "actdc", "actdc"], "f": ["0.1", "1.0", "0.1", "1.0"]})) == [
        ("heatmap", "f", "kind"), ("lines", "f", "kind")]
    assert auto_kinds(table({"a": ["x", "x", "y"], "b": ["p", "q", "p"]})) == [("bars", None, None)]  # no grid


def test_tensorboard_hparams_hold_columns_and_final_metrics(tiny):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    _, out = tiny
    r = _rows(out)[0]
    acc = EventAccumulator(str(out / "tensorboard" / r["cell"]))
    acc.Reload()
    assert acc.Scalars("sweep/rmse_x_all")[0].value == pytest.approx(float(r["mean"]), rel=1e-6)
    content = acc.PluginTagToContent("hparams")
    info = None
    for blob in content.values():
        data = plugin_data_pb2.HParamsPluginData.FromString(blob)
        if data.HasField("session_start_info"):
            info = data.session_start_info
    assert info is not None
    assert info.hparams["controller.kp"].number_value == 1.0
    assert info.hparams["cell"].string_value == r["cell"]


@pytest.mark.slow
def test_local_processes_give_the_same_results(tiny, tmp_path):
    path, out = tiny
    res = sw.run_sweep(sw.load_sweep(path), tmp_path / "jobs", jobs=2, plots=False)
    assert res["ran"] == 4
    assert _without_wall_time(tmp_path / "jobs") == _without_wall_time(out)


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'acship[ray]')")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)  # one worker: one torch import
    yield ray
    ray.shutdown()


@pytest.mark.ray
@pytest.mark.slow
def test_ray_backend_gives_the_same_results(tiny, tmp_path, ray_local):
    path, out = tiny
    res = sw.run_sweep(sw.load_sweep(path), tmp_path / "ray", backend="ray", plots=False)
    assert res["ran"] == 4 and res["failed"] == 0
    assert _without_wall_time(tmp_path / "ray") == _without_wall_time(out)
    assert ray_local.is_initialized()  # an instance the sweep did not start is left running


# --------------------------------------------------------------------------
# Crash safety
# --------------------------------------------------------------------------

def _count_calls(monkeypatch) -> list:
    called = []
    real = sw.run_cell

    def counting(payload):
        called.append(payload["cell_id"])
        return real(payload)

    monkeypatch.setattr(sw, "run_cell", counting)
    return called


def test_resume_finishes_only_the_missing_cells(tiny, tmp_path, monkeypatch):
    path, out = tiny
    killed = tmp_path / "killed"
    shutil.copytree(out, killed)
    rows0 = _rows(out)
    ids = list(dict.fromkeys(r["cell"] for r in rows0))
    # cell 1: killed after its files, before its done-marker
    (killed / "cells" / ids[1] / "done.json").unlink()
    # cell 3: killed mid-way (SIGKILL): one file written, a temporary file left behind
    d3 = killed / "cells" / ids[3]
    (d3 / "done.json").unlink()
    (d3 / "metrics.json").unlink()
    (d3 / ".metrics.json.x1y2.tmp").write_bytes(b"half")

    with pytest.raises(RuntimeError, match="--resume"):  # a sweep folder is never overwritten silently
        sw.run_sweep(sw.load_sweep(path), killed, plots=False)

    called = _count_calls(monkeypatch)
    res = sw.run_sweep(sw.load_sweep(path), killed, resume=True, plots=False)
    assert sorted(called) == sorted([ids[1], ids[3]])
    assert (res["ran"], res["skipped"]) == (2, 2)
    assert _without_wall_time(killed) == _without_wall_time(out)
    kept = {r["cell"]: r["wall_time"] for r in _rows(killed)}
    assert kept[ids[0]] == next(r["wall_time"] for r in rows0 if r["cell"] == ids[0])  # not rerun
    assert not list(killed.rglob("*.tmp"))
    assert (d3 / "metrics.json").is_file() and (d3 / "done.json").is_file()


def test_interrupt_leaves_no_half_written_file(tiny, tmp_path, monkeypatch):
    """Ctrl-C while the second cell's files are being written: every file on disk is whole,
    the interrupted cell has no done-marker, and --resume completes the sweep."""
    path, out = tiny
    real_replace = os.replace
    seen = []

    def replace(src, dst):
        if str(dst).endswith("metrics.json"):
            seen.append(dst)
            if len(seen) == 2:
                raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    target = tmp_path / "int"
    with pytest.raises(KeyboardInterrupt):
        sw.run_sweep(sw.load_sweep(path), target, plots=False)
    monkeypatch.setattr(os, "replace", real_replace)
    assert not list(target.rglob("*.tmp")) and not list(target.rglob(".tmp-*"))
    done = sorted(p.parent.name for p in target.rglob("done.json"))
    assert len(done) == 1
    interrupted = Path(seen[1]).parent
    assert (interrupted / "trajectory.npz").is_file() and not (interrupted / "metrics.json").exists()
    np.load(interrupted / "trajectory.npz")["eta"]  # whole, loadable
    for f in target.rglob("*.json"):
        json.loads(f.read_text())  # every JSON file parses
    res = sw.run_sweep(sw.load_sweep(path), target, resume=True, plots=False)
    assert (res["ran"], res["skipped"]) == (3, 1)
    assert _without_wall_time(target) == _without_wall_time(out)


def test_a_failing_cell_is_reported_and_the_others_complete(tmp_path, monkeypatch):
    """Two invalid overrides (caught at load, never dispatched) and one cell whose run raises
    (caught in the worker); the two good cells complete."""
    import acship.engine.runner
    from acship.cli import main

    real = acship.engine.runner.simulate

    def simulate(cfg, *a, **k):
        if cfg.controller.kp[0] == 5.0:
            raise FloatingPointError("overflow in the plant")
        return real(cfg, *a, **k)

    monkeypatch.setattr(acship.engine.runner, "simulate", simulate)
    text = TINY.split("[grid]")[0] + """
[[cells]]
label = "ok-low"
set = { controller.kp = 1.0 }
[[cells]]
label = "bad-choice"
set = { controller.velocity = "sideways" }
[[cells]]
label = "bad-range"
set = { controller.mbar = [1.0, -1.0, 1.0] }
[[cells]]
label = "run-fails"
set = { controller.kp = 5.0 }
[[cells]]
label = "ok-high"
set = { controller.kp = 3.0 }
"""
    path = _write_sweep(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 1  # some cells failed: non-zero exit
    rows = _rows(out)
    assert len(rows) == 5 * 2
    status = {r["label"]: (r["status"], r["error"]) for r in rows}
    assert status["ok-low"] == ("ok", "") and status["ok-high"] == ("ok", "")
    assert status["bad-choice"][0] == "failed"
    assert "controller.velocity" in status["bad-choice"][1] and "'measured'" in status["bad-choice"][1]
    assert status["bad-range"][0] == "failed" and "controller.mbar[1]" in status["bad-range"][1]
    assert status["run-fails"] == ("failed", "FloatingPointError: overflow in the plant")
    errors = json.loads((out / "errors.json").read_text())
    assert sorted(e["label"] for e in errors) == ["bad-choice", "bad-range", "run-fails"]
    assert "Traceback" in next(e for e in errors if e["label"] == "run-fails")["traceback"]
    assert sorted(p.parent.name.split("-")[0] for p in out.rglob("done.json")) == ["ok", "ok"]
    # the resolved config fills a column a cell does not set: kp of a bad cell is the base's 2.0
    assert {r["label"]: r["controller.kp"] for r in rows}["bad-choice"] == "2.0"
    assert (out / "cells" / next(r["cell"] for r in rows if r["label"] == "run-fails") / "error.json").is_file()


# --------------------------------------------------------------------------
# The studies' sweep files
# --------------------------------------------------------------------------

def test_every_study_file_expands_to_valid_configs():
    files = sorted(ABLATIONS.glob("*.toml"))
    assert len(files) >= 9
    for f in files:
        s = sw.load_sweep(f)
        assert s.ships >= 16, f.name  # sized for clear intervals
        for c in s.cells:
            assert sw._pre_validate(c) is None, (f.name, c.cell_id, sw._pre_validate(c))


def test_parallel_dispatch_sends_the_kernels_unsupported_cells_first():
    """Issue 13 (the ablation set's wall time): with --jobs > 1 the cells the fused kernel cannot
    run (here weight_renorm and a two-layer actor, the generic autograd path) are dispatched
    before the kernel's cells, in the sweep's order otherwise."""
    from acship.config.load import load_raw, merge

    raw = load_raw("research/configs/case1_actdc.toml")
    cfg0 = config_from_dict(merge(raw, {}))
    fused = {"cell_id": "fused", "raw": dict(raw)}
    slow1 = {"cell_id": "renorm", "raw": merge(raw, {"controller": {"learner": {"weight_renorm": True}}})}
    slow2 = {"cell_id": "two-layer", "raw": merge(raw, {"controller": {"learner": {"actor_hidden": [10, 10]}}})}
    tdc = {"cell_id": "tdc", "raw": merge(raw, {"controller": {"kind": "tdc"}})}
    assert cfg0.controller.kind == "actdc"
    order = [p["cell_id"] for p in sw._slow_first([fused, slow1, tdc, slow2])]
    assert order == ["renorm", "two-layer", "fused", "tdc"]
