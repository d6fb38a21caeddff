"""Edges of the run: sizes refused before allocating, one run per output folder, resumes that
never mix two kinds of run, --force that keeps the old run until the new one is whole.

Each CLI case asserts exit status 2 and one line on stderr naming the key, flag or folder, and
that nothing was written where nothing should be."""

from __future__ import annotations

import os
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
    from acship.io.atomic import out_lock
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
    from acship.io.atomic import out_lock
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
    from acship.engine import folders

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


# --------------------------------------------------------------------------
# a non-finite action in the Gymnasium envs: last finite state, the termination penalty
# --------------------------------------------------------------------------

def test_nan_action_single_env_keeps_last_finite_state_and_penalty():
    gym = pytest.importorskip("gymnasium")
    import math

    from acship.rl import ENV_ID
    h, w_e = 0.02, 0.3
    env = gym.make(ENV_ID, case="case1", config={"sim": {"duration": 1.0}}, w_e=w_e, w_u=0.05,
                   include_last_action=True)
    _, info0 = env.reset(seed=3)
    for _ in range(5):
        _, _, _, _, info0 = env.step(np.full(3, 0.2, np.float32))
    obs, r, term, trunc, info = env.step(np.array([np.nan, 0.1, 0.0], np.float32))
    assert term and not trunc and np.all(np.isfinite(obs)) and math.isfinite(r)
    assert np.array_equal(info["eta"], info0["eta"]) and np.array_equal(info["nu"], info0["nu"])
    # by hand (docs/RL.md): the ship stays at eta_5, so at t_6 e = eta_d(t_6) - eta_5 and
    # e_dot = eta_d_dot(t_6) - (eta_5 - eta_5) / h; the action counts as zero; penalty 100
    t, w = 6 * h, math.pi / 15
    eta_d = np.array([5 * math.cos(w * t), 5 * math.sin(w * t), 0.01 * math.pi * t])
    d = np.array([-5 * w * math.sin(w * t), 5 * w * math.cos(w * t), 0.01 * math.pi])
    e = eta_d - info0["eta"]
    e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
    assert r == pytest.approx(-w_e * ((e ** 2).sum() + (d ** 2).sum()) - 100.0, rel=1e-10)
    assert np.all(obs[17:20] == 0)   # the last action in the observation: zero, not NaN


def test_nan_action_vector_env_ends_that_ship_only():
    pytest.importorskip("gymnasium")
    from acship.rl.env import CyberShip2VectorEnv
    runs = []
    for bad in (np.nan, 0.0):
        venv = CyberShip2VectorEnv(3, case="case1", config={"sim": {"duration": 1.0}})
        venv.reset(seed=0)
        a = np.full((3, 3), 0.3, np.float32)
        a[1, 0] = bad
        runs.append(venv.step(a))
    (obs, r, term, _, info), (obs0, r0, _, _, info0) = runs
    assert list(term) == [False, True, False] and np.all(np.isfinite(obs)) and np.all(np.isfinite(r))
    assert np.array_equal(obs[[0, 2]], obs0[[0, 2]]) and np.array_equal(r[[0, 2]], r0[[0, 2]])
    assert r[1] < -100 and info["tracking"]["diverged"][1]


# --------------------------------------------------------------------------
# what was a traceback: one line naming the file, key or plugin line
# --------------------------------------------------------------------------

def test_configerror_is_public_api():
    import acship
    from acship.errors import ConfigError as Inner
    assert acship.ConfigError is Inner and "ConfigError" in acship.__all__


@pytest.mark.parametrize("call, pattern", [
    (lambda L: L(123), "config: expected a TOML file"),
    (lambda L: L({1: 2}), "config key 1"),
    (lambda L: L(None, overrides=[3]), "overrides: expected a list of 'KEY=VALUE' strings"),
    (lambda L: L(None, overrides="batch=2"), "overrides: expected a list"),
])
def test_api_bad_arguments_are_config_errors(call, pattern):
    import acship
    with pytest.raises(acship.ConfigError, match=pattern):
        call(acship.load_config)


def test_numpy_integers_are_integers():
    import acship
    assert acship.load_config(None, batch=np.int64(2)).batch == 2
    cfg = acship.load_config(None)
    cfg.batch = np.int64(3)
    assert type(acship.validate_config(cfg).batch) is int


@pytest.fixture
def damaged_runs(simulate_run, tmp_path):
    import shutil
    trunc, text = tmp_path / "trunc", tmp_path / "text"
    shutil.copytree(simulate_run, trunc)
    shutil.copytree(simulate_run, text)
    data = (simulate_run / "trajectory.npz").read_bytes()
    (trunc / "trajectory.npz").write_bytes(data[:len(data) // 2])
    arrays = dict(np.load(simulate_run / "trajectory.npz"))
    arrays["eta"] = np.full(arrays["eta"].shape, "a")
    np.savez(text / "trajectory.npz", **arrays)
    return simulate_run, trunc, text


def test_damaged_trajectory_is_one_line_in_load_run_plot_and_compare(damaged_runs, capsys):
    import acship
    good, trunc, text = damaged_runs
    with pytest.raises(acship.ConfigError, match="trajectory.npz'?: cannot read it .*BadZipFile"):
        acship.load_run(trunc)
    with pytest.raises(acship.ConfigError, match="array 'eta' has dtype <U1"):
        acship.load_run(text)
    capsys.readouterr()
    for argv, pattern in ((["plot", str(trunc)], "BadZipFile"), (["plot", str(text)], "array 'eta'"),
                          (["compare", str(good), str(trunc), "--no-figures"], "BadZipFile"),
                          (["compare", str(good), str(text), "--no-figures"], "array 'eta'")):
        assert main(argv) == 2
        assert pattern in one_line(capsys)


def test_corrupt_config_toml_of_a_run_names_the_file(simulate_run, capsys):
    import acship
    (simulate_run / "config.toml").write_text((simulate_run / "config.toml").read_text() + "\n= broken\n")
    with pytest.raises(acship.ConfigError, match="config.toml'?: not a readable config"):
        acship.load_run(simulate_run)


def test_evaluate_with_0d_weights_is_one_line(tmp_path, capsys):
    w = tmp_path / "w.npz"
    np.savez(w, W_a1=np.array(1.0), W_a2=np.array(1.0), W_c1=np.array(1.0), W_c2=np.array(1.0))
    assert main(["evaluate", ACTDC, "--weights", str(w), "--out", str(tmp_path / "e"), *SHORT]) == 2
    assert "W_a1: expected per-ship weights of shape (ships, in, out)" in one_line(capsys)
    assert not (tmp_path / "e").exists()


PLUGIN = textwrap.dedent("""
    import acship


    @acship.register_controller("raises_in_act")
    class Raises(acship.Controller):
        @classmethod
        def from_config(cls, cfg, plant_params=None, seed=0):
            return cls()

        def reset(self, batch, dtype, device, episode=0):
            self.table = {}

        def act(self, k, obs, ref):
            return self.table["gain"] * obs.eta, {}
""")


def test_plugin_error_names_plugin_file_and_line_and_debug_prints_traceback(tmp_path, capsys, registries_restored,
                                                                            monkeypatch):
    plug = tmp_path / "raising.py"
    plug.write_text(PLUGIN)
    argv = ["simulate", TDC, "--plugin", str(plug), "--set", "controller.kind=raises_in_act",
            "--out", str(tmp_path / "o"), *SHORT]
    monkeypatch.delenv("ACSHIP_DEBUG", raising=False)
    assert main(argv) == 2
    line = one_line(capsys)
    assert f"KeyError: 'gain' (in plugin {plug.resolve()}, line 15, in act" in line, line
    assert main(["--debug", *argv]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and 'self.table["gain"]' in err
    monkeypatch.setenv("ACSHIP_DEBUG", "1")
    assert main(argv) == 2
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_plugin_sys_exit_at_import_and_folder_plugin_are_one_line(tmp_path, capsys):
    plug = tmp_path / "exits.py"
    plug.write_text("import sys\nsys.exit(3)\n")
    assert main(["simulate", TDC, "--plugin", str(plug), "--out", str(tmp_path / "o"), *SHORT]) == 2
    assert "called sys.exit(3) at line 2" in one_line(capsys)
    assert main(["simulate", TDC, "--plugin", str(tmp_path), "--out", str(tmp_path / "o"), *SHORT]) == 2
    assert "is a folder; expected a .py file" in one_line(capsys)
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------
# sweeps: an unreachable Ray cluster, a huge grid, progress while the plan is built
# --------------------------------------------------------------------------

def _sweep_file(tmp_path, grid: str, extra: str = "") -> Path:
    sw = tmp_path / "s.toml"
    sw.write_text(f'name = "s"\nbase = "{TDC}"\nships = 2\n{extra}\n[grid]\n{grid}\n')
    return sw


def test_ray_address_that_does_not_answer_is_one_line_and_writes_nothing(tmp_path, capsys):
    sw = _sweep_file(tmp_path, '"controller.kp" = [1.0, 2.0]')
    out = tmp_path / "o"
    t0 = time.perf_counter()
    assert main(["sweep", str(sw), "--out", str(out), "--backend", "ray", "--address", "127.0.0.1:1",
                 "--no-progress"]) == 2
    assert time.perf_counter() - t0 < 30
    assert "--address '127.0.0.1:1': no Ray cluster answers there" in one_line(capsys)
    assert not out.exists()


def test_huge_grid_refused_by_count_with_the_flag_that_allows_it(tmp_path, capsys):
    values = ", ".join(str(float(i)) for i in range(1000))
    sw = _sweep_file(tmp_path, f'"controller.kp" = [{values}]\n"controller.kd" = [{values}]')
    t0 = time.perf_counter()
    assert main(["sweep", str(sw), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert time.perf_counter() - t0 < 20
    line = one_line(capsys)
    assert "grid: the sweep has 1000000 cells (1000 x 1000); allowed: at most 10000 unless --max-cells" in line
    from acship.sweeps.sweep_spec import load_sweep
    assert len(load_sweep(_sweep_file(tmp_path, f'"controller.kp" = [{values}]'), max_cells=1000).cells) == 1000
    with pytest.raises(ConfigError, match="1000 cells"):
        load_sweep(sw.parent / "s.toml", max_cells=999)


def test_plan_building_prints_progress_lines(tmp_path, capsys, monkeypatch):
    from acship.logs import PlainProgress
    from acship.sweeps import sweep_spec
    monkeypatch.setattr(PlainProgress, "EVERY", 0.0)   # the Ticker's interval too
    sweep_spec.load_sweep(_sweep_file(tmp_path, '"controller.kp" = [1.0, 2.0, 3.0]'))
    err = capsys.readouterr().err
    assert "acship sweep: building the plan: 0/3 cells" in err and "2/3 cells" in err
    sweep_spec.load_sweep(_sweep_file(tmp_path, '"controller.kp" = [1.0, 2.0, 3.0]'), progress=False)
    assert capsys.readouterr().err == ""


def test_empty_table_in_a_cell_set_is_kept(tmp_path):
    from acship.sweeps.sweep_spec import load_sweep
    sw = tmp_path / "c.toml"
    sw.write_text(f'name = "c"\nbase = "{TDC}"\nships = 2\n[[cells]]\nlabel = "a"\n'
                  '[cells.set]\n"path.params" = {}\n[[cells]]\nlabel = "b"\n')
    cells = load_sweep(sw).cells
    assert cells[0].overrides == {"path.params": {}}


# --------------------------------------------------------------------------
# what was accepted in silence, and lines that misled
# --------------------------------------------------------------------------

def test_bench_refuses_bad_numbers(tmp_path, capsys):
    for flags, pattern in ((["--quick", "--duration", "-1"], "--duration: must be a finite number > 0"),
                           (["--quick", "--duration", "nan"], "--duration: must be a finite number > 0"),
                           (["--quick", "--duration", "5"], "--quick sets its own episode length"),
                           (["--quick", "--budget", "-1"], "--budget: must be a number >= 0"),
                           (["--quick", "--numpy-ships", "-1"], "--numpy-ships: must be >= 0")):
        assert main(["bench", *flags, "--out", str(tmp_path / "b.jsonl")]) == 2
        assert pattern in one_line(capsys)
    assert not (tmp_path / "b.jsonl").exists()


def test_start_beyond_the_position_bound_refused_at_load():
    with pytest.raises(ConfigError, match=r"starts at x = 5 .* beyond sim.position_bound = 4"):
        load_config(TDC, ["sim.position_bound=4"])
    with pytest.raises(ConfigError, match=r"initial.nu0: the ship starts at u = 2, beyond sim.velocity_bound = 1"):
        load_config(TDC, ["sim.velocity_bound=1", "initial.nu0=[2.0, 0.0, 0.0]"])


def test_compare_out_into_a_run_folder_refused(simulate_run, tmp_path, capsys):
    other = tmp_path / "other"
    assert main(["simulate", TDC, "--out", str(other), *SHORT]) == 0
    capsys.readouterr()
    assert main(["compare", str(simulate_run), str(other), "--no-figures", "--out", str(other)]) == 2
    assert "holds a simulate run; a comparison goes into a folder of its own" in one_line(capsys)
    assert not (other / "compare.md").exists()


def test_long_base_chain_is_one_line(tmp_path):
    (tmp_path / "c0.toml").write_text(f'base = "{TDC}"\n')
    for i in range(1, 200):
        (tmp_path / f"c{i}.toml").write_text(f'base = "c{i - 1}.toml"\n')
    with pytest.raises(ConfigError, match="chains more than 64 config files"):
        load_config(tmp_path / "c199.toml")


def test_weights_that_are_not_regular_files(tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for w in ("/dev/zero", str(fifo)):
        assert main(["evaluate", ACTDC, "--weights", w, "--out", str(tmp_path / "e"), *SHORT]) == 2
        assert "is not a regular file" in one_line(capsys)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("ck") / "t"
    assert main(["train", ACTDC, "--episodes", "1", "--out", str(out), "--set", "sim.duration=0.04",
                 "--no-progress"]) == 0
    return out / "checkpoints" / "final.pt"


def test_checkpoint_garbage_fields_and_misfits_refused(checkpoint, tmp_path, capsys):
    import torch
    state = torch.load(checkpoint, weights_only=False)
    for field, value, pattern in (("k_global", "abc", "k_global is 'abc'; expected an integer"),
                                  ("config_toml", "= = =", "its config_toml is not a TOML config")):
        bad = tmp_path / f"{field}.pt"
        torch.save({**state, field: value}, bad)
        assert main(["evaluate", ACTDC, "--weights", str(bad), "--out", str(tmp_path / "e"), *SHORT]) == 2
        assert pattern in one_line(capsys)
    for setting, pattern in (("controller.learner.actor=fixed-pd", "controller.learner.actor = 'network'"),
                             ("controller.learner.bias=true", "controller.learner.bias = False")):
        assert main(["evaluate", ACTDC, "--weights", str(checkpoint), "--out", str(tmp_path / "e"),
                     "--set", setting, *SHORT]) == 2
        assert pattern in one_line(capsys)
    assert not (tmp_path / "e").exists()


def test_read_only_out_refused_before_the_run(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as root: permissions are not enforced")
        t0 = time.perf_counter()
        assert main(["simulate", ACTDC, "--out", str(ro), "--no-progress"]) == 2
        assert time.perf_counter() - t0 < 10
        assert "no permission to write into it" in one_line(capsys)
    finally:
        ro.chmod(0o700)


def test_full_disk_names_the_file(tmp_path):
    from acship.io.atomic import atomic_file
    with pytest.raises(OSError) as info:
        with atomic_file(tmp_path / "x.bin") as f:
            f.write(b"1")
            raise OSError(28, "No space left on device")
    assert info.value.filename == str(tmp_path / "x.bin") and info.value.errno == 28
    assert list(tmp_path.iterdir()) == []


def test_plugin_input_of_the_wrong_shape_names_the_controller(tmp_path, capsys, registries_restored):
    plug = tmp_path / "two.py"
    plug.write_text(PLUGIN.replace("raises_in_act", "two_inputs").replace(
        'return self.table["gain"] * obs.eta, {}', "return obs.eta[:, :2], {}"))
    assert main(["simulate", TDC, "--plugin", str(plug), "--set", "controller.kind=two_inputs",
                 "--out", str(tmp_path / "o"), *SHORT]) == 2
    assert "controller 'two_inputs': act() returned U of shape (1, 2)" in one_line(capsys)


def test_sweep_metric_that_no_cell_produces_refused(tmp_path, capsys):
    sw = _sweep_file(tmp_path, '"controller.kp" = [1.0, 2.0]', 'metrics = ["rmse_x_all", "rmse_nope"]\n'
                     '[set]\n"sim.duration" = 0.1')
    assert main(["sweep", str(sw), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "metrics: 'rmse_nope' is produced by no cell of the sweep" in one_line(capsys)


def test_sweep_resume_with_other_ships_drops_the_old_cells(tmp_path, capsys):
    sw = _sweep_file(tmp_path, '"controller.kp" = [1.0, 2.0]', '[set]\n"sim.duration" = 0.1')
    out = tmp_path / "o"
    assert main(["sweep", str(sw), "--out", str(out), "--no-progress"]) == 0
    old = {p.name for p in (out / "cells").iterdir()}
    assert main(["sweep", str(sw), "--out", str(out), "--resume", "--ships", "3"]) == 0
    new = {p.name for p in (out / "cells").iterdir()}
    assert len(new) == 2 and not (old & new)
    assert "2 cell(s) of an earlier plan removed" in capsys.readouterr().err


@pytest.mark.slow
def test_rl_train_refusals(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    rl_cfg = str(ROOT / "research" / "learning" / "rl_case1.toml")
    assert main(["rl", "train", TDC, "--out", str(tmp_path / "a"), "--no-progress"]) == 2
    assert "no [rl] table; rl train needs one" in one_line(capsys)
    assert main(["rl", "train", rl_cfg, "--resume", str(tmp_path), "--out", str(tmp_path / "b"), "--no-progress"]) == 2
    assert "is a folder; expected an SB3 checkpoint (.zip)" in one_line(capsys)
    run = tmp_path / "r"
    assert main(["rl", "train", rl_cfg, "--algo", "ppo", "--steps", "64", "--envs", "2", "--out", str(run),
                 "--set", "rl.ppo.n_steps=32", "--set", "rl.ppo.batch_size=32", "--set", "sim.duration=0.4",
                 "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["rl", "train", rl_cfg, "--algo", "ppo", "--mode", "direct", "--resume", str(run / "model_final.zip"),
                 "--steps", "64", "--envs", "2", "--out", str(tmp_path / "c"), "--no-progress"]) == 2
    assert "was trained in mode 'residual'" in one_line(capsys)
    assert not (tmp_path / "c").exists()


# --------------------------------------------------------------------------
# plugin authors: TensorBoard namespaces, runs that travel without absolute plugin paths
# --------------------------------------------------------------------------

def test_tensorboard_namespace_outside_the_allowed_set_refused(tmp_path, registries_restored):
    plug = tmp_path / "ns.py"
    plug.write_text(PLUGIN.replace("raises_in_act", "own_ns").replace(
        "class Raises(acship.Controller):",
        'class Raises(acship.Controller):\n    tensorboard_scalars = {"s": "mine"}'))
    load_config(TDC, ["controller.kind=own_ns"], plugins=[str(plug)])   # no TensorBoard: nothing to refuse
    with pytest.raises(ConfigError, match=r"tensorboard_scalars\['s'\] = 'mine'; allowed namespaces: control, "
                                          r"disturbance, learner"):
        load_config(TDC, ["controller.kind=own_ns", "log.tensorboard=true"], plugins=[str(plug)])


def test_run_folder_stores_plugins_relative_with_hash_and_reads_without_them(tmp_path, capsys, registries_restored):
    import hashlib
    import shutil
    import tomllib

    import acship
    home = tmp_path / "lab"
    (home / "plugins").mkdir(parents=True)
    plug = home / "plugins" / "pid.py"
    plug.write_text((ROOT / "examples" / "pid_controller.py").read_text())
    run = home / "runs" / "pid"
    assert main(["simulate", TDC, "--plugin", str(plug), "--set", "controller.kind=pid_ff", "--out", str(run),
                 *SHORT]) == 0
    saved = tomllib.loads((run / "config.toml").read_text())
    assert saved["plugins"] == ["../../plugins/pid.py"]
    assert saved["meta"]["plugin_sha256"] == {"../../plugins/pid.py": hashlib.sha256(plug.read_bytes()).hexdigest()}
    moved = tmp_path / "elsewhere"
    shutil.copytree(home, moved)               # run and plugin moved together: the plugin is found
    assert acship.load_run(moved / "runs" / "pid").cfg.plugins == [str((moved / "plugins" / "pid.py").resolve())]
    alone = tmp_path / "alone"
    shutil.copytree(run, alone)                # the run alone: its arrays and metrics still read
    data = acship.load_run(alone)
    assert data.cfg.controller.kind == "pid_ff" and data.arrays["eta"].shape[1] == 1
    capsys.readouterr()
    assert main(["plot", str(alone), "--plugin", str(plug), "--out", str(tmp_path / "figs")]) == 0
    assert main(["compare", str(alone), str(moved / "runs" / "pid"), "--no-figures", "--plugin", str(plug),
                 "--out", str(tmp_path / "cmp")]) == 0


# --------------------------------------------------------------------------
# progress when stderr is not a terminal: plain lines, not a bar and not silence
# --------------------------------------------------------------------------

def test_plain_progress_lines_when_stderr_is_not_a_terminal(tmp_path, capsys, monkeypatch):
    from acship.logs import PlainProgress
    monkeypatch.setattr(PlainProgress, "EVERY", 0.0)
    # the eager runner (simulate), train's episodes, reproduce's runs each report
    assert main(["simulate", ACTDC, "--out", str(tmp_path / "s"), "--set", "sim.duration=0.1",
                 "--set", "controller.learner.implementation=fast"]) == 0
    err = capsys.readouterr().err
    assert "case1_actdc (1 ship): 1/5 steps (20 %)" in err and "\r" not in err
    assert main(["train", ACTDC, "--episodes", "2", "--out", str(tmp_path / "t"), "--set", "sim.duration=0.04"]) == 0
    assert "acship train: 1/2 episodes (50 %)" in capsys.readouterr().err
    assert main(["simulate", ACTDC, "--out", str(tmp_path / "q"), "--set", "sim.duration=0.1", "--quiet",
                 "--set", "controller.learner.implementation=fast"]) == 0
    assert "steps" not in capsys.readouterr().err


@pytest.mark.slow
def test_plain_progress_in_rl_train(tmp_path, capsys, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from acship.logs import PlainProgress
    monkeypatch.setattr(PlainProgress, "EVERY", 0.0)
    assert main(["rl", "train", str(ROOT / "research" / "learning" / "rl_case1.toml"), "--algo", "ppo", "--steps",
                 "64", "--envs", "2", "--out", str(tmp_path / "r"), "--set", "rl.ppo.n_steps=32",
                 "--set", "rl.ppo.batch_size=32", "--set", "sim.duration=0.4"]) == 0
    assert "/64 steps" in capsys.readouterr().err


# --------------------------------------------------------------------------
# the machine by default: the kernel on every core, the eager runner on one thread
# --------------------------------------------------------------------------

def test_default_threads_kernel_all_cores_bit_identical_eager_one(lib):
    from acship.engine.build import cpu_threads
    from acship.engine.fused_backend import run_fused
    cfg = load_config(ACTDC, ["sim.duration=4"], batch=16)
    assert cfg.threads == 0 and cpu_threads(cfg) == 1
    default, one, two = run_fused(cfg, lib=lib), run_fused(cfg, lib=lib, threads=1), run_fused(cfg, lib=lib, threads=2)
    for name in ("eta", "nu", "U", "u_ac"):
        assert np.array_equal(default.arrays[name], one.arrays[name]), name
        assert np.array_equal(two.arrays[name], one.arrays[name]), name
    assert cpu_threads(load_config(ACTDC, ["threads=3"])) == 3


# --------------------------------------------------------------------------
# acship export: CSV of trajectories and per-ship metrics; the messages authors meet
# --------------------------------------------------------------------------

def test_export_csv_trajectories_and_metrics_recompute(tmp_path, capsys):
    import csv
    run = tmp_path / "run"
    assert main(["simulate", TDC, "--out", str(run), "--batch", "3", "--set", "sim.duration=1", "--no-progress"]) == 0
    assert main(["export", str(run), "--format", "csv", "--out", str(tmp_path / "x")]) == 0
    rows = list(csv.DictReader(open(tmp_path / "x" / "states.csv")))
    assert len(rows) == 51 * 3 and rows[0].keys() >= {"t", "ship", "x", "y", "psi", "u", "v", "r", "x_d"}
    inputs = list(csv.DictReader(open(tmp_path / "x" / "inputs.csv")))
    assert len(inputs) == 50 * 3 and "U_X" in inputs[0]
    metrics = {int(r["ship"]): r for r in csv.DictReader(open(tmp_path / "x" / "metrics.csv"))}
    for b in range(3):   # D31: RMSE over the samples k = 0..T, recomputed from the exported states
        e = np.array([float(r["x_d"]) - float(r["x"]) for r in rows if int(r["ship"]) == b])
        assert float(metrics[b]["rmse_x_all"]) == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-12)
    assert main(["export", str(run), "--format", "xlsx"]) == 2
    assert "--format: 'xlsx' is not allowed" in one_line(capsys)


def test_unknown_kind_mentions_plugin():
    with pytest.raises(ConfigError, match=r"controller.kind: 'nope' is not allowed; .*--plugin FILE"):
        load_config(TDC, ["controller.kind=nope"])


def test_plugin_list_gain_takes_a_scalar_like_built_in_gains(registries_restored):
    cfg = load_config(TDC, ["controller.kind=pid_ff", "controller.params.kp=3"],
                      plugins=[str(ROOT / "examples" / "pid_controller.py")])
    from acship.control.base import CONTROLLERS
    assert CONTROLLERS.get("pid_ff").parse_params(cfg.controller.params).kp == [3.0, 3.0, 3.0]
    assert load_config(TDC, ["controller.kp=3"]).controller.kp == [3.0, 3.0, 3.0]


def test_errors_json_holds_the_traceback_of_an_invalid_cell(tmp_path, capsys):
    import json
    sw = _sweep_file(tmp_path, '"controller.kp" = [1.0, -2.0]', '[set]\n"sim.duration" = 0.1')
    out = tmp_path / "o"
    assert main(["sweep", str(sw), "--out", str(out), "--no-progress"]) == 1
    errors = json.loads((out / "errors.json").read_text())
    assert len(errors) == 1 and "controller.kp" in errors[0]["error"]
    assert errors[0]["traceback"].startswith("Traceback (most recent call last)")
    assert "ConfigError" in errors[0]["traceback"]


def test_sweep_writes_per_ship_csv_that_recomputes_its_table(tmp_path):
    import csv
    sw = _sweep_file(tmp_path, '"controller.kp" = [1.0, 2.0]', 'metrics = ["rmse_x_all"]\n[set]\n"sim.duration" = 0.4')
    out = tmp_path / "o"
    assert main(["sweep", str(sw), "--out", str(out), "--no-progress"]) == 0
    per = list(csv.DictReader(open(out / "per_ship.csv")))
    assert len(per) == 2 * 2 and set(per[0]) == {"cell", "controller.kp", "metric", "ship", "value"}
    for row in csv.DictReader(open(out / "results.csv")):
        if row["metric"] == "rmse_x_all":
            vals = [float(p["value"]) for p in per if p["cell"] == row["cell"] and p["metric"] == "rmse_x_all"]
            assert float(row["mean"]) == pytest.approx(np.mean(vals), rel=1e-9)
            assert float(row["std"]) == pytest.approx(np.std(vals, ddof=1), rel=1e-9)


def test_run_folder_records_versions_and_cpu(simulate_run):
    import json
    env = json.loads((simulate_run / "metrics.json").read_text())["meta"]["environment"]
    for pkg in ("torch", "numpy", "gymnasium", "stable-baselines3", "filterpy"):
        assert pkg in env["packages"]
    assert env["python"] and env["acship"] and env["cpu"]
    import tomllib
    assert tomllib.loads((simulate_run / "config.toml").read_text())["meta"]["environment"]["cpu"] == env["cpu"]


# --------------------------------------------------------------------------
# claims stated as measured: the env against simulate, the float32 kernel's spread
# --------------------------------------------------------------------------

def test_env_equals_eager_runner_bit_for_bit_and_the_kernel_to_1e_10():
    gym = pytest.importorskip("gymnasium")
    from acship.engine.runner import Simulation, simulate
    from acship.rl import ENV_ID
    cfg = load_config(TDC, seed=3)           # the seed where the kernel's last bits differ (2.4e-12 in U)

    def env_U(config):
        env = gym.make(ENV_ID, case="case1", config=config)
        env.reset(seed=3)
        return np.array([env.step(np.zeros(3, np.float32))[4]["U"] for _ in range(cfg.steps)])

    eager = Simulation(cfg).run().arrays["U"][:, 0]
    assert np.array_equal(env_U({"engine": "eager"}), eager)          # the eager env is the eager runner
    U = env_U(None)                                                    # engine = "auto": the env on the kernel
    assert np.max(np.abs(U - eager)) < 1e-10
    assert np.max(np.abs(U - simulate(cfg).arrays["U"][:, 0])) < 1e-10


@pytest.mark.slow
def test_float32_kernel_within_tolerance_over_32_ships_and_3_seeds(lib):
    """The float32 kernel against the float64 one, AC-TDC, both cases, 32 ships x seeds 0-2: the
    tolerances of tests/test_fused_f32.py hold over the wider sample (measured: W_c2 over time
    2.6e-3, u_AC 1.8e-4, a margin of about 1.6x)."""
    from acship.engine.fused_backend import run_fused
    tol = {"eta": 1e-4, "nu": 1e-4, "U": 1e-2, "u_ac": 3e-4, "J": 2e-3, "W_c2_t": 4e-3, "W_a2_t": 4e-3}
    for case in (1, 2):
        for seed in (0, 1, 2):
            c = load_config(str(preset_path(f"case{case}_actdc")), batch=32, seed=seed)
            a = run_fused(c, lib=lib)
            b = run_fused(load_config(str(preset_path(f"case{case}_actdc")), ["dtype=float32"], batch=32, seed=seed),
                          lib=lib)
            for k, t in tol.items():
                d = np.nanmax(np.abs(np.asarray(a.arrays[k], np.float64) - np.asarray(b.arrays[k], np.float64)))
                assert d < t, (case, seed, k, d)
