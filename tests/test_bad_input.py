"""Every bad input is rejected with one line: a table of bad inputs across config
files, ``--set``, command-line flags, weight files, sweep files and the Python API.

Each CLI row asserts exit status 2, exactly one line on stderr that matches the row's
pattern (naming the field or file and what is allowed), no traceback, and no output
written (the --out folder does not exist afterwards).  Each API row asserts a ConfigError
matching its pattern (and, where it has an output folder, that none was made).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from acship import load_config
from acship.cli import main
from acship.config import ConfigError, RunConfig, preset_path
from acship.engine.build import build_parts
from acship.engine.folders import run_to_folder
from acship.engine.runner import Runner, Simulation, simulate

CASE1 = str(preset_path("case1_tdc"))
ACTDC = str(preset_path("case1_actdc"))
SHORT = ["--set", "sim.duration=0.1", "--no-progress"]
DELTA = ["--set", "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"]


# --------------------------------------------------------------------------
# The inputs: (id, files to write {name: text | bytes | callable(dir)}, argv with {d} = the folder,
# pattern of the one stderr line)
# --------------------------------------------------------------------------

def cfg_text(body: str) -> str:
    return f'base = "{CASE1}"\n' + body


def npz(**arrays):
    def make(path: Path):
        with open(path, "wb") as f:
            np.savez(f, **arrays)
    return make


def trained_checkpoint(path: Path, hidden: int = 10):
    """A real checkpoint of the AC-TDC preset (1 ship), written by acship train."""
    out = path.parent / f"train_{hidden}"
    assert main(["train", ACTDC, "--episodes", "1", "--out", str(out), "--set", "sim.duration=0.04",
                 "--set", f"controller.learner.actor_hidden=[{hidden}]", "--no-progress"]) == 0
    path.write_bytes((out / "checkpoints" / "final.pt").read_bytes())


class NotAllowed:
    """A class torch.load(weights_only=True) refuses to unpickle."""


W_OK = {"W_a1": np.zeros((1, 12, 10)), "W_a2": np.zeros((1, 10, 3)), "W_c1": np.zeros((1, 15, 12)),
        "W_c2": np.zeros((1, 12, 1))}
SWEEP = 'name = "s"\nbase = "{base}"\nships = 2\n[set]\n"sim.duration" = 0.1\n[grid]\n"controller.kp" = [1.0, 2.0]\n'

CONFIG_FILES = [
    ("unknown top-level key", {"c.toml": cfg_text("speed = 3\n")}, ["simulate", "{d}/c.toml"],
     r"unknown key 'speed' in top level; allowed keys: name, seed"),
    ("unknown key in a section", {"c.toml": cfg_text("[sim]\ndtt = 0.1\n")}, ["simulate", "{d}/c.toml"],
     r"unknown key 'sim\.dtt' in sim; allowed keys: dt, duration"),
    ("wrong type", {"c.toml": cfg_text('[sim]\ndt = "fast"\n')}, ["simulate", "{d}/c.toml"],
     r"sim\.dt: expected a number, got 'fast'"),
    ("NaN float", {"c.toml": cfg_text("[sim]\nduration = nan\n")}, ["simulate", "{d}/c.toml"],
     r"sim\.duration: must be a finite number, got nan"),
    ("inf in stochastic_delta", {"c.toml": cfg_text(
        "[disturbance]\nstochastic_windows = [[1.0, 2.0]]\nstochastic_delta = [[inf, 0.3, 0.3]]\n")},
     ["simulate", "{d}/c.toml"], r"disturbance\.stochastic_delta\[0\]: expected three finite numbers >= 0"),
    ("negative window start", {"c.toml": cfg_text(
        "[disturbance]\nstochastic_windows = [[-1.0, 1.5]]\nstochastic_delta = [[0.3, 0.3, 0.3]]\n")},
     ["simulate", "{d}/c.toml"], r"disturbance\.stochastic_windows\[0\]: expected \[t0, t1\] with t0 >= 0"),
    ("window end inf", {"c.toml": cfg_text(
        "[disturbance]\ndeterministic_windows = [[0.0, inf]]\n")},
     ["simulate", "{d}/c.toml"], r"disturbance\.deterministic_windows\[0\]: expected \[t0, t1\] of two finite"),
    ("overlapping windows", {"c.toml": cfg_text(
        "[disturbance]\nstochastic_windows = [[0.0, 2.0], [1.0, 3.0]]\n"
        "stochastic_delta = [[0.3, 0.3, 0.3], [0.3, 0.3, 0.3]]\n")},
     ["simulate", "{d}/c.toml"], r"disturbance\.stochastic_windows: windows \[0\] = .* overlap; allowed: disjoint"),
    ("window backwards", {"c.toml": cfg_text("[disturbance]\ndeterministic_windows = [[3.0, 1.0]]\n")},
     ["simulate", "{d}/c.toml"], r"disturbance\.deterministic_windows\[0\]: expected \[t0, t1\] with t0 < t1"),
    ("base cycle", {"a.toml": 'base = "b.toml"\n', "b.toml": 'base = "a.toml"\n'}, ["simulate", "{d}/a.toml"],
     r"base = \.\.\. forms a cycle \(a\.toml -> b\.toml -> a\.toml\)"),
    ("base is itself", {"a.toml": 'base = "a.toml"\n'}, ["simulate", "{d}/a.toml"],
     r"a\.toml: base = \.\.\. forms a cycle"),
    ("base missing", {"a.toml": 'base = "nowhere.toml"\n'}, ["simulate", "{d}/a.toml"],
     r"base config \(of a\.toml\) '.*nowhere\.toml' does not exist"),
    ("config not UTF-8", {"c.toml": b"name = '\xff\xfe'\n"}, ["simulate", "{d}/c.toml"],
     r"config file '.*c\.toml' is not UTF-8 text \(byte 8\)"),
    ("config is a folder", {"sub/x.toml": "name = 'x'\n"}, ["simulate", "{d}/sub"],
     r"config file '.*sub' is a folder; expected a TOML file"),
    ("config missing", {}, ["simulate", "{d}/none.toml"], r"config file '.*none\.toml' does not exist"),
    ("config not TOML", {"c.toml": "sim = [unclosed\n"}, ["simulate", "{d}/c.toml"], r"c\.toml: not valid TOML"),
    ("unknown controller", {"c.toml": cfg_text('[controller]\nkind = "nope"\n')}, ["simulate", "{d}/c.toml"],
     r"controller\.kind: 'nope' is not allowed; allowed values: 'tdc', 'actdc'"),
    ("inertia not symmetric", {"c.toml": cfg_text(
        "[plant]\ninertia_matrix = [[25.8, 0, 0], [0, 33.8, 1.0], [0, 2.0, 2.76]]\n")},
     ["simulate", "{d}/c.toml"], r"plant\.inertia_matrix: must be symmetric"),
    ("unknown damping entry", {"c.toml": cfg_text("[plant.damping_coefficients]\nd12 = [1, 2, 3]\n")},
     ["simulate", "{d}/c.toml"], r"unknown key 'plant\.damping_coefficients\.d12'; allowed keys: d11, d22"),
    ("record.ships outside batch", {"c.toml": cfg_text("[record]\nships = [0, 7]\n")},
     ["simulate", "{d}/c.toml", "--batch", "2"], r"record\.ships: ship 7 is outside the batch \(batch = 2"),
    ("zero hidden units", {"c.toml": cfg_text("[controller.learner]\nactor_hidden = [0]\n")},
     ["simulate", "{d}/c.toml"], r"controller\.learner\.actor_hidden: expected a non-empty list of positive"),
    ("ekf without sensors", {"c.toml": cfg_text('[estimator]\nkind = "ekf"\n')}, ["simulate", "{d}/c.toml"],
     r"estimator\.kind = 'ekf' needs sensors\.enabled = true"),
    ("plugin missing", {"c.toml": cfg_text('plugins = ["nope.py"]\n')}, ["simulate", "{d}/c.toml"],
     r"plugins: '.*nope\.py' does not exist"),
    ("unknown path parameter", {"c.toml": cfg_text("[path.params]\nradius2 = 3.0\n")},
     ["simulate", "{d}/c.toml"], r"path\.params\.radius2"),
    ("params for a controller without", {"c.toml": cfg_text("[controller.params]\nki = 1.0\n")},
     ["simulate", "{d}/c.toml"], r"unknown key 'controller\.params\.ki' for controller 'tdc'"),
    ("estimator model scale", {"c.toml": cfg_text("[estimator.model]\ninertia_scale = -1.0\n")},
     ["simulate", "{d}/c.toml"], r"estimator\.model\.inertia_scale: -1\.0 is out of range; allowed \(0\.0, inf\]"),
]

SET_OVERRIDES = [
    ("--set without =", {}, ["simulate", CASE1, "--set", "controller.kp"],
     r"--set 'controller\.kp': expected KEY=VALUE"),
    ("--set zero dt", {}, ["simulate", CASE1, "--set", "sim.dt=0"],
     r"sim\.dt: 0\.0 is out of range; allowed \(0\.0, inf\]"),
    ("--set negative window", {}, ["simulate", CASE1, "--set", "disturbance.stochastic_windows=[[-1.0, 1.5]]", *DELTA],
     r"disturbance\.stochastic_windows\[0\]: expected \[t0, t1\] with t0 >= 0"),
    ("--set infinite window", {}, ["simulate", CASE1, "--set", "disturbance.stochastic_windows=[[0.0, inf]]", *DELTA],
     r"disturbance\.stochastic_windows\[0\]: expected \[t0, t1\] of two finite numbers"),
    ("--set wrong length", {}, ["simulate", CASE1, "--set", "controller.kp=[1, 2]"],
     r"controller\.kp: expected 3 values, got 2"),
    ("--set log.ship outside batch", {}, ["simulate", CASE1, "--set", "log.tensorboard=true", "--set", "log.ship=5"],
     r"log\.ship: 5 is out of range; allowed 0 \.\. 0 \(batch = 1\)"),
    ("--set unknown key", {}, ["simulate", CASE1, "--set", "sim.speed=1"], r"unknown key 'sim\.speed' in sim"),
    ("--set zeta above 1", {}, ["simulate", ACTDC, "--set", "controller.learner.zeta=5"],
     r"controller\.learner\.zeta: 5\.0 is out of range; allowed \(0\.0, 1\.0\]"),
    ("--set inf delta", {}, ["simulate", CASE1, "--set", "disturbance.stochastic_windows=[[1.0, 2.0]]",
                             "--set", "disturbance.stochastic_delta=[[0.3, inf, 0.3]]"],
     r"disturbance\.stochastic_delta\[0\]: expected three finite numbers"),
    ("--set non-table parent", {}, ["simulate", CASE1, "--set", "name.x=1"], r"--set name\.x: 'name' is not a table"),
]

FLAGS = [
    ("--batch 0", {}, ["simulate", CASE1, "--batch", "0"], r"batch: 0 is out of range; allowed \[1, inf\]"),
    ("--batch not a number", {}, ["simulate", CASE1, "--batch", "many"],
     r"argument --batch: invalid int value: 'many'"),
    ("--device unknown", {}, ["simulate", CASE1, "--device", "tpu"], r"argument --device: invalid choice: 'tpu'"),
    ("--out is a file", {"f.txt": "x"}, ["simulate", CASE1, "--out", "{d}/f.txt"],
     r"--out '.*f\.txt' is a file; expected a folder"),
    ("--out below a file", {"f.txt": "x"}, ["simulate", CASE1, "--out", "{d}/f.txt/run"],
     r"--out '.*f\.txt/run': '.*f\.txt' is a file, not a folder"),
    ("--seed negative", {}, ["simulate", CASE1, "--seed", "-1"], r"seed: -1 is out of range; allowed \[0, inf\]"),
    ("train --episodes 0", {}, ["train", ACTDC, "--episodes", "0"], r"--episodes: must be >= 1, got 0"),
    ("train a TDC", {}, ["train", CASE1, "--episodes", "1"], r"controller\.kind: train needs a learning controller"),
    ("evaluate --episodes 0", {"w.npz": npz(**W_OK)}, ["evaluate", ACTDC, "--weights", "{d}/w.npz", "--episodes", "0"],
     r"--episodes: must be >= 1, got 0"),
    ("sweep --jobs 0", {"s.toml": SWEEP}, ["sweep", "{d}/s.toml", "--jobs", "0"], r"--jobs: expected an integer >= 1"),
    ("reproduce --ships 1", {}, ["reproduce", "--ships", "1"], r"--ships: needs an integer >= 2"),
    ("missing config argument", {}, ["simulate"], r"the following arguments are required: config"),
    ("unknown command", {}, ["simulat", CASE1], r"argument (command|COMMAND): invalid choice: 'simulat'"),
]

WEIGHT_FILES = [
    ("npz without W_ arrays", {"w.npz": npz(k_global=np.int64(3))}, ["evaluate", ACTDC, "--weights", "{d}/w.npz"],
     r"--weights '.*w\.npz' holds no weight arrays \(W_a1, W_a2, W_c1, W_c2, \.\.\.\)"),
    ("not a checkpoint", {"w.pt": b"PK this is not a torch file" * 4}, ["evaluate", ACTDC, "--weights", "{d}/w.pt"],
     r"--weights '.*w\.pt' is not a checkpoint \(\.pt\) written by acship train"),
    ("pickle that is not ours", {"w.pt": lambda p: torch.save({"weights": NotAllowed()}, p)},
     ["evaluate", ACTDC, "--weights", "{d}/w.pt"], r"--weights '.*w\.pt' is not a checkpoint \(\.pt\)"),
    ("NaN weights", {"w.npz": npz(**{**W_OK, "W_a2": np.full((1, 10, 3), np.nan)})},
     ["evaluate", ACTDC, "--weights", "{d}/w.npz"], r"--weights '.*w\.npz': array 'W_a2' has non-finite values"),
    ("inf weights", {"w.npz": npz(**{**W_OK, "W_c1": np.full((1, 15, 12), np.inf)})},
     ["evaluate", ACTDC, "--weights", "{d}/w.npz"], r"--weights '.*w\.npz': array 'W_c1' has non-finite values"),
    ("weights missing", {}, ["evaluate", ACTDC, "--weights", "{d}/none.pt"], r"--weights '.*none\.pt' does not exist"),
    ("weights is a folder", {"ck/x": "x"}, ["evaluate", ACTDC, "--weights", "{d}/ck"], r"--weights '.*ck' is a folder"),
    ("weights of another network", {"w.pt": lambda p: trained_checkpoint(p, hidden=4)},
     ["evaluate", ACTDC, "--weights", "{d}/w.pt"],
     r"--weights '.*w\.pt' does not fit this config: weights W_a1: shape"),
    ("corrupt npz", {"w.npz": b"\x00garbage" * 10}, ["evaluate", ACTDC, "--weights", "{d}/w.npz"],
     r"--weights '.*w\.npz' is not an \.npz of weight arrays written by acship train"),
]

SWEEP_FILES = [
    ("sweep without base", {"s.toml": 'ships = 2\n'}, ["sweep", "{d}/s.toml"], r"sweep file: 'base' .* is required"),
    ("unknown sweep key", {"s.toml": "shipz = 3\n" + SWEEP}, ["sweep", "{d}/s.toml"],
     r"sweep file: unknown key 'shipz'; allowed keys: name, description, base, ships"),
    ("sweep ships 0", {"s.toml": SWEEP.replace("ships = 2", "ships = 0")}, ["sweep", "{d}/s.toml"],
     r"ships: 0 is out of range; allowed \[1, inf\]"),
    ("sweep not UTF-8", {"s.toml": b"name = '\xff'\n"}, ["sweep", "{d}/s.toml"],
     r"sweep file '.*s\.toml' is not UTF-8"),
    ("sweep is a folder", {"s/x": "x"}, ["sweep", "{d}/s"], r"sweep file '.*s' is a folder"),
    ("every cell invalid", {"s.toml": SWEEP.replace("[1.0, 2.0]", "[-1.0, -2.0]")}, ["sweep", "{d}/s.toml"],
     r"every cell of the sweep is invalid; cell .*: ConfigError: controller\.kp\[0\]: -1\.0 is out of range"),
    ("sweep base missing", {"s.toml": SWEEP.replace("{base}", "missing.toml")}, ["sweep", "{d}/s.toml"],
     r"config file '.*missing\.toml' does not exist"),
    ("sweep --out is a file", {"s.toml": SWEEP, "f.txt": "x"}, ["sweep", "{d}/s.toml", "--out", "{d}/f.txt"],
     r"--out '.*f\.txt' is a file"),
]

CLI_CASES = [("config file", c) for c in CONFIG_FILES] + [("--set", c) for c in SET_OVERRIDES] + \
    [("flag", c) for c in FLAGS] + [("weight file", c) for c in WEIGHT_FILES] + [("sweep file", c) for c in SWEEP_FILES]


def _write(folder: Path, files: dict) -> None:
    for name, content in files.items():
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        content = content.replace("{base}", CASE1) if isinstance(content, str) else content
        if callable(content):
            content(p)
        elif isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)


def run_cli(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse
        return exc.code


@pytest.mark.parametrize("kind, case", CLI_CASES, ids=[f"{k}: {c[0]}" for k, c in CLI_CASES])
def test_bad_cli_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, kind, case):
    _, files, argv, pattern = case
    _write(tmp_path, files)
    capsys.readouterr()
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    out = tmp_path / "out"
    if "--out" not in argv and argv[0] in ("simulate", "train", "evaluate", "sweep", "reproduce"):
        argv += ["--out", str(out)]
    if argv[0] in ("simulate", "train", "evaluate") and "--no-progress" not in argv:
        argv += ["--no-progress"]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    code = run_cli(argv)
    cap = capsys.readouterr()
    err = cap.err
    assert code == 2, (code, err)
    assert "Traceback" not in err and "Traceback" not in cap.out
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert re.search(pattern, lines[0]), lines[0]
    assert not out.exists()
    after = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert [p for p in after if p not in before and not str(p).startswith("train_")] == []


# --------------------------------------------------------------------------
# The Python API: the same checks and messages where a config enters
# --------------------------------------------------------------------------

def _zeta5():
    cfg = load_config("case1_actdc")
    cfg.controller.learner.zeta = 5
    return cfg


def _bad_window():
    cfg = load_config("case1_tdc")
    cfg.disturbance.stochastic_windows = [[-1.0, 1.5]]
    cfg.disturbance.stochastic_delta = [[0.3, 0.3, 0.3]]
    return cfg


def _nan_dt():
    cfg = RunConfig()
    cfg.sim.dt = float("nan")
    return cfg


def _runner_with_parts():
    good = load_config("case1_tdc", ["sim.duration=0.1"])
    parts = build_parts(good)
    good.batch = 0
    return Runner(good, parts)


def _ships_outside():
    cfg = RunConfig(batch=2)
    cfg.record.ships = [0, 5]
    return cfg


API_CASES = [
    ("simulate(RunConfig(batch=0))", lambda: simulate(RunConfig(batch=0)),
     r"batch: 0 is out of range; allowed \[1, inf\]"),
    ("simulate with zeta = 5", lambda: simulate(_zeta5()), r"controller\.learner\.zeta: 5\.0 is out of range"),
    ("Simulation(RunConfig(batch=0))", lambda: Simulation(RunConfig(batch=0)), r"batch: 0 is out of range"),
    ("Runner(changed cfg, parts)", _runner_with_parts, r"batch: 0 is out of range"),
    ("simulate with a negative window", lambda: simulate(_bad_window()),
     r"disturbance\.stochastic_windows\[0\]: expected \[t0, t1\] with t0 >= 0"),
    ("simulate with NaN dt", lambda: simulate(_nan_dt()), r"sim\.dt: must be a finite number, got nan"),
    ("simulate with record.ships outside", lambda: simulate(_ships_outside()), r"record\.ships: ship 5 is outside"),
    ("load_config(dict with inf)", lambda: load_config({"sim": {"duration": float("inf")}}),
     r"sim\.duration: must be a finite number, got inf"),
    ("simulate(not a config)", lambda: simulate({"batch": 2}), r"expected an acship RunConfig, got dict"),
]


@pytest.mark.parametrize("name, call, pattern", API_CASES, ids=[c[0] for c in API_CASES])
def test_bad_api_input_raises_config_error(name, call, pattern):
    with pytest.raises(ConfigError, match=pattern):
        call()


def test_api_run_to_folder_and_sweep_write_nothing_on_bad_input(tmp_path):
    from acship.sweeps import sweep as sw

    with pytest.raises(ConfigError, match="batch: 0"):
        run_to_folder(RunConfig(batch=0), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    p = tmp_path / "s.toml"
    p.write_text(SWEEP.replace("{base}", CASE1).replace("[1.0, 2.0]", "[-1.0, -2.0]"))
    with pytest.raises(ConfigError, match="every cell of the sweep is invalid"):
        sw.run_sweep(sw.load_sweep(p), tmp_path / "sweep")
    assert not (tmp_path / "sweep").exists()


def test_table_size():
    """The issue asks for at least 40 distinct bad inputs; the counts are in docs/RELIABILITY.md."""
    counts = {k: sum(1 for kk, _ in CLI_CASES if kk == k) for k in dict.fromkeys(k for k, _ in CLI_CASES)}
    counts["Python API"] = len(API_CASES) + 2
    assert sum(counts.values()) >= 40, counts
    assert len({c[0] for _, c in CLI_CASES}) == len(CLI_CASES)  # distinct
