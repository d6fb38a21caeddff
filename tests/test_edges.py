"""Edges of the run: sizes refused before allocating, one run per output folder, resumes that
never mix two kinds of run, --force that keeps the old run until the new one is whole.

Each CLI case asserts exit status 2 and one line on stderr naming the key, flag or folder, and
that nothing was written where nothing should be."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from acship.cli import main
from acship.config import ConfigError, load_config, preset_path
from acship.config.checks import check_size, memory_estimate

ROOT = Path(__file__).resolve().parent.parent
TDC = str(preset_path("case1_tdc"))
ACTDC = str(preset_path("case1_actdc"))
SHORT = ["--set", "sim.duration=0.1", "--no-progress"]


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    err = [e for e in err if "warning" not in e]
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


# --------------------------------------------------------------------------
# sizes: refused from the config, before anything is allocated
# --------------------------------------------------------------------------

@pytest.mark.parametrize("setting, pattern", [
    ("sim.dt=1e-9", "sim.duration / sim.dt = 3e+10 control steps"),
    ("sim.dt=1e-300", "sim.duration / sim.dt = 3e+301 control steps"),
    ("sim.duration=1e9", "sim.duration / sim.dt = 5e+10"),
    ("sim.substeps=1000000000", "sim.substeps = 1000000000: 1500 control steps"),
    ("batch=1000000000", "batch, sim.duration / sim.dt, record.every: this run needs about"),
    ("controller.learner.actor_hidden=[1000000000000]", "controller.learner.actor_hidden"),
])
def test_oversized_runs_refused_by_key_before_allocating(tmp_path, capsys, setting, pattern):
    out = tmp_path / "o"
    t0 = time.perf_counter()
    assert main(["simulate", ACTDC, "--out", str(out), "--set", setting, "--no-progress"]) == 2
    assert time.perf_counter() - t0 < 20   # refused at once, not after growing
    line = one_line(capsys)
    assert pattern in line, line
    assert not out.exists()


def test_memory_refusal_names_estimate_and_available():
    cfg = load_config(TDC, batch=1000)
    est = sum(memory_estimate(cfg).values())
    # B = 1000 ships x 1502 samples x 43 values x 8 bytes x 2 (device and host copies) = 1.03 GB of records
    assert memory_estimate(cfg)["records"] == 2 * 8 * 1502 * 1000 * 43
    check_size(cfg, available=est)   # exactly fits: allowed
    with pytest.raises(ConfigError, match=r"needs about .* GiB of memory .* and 1 MiB is available; "
                                          r"allowed: a run that fits, e.g. a smaller batch"):
        check_size(cfg, available=2**20)


def test_api_simulate_refuses_oversized_config():
    from acship import simulate
    cfg = load_config(TDC)
    cfg.batch = 10**9
    with pytest.raises(ConfigError, match="batch"):
        simulate(cfg)


# --------------------------------------------------------------------------
# one run per output folder
# --------------------------------------------------------------------------

HOLD = textwrap.dedent("""
    import sys, time
    from acship.runs.atomic import out_lock
    with out_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(60)
""")


def _holder(folder: Path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, env=env, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_second_run_into_a_locked_folder_refused_with_holder_pid(tmp_path, capsys):
    out = tmp_path / "o"
    p = _holder(out)
    try:
        assert main(["simulate", TDC, "--out", str(out), *SHORT]) == 2
        line = one_line(capsys)
        assert f"--out {str(out)!r} is in use by another acship run (pid {p.pid})" in line, line
        assert not (out / "config.toml").exists()
        for cmd in (["train", ACTDC, "--episodes", "1", "--out", str(out), *SHORT],
                    ["reproduce", "--quick", "--out", str(out), "--no-progress"]):
            assert main(cmd) == 2
            assert f"(pid {p.pid})" in one_line(capsys)
    finally:
        p.kill()
        p.wait()
    # the kernel dropped the killed holder's lock: the folder is usable at once
    assert main(["simulate", TDC, "--out", str(out), *SHORT]) == 0
    assert (out / "config.toml").is_file() and not (out / ".acship.lock").exists()


def test_lock_released_on_error_and_folder_not_left(tmp_path, capsys):
    from acship.runs.atomic import out_lock
    out = tmp_path / "new"
    with pytest.raises(RuntimeError):
        with out_lock(out):
            assert (out / ".acship.lock").is_file()
            raise RuntimeError("boom")
    assert not out.exists()


def test_empty_out_refused(capsys):
    assert main(["simulate", TDC, "--out", "", *SHORT]) == 2
    assert "--out '': expected a folder name" in one_line(capsys)


# --------------------------------------------------------------------------
# resume only into a run of the same kind; --force swaps when the new run is whole
# --------------------------------------------------------------------------

@pytest.fixture
def simulate_run(tmp_path):
    out = tmp_path / "sim"
    assert main(["simulate", TDC, "--out", str(out), *SHORT]) == 0
    return out


def test_train_resume_into_a_simulate_run_refused(simulate_run, capsys):
    before = sorted(p.name for p in simulate_run.iterdir())
    capsys.readouterr()
    assert main(["train", ACTDC, "--episodes", "1", "--resume", "--out", str(simulate_run), *SHORT]) == 2
    assert "holds a simulate run, not a train run" in one_line(capsys)
    assert sorted(p.name for p in simulate_run.iterdir()) == before


def test_reproduce_into_a_simulate_run_refused(simulate_run, capsys):
    capsys.readouterr()
    for extra in (["--resume"], ["--force"], []):
        assert main(["reproduce", "--quick", "--out", str(simulate_run), "--no-progress", *extra]) == 2
        assert "holds a simulate run, not a reproduction" in one_line(capsys)
    assert not (simulate_run / "case1").exists()


def test_reproduce_force_and_resume_together_refused(tmp_path, capsys):
    assert main(["reproduce", "--quick", "--force", "--resume", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert "--resume and --force: pass one" in one_line(capsys)


def test_sweep_into_a_simulate_run_refused(simulate_run, tmp_path, capsys):
    sw = tmp_path / "s.toml"
    sw.write_text(f'name = "s"\nbase = "{TDC}"\nships = 2\n[grid]\n"controller.kp" = [1.0, 2.0]\n')
    capsys.readouterr()
    assert main(["sweep", str(sw), "--out", str(simulate_run), "--resume", "--no-progress"]) == 2
    assert "holds a simulate run, not a sweep" in one_line(capsys)
    assert not (simulate_run / "plan.json").exists()


def test_force_keeps_the_old_run_when_the_new_one_fails(simulate_run, monkeypatch, capsys):
    old = (simulate_run / "trajectory.npz").read_bytes()
    from acship.runs import folders

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device", "trajectory.npz")

    monkeypatch.setattr(folders, "atomic_write_npz", full_disk)
    assert main(["simulate", TDC, "--out", str(simulate_run), "--force", "--batch", "3", *SHORT]) == 2
    assert (simulate_run / "trajectory.npz").read_bytes() == old      # the old run is whole
    assert sorted(p.name for p in simulate_run.iterdir()) == ["config.toml", "metrics.json", "trajectory.npz"]
    monkeypatch.undo()
    assert main(["simulate", TDC, "--out", str(simulate_run), "--force", "--batch", "3", *SHORT]) == 0
    assert np.load(simulate_run / "trajectory.npz")["eta"].shape[1] == 3
    assert sorted(p.name for p in simulate_run.iterdir()) == ["config.toml", "metrics.json", "trajectory.npz"]
