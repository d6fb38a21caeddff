"""The closed-loop runner: batch consistency with per-ship seeds, the zero-order-hold
wiring (D6), the recorded arrays, streamed metrics against a numpy recomputation, divergence."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from acship.config import load_config
from acship.control import Controller
from acship.control.tdc import TDCController
from acship.engine.folders import write_run
from acship.engine.metrics import metrics_from_arrays
from acship.engine.runner import Simulation, simulate
from acship.plant.cybership2 import ShipParams, rk4_step
from acship.plant.disturbance import Disturbance

CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"
F64 = torch.float64

# Short runs with the stochastic part on from the start (the presets' windows start at 6 s / 0 s).
SHORT = {
    "case1": (CONFIGS / "case1_tdc.toml", ["sim.duration=1.0",
                                           "disturbance.stochastic_windows=[[0.2, 0.6], [0.6, 1.0]]",
                                           "disturbance.stochastic_delta=[[0.3, 0.3, 0.3], [0.6, 0.6, 0.6]]"]),
    "case2": (CONFIGS / "case2_tdc.toml", ["sim.duration=1.0", "disturbance.deterministic_windows=[[0.3, 0.8]]"]),
}
KEYS = ("eta", "nu", "U", "u_tdc", "gamma", "gamma_tilde")


def short_cfg(case, *extra, **top):
    path, ov = SHORT[case]
    return load_config(path, ov + list(extra), **top)


@pytest.fixture(scope="module")
def case1_b3():
    return simulate(short_cfg("case1", batch=3, seed=5))


@pytest.fixture(scope="module")
def case1_b3_eager():
    """The same run on the eager runner, beside which custom controllers (always eager) are compared."""
    return Simulation(short_cfg("case1", batch=3, seed=5)).run()


# --------------------------------------------------------------------------
# Batch consistency (D8 seeding; ship i of B equals ship i of B + 1)
# --------------------------------------------------------------------------

@pytest.mark.parametrize("case", ["case1", "case2"])
def test_each_ship_equals_its_own_run(case, case1_b3):
    big = case1_b3 if case == "case1" else simulate(short_cfg(case, batch=3, seed=5))
    alone = simulate(short_cfg(case, batch=1, seed=5))
    bigger = simulate(short_cfg(case, batch=4, seed=5))
    # bit for bit: the plant avoids kernels whose rounding depends on the batch size (see plant.py)
    for k in KEYS:
        a = big.arrays[k]
        np.testing.assert_array_equal(a[:, :1], alone.arrays[k], err_msg=k)
        np.testing.assert_array_equal(a, bigger.arrays[k][:, :3], err_msg=k)
    for name, v in big.per_ship.items():
        np.testing.assert_array_equal(v, bigger.per_ship[name][:3], err_msg=name)
        np.testing.assert_array_equal(v[:1], alone.per_ship[name], err_msg=name)
    # the ships are a Monte Carlo sample: different noise, different trajectories
    g = big.arrays["gamma_tilde"]
    assert not np.array_equal(g[:, 0], g[:, 1]) and np.abs(g[20:]).min() > 0
    assert np.abs(big.arrays["eta"][-1, 0] - big.arrays["eta"][-1, 1]).max() > 1e-6


def test_seed_changes_the_noise(case1_b3):
    other = simulate(short_cfg("case1", batch=3, seed=6))
    assert not np.array_equal(other.arrays["gamma"], case1_b3.arrays["gamma"])


# --------------------------------------------------------------------------
# What is recorded, and how the step is wired (D6, D11)
# --------------------------------------------------------------------------

def test_array_shapes_and_initial_state(case1_b3):
    a = case1_b3.arrays
    T = 50
    assert a["t"].shape == (T + 1,) and a["t"][-1] == pytest.approx(1.0)
    for k in ("eta", "nu", "eta_d"):
        assert a[k].shape == (T + 1, 3, 3), k
    for k in ("U", "u_tdc", "gamma", "gamma_tilde"):
        assert a[k].shape == (T, 3, 3), k
    # D11: eta(0) = eta_d(0) (offset 0) = (5, 0, 0) on the circle, nu(0) = 0
    assert a["eta"][0].tolist() == [[5.0, 0.0, 0.0]] * 3 and not a["nu"][0].any()
    assert (a["diverged_step"] == -1).all() and case1_b3.diverged == []


def test_gamma_is_the_held_disturbance_before_frame_maps(case1_b3):
    cfg = case1_b3.config
    dist = Disturbance(cfg.disturbance, cfg.steps, cfg.sim.dt, 3, cfg.seed, F64, "cpu")
    np.testing.assert_array_equal(case1_b3.arrays["gamma"], dist.stochastic.numpy())
    assert not case1_b3.arrays["gamma"][:10].any()            # off before t = 0.2 s (step 10)


def test_steps_are_rk4_with_held_inputs(case1_b3):
    """eta_{k+1}, nu_{k+1} = RK4(eta_k, nu_k; U_k, Gamma_k held) for every recorded step (D6)."""
    a = case1_b3.arrays
    params = ShipParams.build()
    flat = lambda x: torch.as_tensor(x.reshape(-1, 3))     # noqa: E731  (T * B ships at once)
    e1, n1 = rk4_step(params, "paper-eq1", flat(a["eta"][:-1]), flat(a["nu"][:-1]), flat(a["U"]),
                      flat(a["gamma"]), 0.02)
    np.testing.assert_allclose(e1.numpy(), a["eta"][1:].reshape(-1, 3), rtol=0, atol=1e-12)
    np.testing.assert_allclose(n1.numpy(), a["nu"][1:].reshape(-1, 3), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a["U"], a["u_tdc"])          # TDC alone: U = u_TDC


def test_streamed_metrics_equal_numpy_recomputation(case1_b3):
    a = case1_b3.arrays
    e = a["eta_d"] - a["eta"]
    e[..., 2] = (e[..., 2] + math.pi) % (2 * math.pi) - math.pi     # D15
    ref = metrics_from_arrays(a["t"], e, a["U"], 0.02, 0.5)
    cfg = short_cfg("case1", "metrics.t_after=0.5", batch=3, seed=5)
    per_ship = simulate(cfg).per_ship
    for k, v in ref.items():
        np.testing.assert_allclose(per_ship[k], v, rtol=1e-10, atol=1e-14, err_msg=k)
    agg = case1_b3.aggregate["rmse_x_all"]
    x = case1_b3.per_ship["rmse_x_all"]
    assert agg["n"] == 3 and agg["mean"] == pytest.approx(x.mean()) and agg["std"] == pytest.approx(x.std(ddof=1))


def test_record_every_subsamples_but_metrics_use_every_step(case1_b3):
    sub = simulate(short_cfg("case1", "record.every=7", batch=3, seed=5))
    idx = [0, 7, 14, 21, 28, 35, 42, 49, 50]                         # the final state is always kept
    assert sub.arrays["step_index"].tolist() == idx
    np.testing.assert_allclose(sub.arrays["t"], np.array(idx) * 0.02)
    np.testing.assert_array_equal(sub.arrays["eta"], case1_b3.arrays["eta"][idx])
    np.testing.assert_array_equal(sub.arrays["U"], case1_b3.arrays["U"][idx[:-1]])
    for k, v in case1_b3.per_ship.items():
        np.testing.assert_array_equal(sub.per_ship[k], v)


def test_float32_run(case1_b3):
    r = simulate(short_cfg("case1", batch=3, seed=5, dtype="float32"))
    assert r.arrays["eta"].dtype == np.float32
    np.testing.assert_allclose(r.arrays["eta"], case1_b3.arrays["eta"], atol=2e-4)


# --------------------------------------------------------------------------
# Divergence
# --------------------------------------------------------------------------

class BlowUp(Controller):
    """TDC, except that from step k0 on ship ``ship`` gets U = value (a test-only controller)."""

    record_fields = {"u_tdc": (3,)}

    def __init__(self, cfg, ship, k0, value):
        self.inner = TDCController.from_config(cfg)
        self.ship, self.k0, self.value = ship, k0, value

    def reset(self, batch, dtype, device, episode=0):
        self.inner.reset(batch, dtype, device, episode)

    def act(self, k, obs, ref):
        U, info = self.inner.act(k, obs, ref)
        if k >= self.k0:
            U = U.clone()
            U[self.ship] = self.value
        return U, info


# the reason names the component and the bound it crossed
@pytest.mark.parametrize("value, reason", [(1e9, r"\|x\| = 1\.7\d*e\+37 > sim\.position_bound = 1000"),
                                           (float("nan"), r"x = nan \(not finite\)")])
def test_diverging_ship_reported_and_others_untouched(tmp_path, capsys, case1_b3_eager, value, reason):
    case1_b3 = case1_b3_eager
    cfg = case1_b3.config
    res = Simulation(cfg, controller=BlowUp(cfg, ship=1, k0=5, value=value)).run()
    # U_5 = 1e9 N gives |nu_6| ~ 1e9 h / 25.8 >> velocity_bound = 1e3: diverged at step 6
    assert re.fullmatch(reason, res.diverged[0].pop("reason")), res.diverged
    assert res.diverged == [{"ship": 1, "step": 6, "t": 0.12}]
    assert "acship: ship 1 diverged at step 6" in capsys.readouterr().err
    a = res.arrays
    assert np.isnan(a["eta"][6:, 1]).all() and np.isnan(a["nu"][6:, 1]).all()
    assert np.isfinite(a["eta"][:6, 1]).all()
    assert np.isnan(a["U"][6:, 1]).all() and np.isnan(a["u_tdc"][6:, 1]).all()
    assert a["diverged_step"].tolist() == [-1, 6, -1]
    for k in KEYS:                                    # the other ships run on, untouched
        np.testing.assert_array_equal(a[k][:, [0, 2]], case1_b3.arrays[k][:, [0, 2]], err_msg=k)
    assert math.isnan(res.per_ship["rmse_x_all"][1])
    np.testing.assert_array_equal(res.per_ship["rmse_x_all"][[0, 2]], case1_b3.per_ship["rmse_x_all"][[0, 2]])
    assert res.aggregate["rmse_x_all"]["n"] == 2

    out = write_run(tmp_path / "run", res)            # all outputs are still written
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_diverged"] == 1 and m["diverged"][0]["ship"] == 1 and m["diverged"][0]["step"] == 6
    assert m["per_ship"]["rmse_x_all"][1] is None     # NaN -> null in JSON
    with np.load(out / "trajectory.npz") as z:
        assert np.isnan(z["eta"][6:, 1]).all() and z["diverged_step"].tolist() == [-1, 6, -1]
    assert (out / "config.toml").is_file()


def test_every_ship_diverged(case1_b3):
    cfg = short_cfg("case1", "sim.duration=3.0", batch=2, seed=5)
    ctrl = BlowUp(cfg, ship=slice(None), k0=2, value=1e9)
    res = Simulation(cfg, controller=ctrl).run()
    assert [d["step"] for d in res.diverged] == [3, 3]
    assert np.isnan(res.arrays["eta"][3:]).all() and res.arrays["eta"].shape == (151, 2, 3)
    assert res.aggregate["rmse_x_all"]["n"] == 0
