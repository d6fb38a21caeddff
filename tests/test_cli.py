"""`acship simulate` in-process: the three output files and their
arrays, no overwrite without --force, one-line errors with exit status 2."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch

from acship import __version__
from acship.cli import main
from acship.config import load_config

CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"
CASE1 = str(CONFIGS / "case1_tdc.toml")
SHORT = ["--set", "sim.duration=0.2", "--no-progress"]          # T = 10 steps


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    assert main(["simulate", CASE1, "--out", str(out), "--batch", "2", "--seed", "3", *SHORT]) == 0
    return out


def test_writes_three_files(run_dir):
    assert sorted(p.name for p in run_dir.iterdir()) == ["config.toml", "metrics.json", "trajectory.npz"]


def test_trajectory_arrays(run_dir):
    T, B = 10, 2
    with np.load(run_dir / "trajectory.npz") as z:
        assert z["t"].shape == (T + 1,) and z["t"][-1] == pytest.approx(0.2)
        for k in ("eta", "nu"):
            assert z[k].shape == (T + 1, B, 3), k
        for k in ("U", "gamma"):
            assert z[k].shape == (T, B, 3), k
        # format version 2 (acship.io.lean): the path once, and TDC's u_tdc = U left out
        assert int(z["format_version"]) == 2 and z["eta_d"].shape == (T + 1, 3)
        assert "u_tdc" not in z.files and z["same_as"].tolist() == ["u_tdc=U"]
        assert z["eta"][0, 0].tolist() == [5.0, 0.0, 0.0]          # eta(0) = eta_d(0) on the circle
        assert np.isfinite(z["eta"]).all() and not z["gamma"].any()   # case 1 has no noise before 6 s


def test_metrics_json(run_dir):
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["n_ships"] == 2 and m["diverged"] == [] and m["n_diverged"] == 0
    assert len(m["per_ship"]["rmse_x_all"]) == 2
    agg = m["aggregate"]["rmse_x_all"]
    assert set(agg) == {"mean", "std", "ci_low", "ci_high", "n"} and agg["n"] == 2
    assert m["meta"]["seed"] == 3 and m["meta"]["acship_version"] == __version__
    # the two ships see no noise before 6 s: identical, so std 0 and a zero-width interval
    assert agg["std"] == 0.0 and agg["ci_low"] == agg["mean"] == agg["ci_high"]


def test_config_toml_is_the_resolved_config(run_dir):
    text = (run_dir / "config.toml").read_text()
    data = tomllib.loads(text)
    assert data["meta"]["seed"] == 3 and data["meta"]["acship_version"] == __version__
    assert data["seed"] == 3 and data["batch"] == 2 and data["sim"]["duration"] == 0.2
    assert load_config(run_dir / "config.toml") == load_config(CASE1, ["sim.duration=0.2"], batch=2, seed=3)


def test_no_overwrite_without_force(run_dir, capsys):
    before = (run_dir / "metrics.json").read_bytes()
    capsys.readouterr()
    code = main(["simulate", CASE1, "--out", str(run_dir), "--set", "sim.duration=0.1", "--no-progress"])
    err = capsys.readouterr().err
    assert code != 0 and code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "already holds a run; pass --force to overwrite it" in err
    assert (run_dir / "metrics.json").read_bytes() == before


def test_force_overwrites(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", CASE1, "--out", str(out), *SHORT]) == 0
    assert main(["simulate", CASE1, "--out", str(out), "--force", "--set", "sim.duration=0.1",
                 "--no-progress"]) == 0
    with np.load(out / "trajectory.npz") as z:
        assert z["t"].shape == (6,)


@pytest.mark.parametrize("args, message", [
    (["--set", "sim.dt=-1"], "acship simulate: error: sim.dt: -1.0 is out of range; allowed (0.0, inf]"),
    (["--set", "sim.foo=1"], "acship simulate: error: unknown key 'sim.foo' in sim; allowed keys: dt, "),
    (["--set", "controller.kp"], "acship simulate: error: --set 'controller.kp': expected KEY=VALUE"),
    (["--batch", "0"], "acship simulate: error: batch: 0 is out of range; allowed [1, inf]"),
    (["--set", "path.kind=spiral"], "acship simulate: error: path.kind: 'spiral' is not allowed"),
])
def test_bad_config_one_line_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "bad"
    code = main(["simulate", CASE1, "--out", str(out), "--no-progress", *args])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.err.count("\n") == 1 and captured.err.startswith(message), captured.err
    assert "Traceback" not in captured.err and not out.exists()


def test_missing_config_file(tmp_path, capsys):
    code = main(["simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "does not exist" in err


def test_diverged_ships_reported(tmp_path, capsys):
    """The circle's speed is 5 pi / 15 = 1.05 m/s: starting at rest, TDC passes |nu| = 0.5 m/s
    within the first second, so with velocity_bound = 0.5 both ships diverge."""
    out = tmp_path / "div"
    code = main(["simulate", CASE1, "--out", str(out), "--batch", "2", "--set", "sim.velocity_bound=0.5",
                 "--set", "sim.duration=1.0", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert [d["ship"] for d in m["diverged"]] == [0, 1]
    step = m["diverged"][0]["step"]
    assert 1 <= step < 50 and m["diverged"][1]["step"] == step
    assert "ship 0 diverged at step" in err and "2 ship(s) diverged" in err
    with np.load(out / "trajectory.npz") as z:
        assert np.isnan(z["eta"][step:]).all() and np.isfinite(z["eta"][:step]).all()
        assert np.abs(z["nu"][:step]).max() <= 0.5
    assert m["per_ship"]["rmse_x_all"] == [None, None]


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_cuda_is_one_line(tmp_path, capsys):
    out = tmp_path / "gpu"
    code = main(["simulate", CASE1, "--out", str(out), "--device", "cuda", *SHORT])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "device: 'cuda' was asked for" in err
    assert not out.exists()


def test_run_config_repeats_the_run(tmp_path):
    """A run is a function of its config and seed: its own config.toml (case 2: noise from t = 0,
    seed 9) reproduces it bit for bit."""
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["simulate", str(CONFIGS / "case2_tdc.toml"), "--out", str(first), "--batch", "2",
                 "--seed", "9", *SHORT]) == 0
    assert main(["simulate", str(first / "config.toml"), "--out", str(again), "--no-progress"]) == 0
    with np.load(first / "trajectory.npz") as a, np.load(again / "trajectory.npz") as b:
        assert a.files == b.files and np.abs(a["gamma"]).min() > 0
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
