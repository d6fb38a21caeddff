"""Edges of the study commands: a sweep's baseline warning, plain progress lines of ``acship
reproduce`` off a terminal, and ``acship rl train --force`` writing beside the old run."""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path

import pytest

from acship.cli import main
from acship.sweeps import sweep as sw

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "research" / "configs" / "case1_tdc.toml"
LEARN1 = ROOT / "research" / "learning" / "rl_case1.toml"
HAS_RL = all(importlib.util.find_spec(m) is not None for m in ("gymnasium", "stable_baselines3"))

# 2 x 2 cells of TDC, 2 ships, 1 s (the fused kernel: milliseconds a cell)
SWEEP = """
name = "edges"
base = "{base}"
ships = 2
seed = 3
metrics = ["rmse_x_all", "effort_all"]

[set]
"sim.duration" = 1.0
"record.trajectories" = false

[grid]
controller.kp = [3.0, 1.0]
"controller.kd" = [1.0, 3.0]

[baseline]
match = {{ controller.kp = 1.0 }}
by = {by}
"""
WARNING = "acship sweep: warning: [baseline]"
CELL_LINE = re.compile(r"^acship sweep: \[(\d+)/(\d+)\] \S+ ok ")


def _sweep(tmp_path: Path, by: str) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP.format(base=os.path.relpath(CASE1, tmp_path), by=by))
    return p


def test_baseline_warning_fires_once_and_only_after_every_cell_finished(tmp_path, capsys):
    # by = the axis the baseline fixes: no cell has a baseline with its own kp -> nothing pairs
    s = sw.load_sweep(_sweep(tmp_path, '["controller.kp"]'))
    res = sw.run_sweep(s, tmp_path / "out", plots=False)
    assert res["failed"] == 0 and not [r for r in res["rows"] if r["metric"].startswith("delta_")]
    lines = capsys.readouterr().err.splitlines()
    warn = [i for i, line in enumerate(lines) if line.startswith(WARNING)]
    done = [i for i, line in enumerate(lines) if CELL_LINE.match(line)]
    assert len(done) == 4, lines
    assert len(warn) == 1, lines
    assert warn[0] > max(done), lines   # after the last cell (the baseline cells run last here)


def test_baseline_cells_that_finish_last_pair_without_a_warning(tmp_path, capsys):
    # the two baseline cells (kp = 1) are the last two of the plan: the live tables written after
    # the first two cells have no delta rows yet, which is no reason to warn
    s = sw.load_sweep(_sweep(tmp_path, '["controller.kd"]'))
    assert [c.axes["controller.kp"] for c in s.cells] == [3.0, 3.0, 1.0, 1.0]
    res = sw.run_sweep(s, tmp_path / "out", plots=False)
    deltas = [r for r in res["rows"] if r["metric"] == "delta_rmse_x_all"]
    assert len(deltas) == 2 and all(r["baseline"] for r in deltas)
    err = capsys.readouterr().err
    assert WARNING not in err, err


@pytest.mark.slow   # a whole (quick) reproduce: about 15 s
def test_reproduce_prints_plain_progress_lines_off_a_terminal(tmp_path, capsys, monkeypatch):
    from acship import logs
    from acship.studies.reproduce import study as rp

    monkeypatch.setattr(rp, "QUICK_DURATION", 6.0)          # --quick with 6 s episodes (t >= 5 s keeps samples)
    monkeypatch.setattr(logs.PlainProgress, "EVERY", 0.0)   # a line at every update
    n = len(rp.plan_runs(2, 0, "cpu", True))
    # capsys: stdout and stderr are not terminals
    assert main(["reproduce", "--quick", "--ships", "2", "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and "\x1b[" not in err, "a redrawn bar off a terminal"
    prog = [line for line in err.splitlines() if line.startswith("acship reproduce: ")]
    pat = re.compile(rf"^acship reproduce: (\d+)/{n} runs \((\d+) %\), \d+ s, case\d/\w+, 2 ships$")
    counts = [int(m.group(1)) for line in prog if (m := pat.match(line))]
    assert len(counts) == len(prog), prog
    # one line per finished run (EVERY = 0), then the closing line repeats the last count
    assert counts[:n] == list(range(1, n + 1)) and set(counts[n:]) <= {n}, prog


needs_rl = pytest.mark.skipif(not HAS_RL, reason="needs the [rl] extra (gymnasium, stable-baselines3)")
PPO = ["rl", "train", str(LEARN1), "--algo", "ppo", "--mode", "residual", "--envs", "2", "--seed", "1",
       "--set", "sim.duration=0.5", "--set", "rl.ppo.n_steps=32", "--set", "rl.ppo.batch_size=32",
       "--set", "rl.checkpoint_every=64", "--no-progress"]


@needs_rl
@pytest.mark.slow
def test_rl_train_force_writes_beside_the_old_run_and_swaps_only_when_complete(tmp_path, capsys, monkeypatch):
    import tomllib

    from acship.rl import train as rt

    out = tmp_path / "run"
    assert main([*PPO, "--steps", "128", "--out", str(out)]) == 0, capsys.readouterr().err
    old = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert Path("checkpoints/rl_model_128_steps.zip") in old

    # a --force run that fails part-way: the old run is whole, before and after, and nothing is left over
    seen = {}

    class Failing(rt.TrackingCallback):
        def _on_step(self) -> bool:
            seen["old config during the run"] = (out / "config.toml").read_bytes()
            seen["stages"] = [p for p in out.iterdir() if p.name.endswith(".tmp")]
            seen["staged"] = sorted(q.name for p in seen["stages"] for q in p.iterdir())
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(rt, "TrackingCallback", Failing)
    with pytest.raises(OSError):
        rt.train(str(LEARN1), out, algo="ppo", mode="residual", steps=64, envs=2, seed=2, force=True,
                 progress=False, overrides=["sim.duration=0.5", "rl.ppo.n_steps=32", "rl.ppo.batch_size=32"])
    assert seen["old config during the run"] == old[Path("config.toml")]
    assert len(seen["stages"]) == 1 and "config.toml" in seen["staged"], seen   # the new run, beside
    now = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert now == old
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]

    # the same --force run completing: the new run replaces the old one whole
    monkeypatch.undo()
    assert main([*PPO, "--steps", "64", "--seed", "2", "--out", str(out), "--force"]) == 0, capsys.readouterr().err
    names = {p.relative_to(out) for p in out.rglob("*") if p.is_file()}
    assert Path("checkpoints/rl_model_128_steps.zip") not in names   # the old run's checkpoint went with it
    assert Path("checkpoints/rl_model_64_steps.zip") in names and Path("model_final.zip") in names
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert tomllib.loads((out / "config.toml").read_text())["meta"]["seed"] == 2
    policy = tomllib.loads((out / "policy.toml").read_text())
    assert policy["controller"]["params"]["checkpoint"] == str((out / "model_final.zip").resolve())
    assert list((out / "tensorboard").glob("PPO_1/events.out.tfevents.*"))
