"""Killed and interrupted runs, in real subprocesses.

SIGKILL and SIGINT, serial and ``--jobs 2``: no orphan worker, no file that fails to
parse, an interrupted parallel sweep keeps its finished cells and exits within seconds
without a traceback, and ``--resume`` reaches the results of an uninterrupted run for
sweep, train and reproduce.  Sizes are tiny; the processes still pay torch's import.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from acship.cli import main
from acship.config import preset_path
from acship.studies.reproduce import study as rp
from acship.sweeps import sweep as sw

pytestmark = [pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc for child processes"),
              pytest.mark.slow]   # processes started, signalled and waited for: the slow tier

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
       "MPLBACKEND": "Agg"}
CASE1 = preset_path("case1_tdc")
ACTDC = str(preset_path("case1_actdc"))
# four cells of about half a second each (20 s of TDC, 2 ships) on the eager runner: in the fused
# kernel a cell takes milliseconds and the sweep would end before any signal reaches it
SWEEP = f"""name = "kill"
base = "{CASE1}"
ships = 2
seed = 1
metrics = ["rmse_x_all", "effort_all"]
[set]
"sim.duration" = 20.0
"disturbance.stochastic_windows" = [[0.0, 20.0]]
"disturbance.stochastic_delta" = [[0.3, 0.3, 0.3]]
"controller.learner.implementation" = "fast"
[grid]
"controller.kp" = [1.0, 2.0, 3.0, 4.0]
"""


def start(*args, code: str | None = None) -> subprocess.Popen:
    """``acship ARGS`` (or ``python -c CODE``) in its own session, so that a signal to its
    process group reaches it and its workers, not pytest."""
    code = code or "import sys; from acship.cli import main; sys.exit(main(sys.argv[1:]))"
    # SIGINT as at a terminal: a shell that starts pytest in the background (`cmd &` without job
    # control) ignores SIGINT, and an ignored signal is inherited by every child
    code = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n" + code
    cmd = [sys.executable, "-c", code, *args]
    return subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def wait_for(cond, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended (rc {proc.returncode}) before the condition: {err[-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail("timed out waiting")
        time.sleep(0.05)


def children(pid: int) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                fields = (p / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(p.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def gone(pids: list[int], grace: float = 5.0) -> list[str]:
    """The processes of ``pids`` still alive after ``grace`` seconds, with their command lines."""
    t0 = time.monotonic()
    while any(alive(k) for k in pids) and time.monotonic() - t0 < grace:
        time.sleep(0.05)
    left = []
    for k in pids:
        if alive(k):
            try:
                left.append(f"{k}: " + Path(f"/proc/{k}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:200])
            except OSError:
                pass
    return left


def all_files_parse(folder: Path, killed: bool = False) -> None:
    """Every output file parses.  A SIGKILL may leave a temporary file (``.NAME.XXXX.tmp``, never
    under an output's own name): allowed then, and cleared by --resume; never after a clean exit."""
    for f in folder.rglob("*"):
        if f.name.endswith(".tmp") or any(part.endswith(".tmp") for part in f.relative_to(folder).parts):
            if not killed:
                pytest.fail(f"temporary file left: {f}")
            continue
        if f.suffix == ".json":
            json.loads(f.read_text())
        elif f.suffix == ".npz":
            with np.load(f) as z:
                [z[k] for k in z.files]
        elif f.suffix == ".csv":
            list(csv.reader(f.open()))
        elif f.suffix == ".pt":
            torch.load(f, weights_only=True)


def table(out: Path) -> list:
    """results.csv less its wall_time column (the one that differs between runs)."""
    with open(out / "results.csv", newline="") as f:
        return [tuple((k, v) for k, v in r.items() if k != "wall_time") for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def sweep_ref(tmp_path_factory):
    folder = tmp_path_factory.mktemp("kill")
    path = folder / "sweep.toml"
    path.write_text(SWEEP)
    ref = folder / "ref"
    sw.run_sweep(sw.load_sweep(path), ref, plots=False)
    return path, table(ref)


def done_cells(out: Path) -> int:
    return len(list(out.glob("cells/*/done.json")))


# --------------------------------------------------------------------------
# sweep
# --------------------------------------------------------------------------

@pytest.mark.slow
def test_sweep_jobs2_sigkill_leaves_no_orphan_and_resumes(sweep_ref, tmp_path):
    path, ref = sweep_ref
    out = tmp_path / "out"
    proc = start("sweep", str(path), "--out", str(out), "--jobs", "2")
    wait_for(lambda: len(children(proc.pid)) >= 2 and done_cells(out) >= 1, proc)
    kids = children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    left = gone(kids)
    assert not left, f"worker processes outlived their driver: {left}"
    all_files_parse(out, killed=True)
    assert done_cells(out) < 4
    res = sw.run_sweep(sw.load_sweep(path), out, resume=True, plots=False)
    assert res["skipped"] >= 1 and res["failed"] == 0
    assert table(out) == ref
    all_files_parse(out)


@pytest.mark.slow
@pytest.mark.parametrize("to_group", [False, True], ids=["driver alone", "process group (Ctrl-C)"])
def test_sweep_jobs2_sigint_keeps_finished_cells_and_exits_at_once_quietly(sweep_ref, tmp_path, to_group):
    path, ref = sweep_ref
    out = tmp_path / "out"
    proc = start("sweep", str(path), "--out", str(out), "--jobs", "2")
    wait_for(lambda: len(children(proc.pid)) >= 2 and done_cells(out) >= 1, proc)
    kids = children(proc.pid)
    t0 = time.monotonic()
    (os.killpg if to_group else os.kill)(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    took = time.monotonic() - t0
    print(f"interrupted sweep ({'group' if to_group else 'driver'}): exited {took:.2f} s after SIGINT")
    assert proc.returncode == 130, err
    # a prompt exit (about 0.3 s idle) against one that runs or waits for the unfinished cells: the
    # bound follows the machine's load through the cells' own wall times, measured in this run
    cell_s = max(json.loads(p.read_text())["wall_time"] for p in out.glob("cells/*/done.json"))
    bound = max(5.0, 3.0 * cell_s)
    print(f"  bound {bound:.1f} s (slowest finished cell {cell_s:.2f} s)")
    assert took < bound, f"an interrupted sweep took {took:.1f} s to exit (bound {bound:.1f} s)"
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines()[-1] == "acship: interrupted; files already written are complete"
    left = gone(kids, grace=2.0)
    assert not left, f"processes outlived their driver: {left}"
    kept = done_cells(out)
    assert kept >= 1
    all_files_parse(out)
    # every finished cell is in the table, with the numbers of the uninterrupted sweep
    # (--resume after an interrupt: test_sweep_jobs2_sigkill_leaves_no_orphan_and_resumes)
    rows = table(out)
    assert len({dict(r)["cell"] for r in rows}) == kept and set(rows) <= set(ref)


def test_serial_sweep_sigkill_resumes(sweep_ref, tmp_path):
    path, ref = sweep_ref
    out = tmp_path / "out"
    proc = start("sweep", str(path), "--out", str(out))
    wait_for(lambda: done_cells(out) >= 1, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    all_files_parse(out, killed=True)
    assert main(["sweep", str(path), "--out", str(out)]) == 2  # a sweep folder is never reused silently
    res = sw.run_sweep(sw.load_sweep(path), out, resume=True, plots=False)
    assert res["skipped"] >= 1
    assert table(out) == ref
    all_files_parse(out)


# --------------------------------------------------------------------------
# train
# --------------------------------------------------------------------------

TRAIN = ["train", ACTDC, "--episodes", "3", "--batch", "2", "--set", "sim.duration=0.6", "--set",
         "log.tensorboard=true", "--no-progress",
         "--set", "controller.learner.implementation=fast"]   # eager: the kernel ends before a signal


def test_train_sigkill_then_resume_ends_where_an_uninterrupted_run_ends(tmp_path):
    ref = tmp_path / "ref"
    assert main([*TRAIN, "--out", str(ref)]) == 0
    out = tmp_path / "out"
    proc = start(*TRAIN, "--out", str(out))
    wait_for(lambda: (out / "checkpoints" / "episode_0000.pt").is_file(), proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    all_files_parse(out, killed=True)
    assert main([*TRAIN, "--out", str(out)]) == 2  # refused without --resume or --force
    assert main([*TRAIN, "--out", str(out), "--resume"]) == 0
    a = torch.load(out / "checkpoints" / "final.pt", weights_only=True)
    b = torch.load(ref / "checkpoints" / "final.pt", weights_only=True)
    assert a["k_global"] == b["k_global"] and a["episode"] == b["episode"] == 2
    for k in b["weights"]:
        assert torch.equal(a["weights"][k], b["weights"][k]), k
    assert json.loads((out / "episodes.json").read_text()) == json.loads((ref / "episodes.json").read_text())
    with np.load(out / "last_episode" / "trajectory.npz") as x, np.load(ref / "last_episode" / "trajectory.npz") as y:
        np.testing.assert_array_equal(x["eta"], y["eta"])
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))
    all_files_parse(out)
    assert main([*TRAIN, "--out", str(out), "--resume"]) == 0  # nothing left to do


def test_train_sigint_exits_130_without_traceback_or_partial_events(tmp_path):
    out = tmp_path / "out"
    proc = start(*TRAIN, "--out", str(out))
    wait_for(lambda: (out / "checkpoints" / "episode_0000.pt").is_file(), proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert not list(out.glob(".*.tmp")) and not (out / "tensorboard").exists()
    all_files_parse(out)


# --------------------------------------------------------------------------
# simulate with TensorBoard
# --------------------------------------------------------------------------

def test_simulate_interrupted_leaves_no_partial_events_and_leftovers_count_as_a_run(tmp_path):
    out = tmp_path / "run"
    args = ["simulate", ACTDC, "--out", str(out), "--set", "log.tensorboard=true", "--set", "sim.duration=30",
            "--no-progress", "--set", "controller.learner.implementation=fast"]   # eager: events while it runs
    proc = start(*args)
    wait_for(lambda: bool(list(out.glob(".tensorboard.*.tmp/events.out.tfevents.*"))), proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert not out.exists()  # the partial events went with their temporary folder; nothing else was written
    # SIGKILL cannot clean up: a leftover temporary folder makes the folder hold a run
    proc = start(*args)
    wait_for(lambda: bool(list(out.glob(".tensorboard.*.tmp/events.out.tfevents.*"))), proc)
    proc.kill()
    proc.communicate()
    short = ["simulate", ACTDC, "--out", str(out), "--set", "log.tensorboard=true", "--set", "sim.duration=0.1",
             "--no-progress"]
    assert main(short) == 2
    assert main([*short, "--force"]) == 0
    assert not list(out.glob(".*.tmp"))
    assert len(list((out / "tensorboard").glob("events.out.tfevents.*"))) >= 1


# --------------------------------------------------------------------------
# reproduce
# --------------------------------------------------------------------------

@pytest.mark.slow
def test_reproduce_sigkill_then_resume_gives_the_uninterrupted_runs(tmp_path, monkeypatch):
    duration = 6.0  # --quick with 6 s episodes: the t >= 5 s window keeps samples
    out = tmp_path / "out"
    argv = ["reproduce", "--quick", "--ships", "2", "--out", str(out), "--no-progress"]
    code = (f"import sys; import acship.studies.reproduce.study as r; r.QUICK_DURATION = {duration}; "
            f"from acship.cli import main; sys.exit(main({argv!r}))")
    proc = start(code=code)
    wait_for(lambda: (out / "case1" / "actdc" / "config.toml").is_file(), proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    all_files_parse(out, killed=True)
    monkeypatch.setattr(rp, "QUICK_DURATION", duration)
    assert main(argv) == 2  # refused without --resume or --force
    assert main([*argv, "--resume"]) == 0
    # the uninterrupted runs, written by the same code path (no report needed to compare them)
    for run in rp.plan_runs(2, 0, "cpu", True):
        ref = tmp_path / "ref" / run["case"] / run["controller"]
        rp.execute(run, ref, False, False)
        got = out / run["case"] / run["controller"]
        with np.load(got / "trajectory.npz") as a, np.load(ref / "trajectory.npz") as b:
            for k in b.files:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{run['case']}/{run['controller']} {k}")
        pa = json.loads((got / "metrics.json").read_text())["per_ship"]
        pb = json.loads((ref / "metrics.json").read_text())["per_ship"]
        assert pa == pb
    assert (out / "report.md").is_file() and (out / "reproduce.json").is_file()
    all_files_parse(out)
