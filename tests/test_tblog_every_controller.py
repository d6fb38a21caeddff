"""TensorBoard for every controller: a TDC run logs tracking, control and
disturbance scalars under the tags of AC-TDC, and a sweep cell's events (written by the driver
from the recorded arrays) hold the same tags and values as a RunLogger in the run."""

import numpy as np
import pytest
from tensorboard.backend.event_processing import event_accumulator as ea

from acship.config import load_config
from acship.control.base import CONTROLLERS
from acship.engine.runner import simulate
from acship.logging.tblog import RunLogger, log_recorded

B, SHIP = 3, 1
AXES = ("x", "y", "psi")


def read(logdir):
    acc = ea.EventAccumulator(str(logdir), size_guidance={k: 0 for k in ea.DEFAULT_SIZE_GUIDANCE})
    acc.Reload()
    return acc


def series(acc, tag):
    return {ev.step: ev.value for ev in acc.Scalars(tag)}


def run_logged(tmp_path, configs_dir, preset, *sets):
    """case 2 (noise from t = 0, D9) for 0.4 s, logged by RunLogger through the runner."""
    cfg = load_config(configs_dir / preset, ["sim.duration=0.4", f"log.ship={SHIP}", *sets], batch=B)
    log = RunLogger(tmp_path, cfg, scalars=CONTROLLERS.get(cfg.controller.kind).tensorboard_scalars)
    try:
        res = simulate(cfg, log=log)
    finally:
        log.close()
    return cfg, res, read(tmp_path)


def test_tdc_logs_the_shared_tags_with_the_disturbance(tmp_path, configs_dir):
    cfg, res, acc = run_logged(tmp_path, configs_dir, "case2_tdc.toml")
    tags = set(acc.Tags()["scalars"])
    shared = {f"{p}_{a}" for p in ("tracking/e", "control/U", "control/u_tdc", "disturbance/gamma",
                                   "disturbance/gamma_tilde") for a in AXES}
    assert tags == shared
    a = res.arrays
    for i, ax in enumerate(AXES):  # the logged ship's own Gamma and Gamma_tilde, every step (float32)
        for tag, arr in ((f"disturbance/gamma_{ax}", a["gamma"]), (f"disturbance/gamma_tilde_{ax}", a["gamma_tilde"])):
            got = series(acc, tag)
            assert [got[k] for k in range(cfg.steps)] == pytest.approx(arr[:, SHIP, i], rel=1e-6, abs=1e-6)
    assert np.abs(a["gamma_tilde"][:, SHIP]).min() > 0          # case 2's stochastic part is on (D9)


def test_actdc_has_the_same_shared_tags(tmp_path, configs_dir):
    _, _, acc = run_logged(tmp_path, configs_dir, "case2_actdc.toml", "controller.learner.n_c=3",
                           "controller.learner.n_a=3")
    tags = set(acc.Tags()["scalars"])
    assert {f"disturbance/gamma_{a}" for a in AXES} <= tags and {f"tracking/e_{a}" for a in AXES} <= tags
    assert "learner/J" in tags and "control/u_ac_x" in tags


@pytest.mark.parametrize("preset", ["case2_tdc.toml", "case2_actdc.toml"])
def test_log_recorded_equals_the_run_logger(tmp_path, configs_dir, preset):
    """The replay from the recorded arrays (the sweep driver, the fused kernel's runs) writes what
    RunLogger wrote (histograms aside; the output weights from W_a2_t / W_c2_t, the log ship being
    a recorded one), tag for tag and value for value."""
    extra = ["controller.learner.n_c=3", "controller.learner.n_a=3"] if "actdc" in preset else []
    cfg, res, live = run_logged(tmp_path / "live", configs_dir, preset, *extra)
    kind = CONTROLLERS.get(cfg.controller.kind)
    n = log_recorded(tmp_path / "replay", cfg, res.arrays, kind.tensorboard_scalars)
    assert n == cfg.steps
    replay = read(tmp_path / "replay")
    want = set(live.Tags()["scalars"])
    assert set(replay.Tags()["scalars"]) == want
    assert ("actdc" not in preset) or any(t.startswith("weights/W_a2/") for t in want)
    for tag in want:
        assert series(replay, tag) == series(live, tag), tag


def test_sweep_cells_log_per_step_scalars(tmp_path, configs_dir):
    from acship.sweeps.sweep import load_sweep, run_sweep

    spec = tmp_path / "s.toml"
    spec.write_text(f'name = "tb"\nbase = "{configs_dir / "case2_tdc.toml"}"\nships = 2\n'
                    '[set]\n"sim.duration" = 0.2\n[grid]\n"controller.kp" = [1.0, 2.0]\n')
    run_sweep(load_sweep(spec), tmp_path / "out", progress=False, plots=False)
    cells = sorted(p for p in (tmp_path / "out" / "tensorboard").iterdir())
    assert len(cells) == 2
    for c in cells:
        acc = read(c)
        tags = set(acc.Tags()["scalars"])
        assert {f"disturbance/gamma_{a}" for a in AXES} | {"control/U_x", "tracking/e_psi"} <= tags
        assert sorted(series(acc, "control/U_y")) == list(range(10))
        assert any(t.startswith("sweep/") for t in tags)          # the hparams view is still there
