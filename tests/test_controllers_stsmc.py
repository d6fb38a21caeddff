"""ST-SMC + TDE (acship/control/stsmc.py): three steps against the law written out in numpy, the TDE is
TDC's own, closed-loop convergence on the nominal plant, bad parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import acship
from acship.config import ConfigError
from acship.control.base import Observation, Reference
from acship.control.stsmc import STSMCController
from acship.control.tdc import TDCController

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "research/configs"
NOMINAL = ["disturbance.stochastic_windows=[]", "disturbance.stochastic_delta=[]",
           "disturbance.deterministic_windows=[]", "initial.offset=[0.3, -0.2, 0.1]"]


def test_three_steps_against_the_law_in_numpy():
    h, mbar, lam, k1, k2 = 0.1, np.array([2.0, 3.0, 0.5]), np.array([1.0, 2.0, 0.5]), np.array([0.7, 1.2, 0.3]), \
        np.array([0.4, 0.1, 0.9])
    c = STSMCController(STSMCController.Params(lam=list(lam), k1=list(k1), k2=list(k2)), h=h, mbar=list(mbar))
    assert isinstance(c.tde, TDCController)              # the TDE is TDC's (eq. 16-18), not a copy
    c.reset(1, torch.float64, "cpu")
    etas = [np.array([0.1, -0.2, 0.3]), np.array([0.12, -0.17, 0.31]), np.array([0.15, -0.13, 0.33])]
    eta_d, eta_d_dot, eta_d_ddot = np.array([0.3, 0.1, 0.2]), np.array([0.2, 0.4, -0.1]), np.array([0.05, -0.3, 0.2])
    ref = Reference(*(torch.tensor(x[None]) for x in (eta_d, eta_d_dot, eta_d_ddot)))
    # by hand: D14 start (past samples = eta(0), u(-h) = 0), eta_dot by backward difference (D13)
    u_prev, z, hist = np.zeros(3), np.zeros(3), [etas[0], etas[0]]
    for k, eta in enumerate(etas):
        eta_dot = (eta - hist[-1]) / h
        acc_prev = (eta - 2 * hist[-1] + hist[-2]) / h ** 2
        e, e_dot = eta_d - eta, eta_d_dot - eta_dot
        s = e_dot + lam * e
        u = u_prev - mbar * acc_prev + mbar * (eta_d_ddot + lam * e_dot + k1 * np.sqrt(np.abs(s)) * np.sign(s) + z)
        U, info = c.act(k, Observation(torch.tensor(eta[None])), ref)
        np.testing.assert_allclose(U[0].numpy(), u, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(info["s"][0].numpy(), s, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(info["z_st"][0].numpy(), z, rtol=1e-13, atol=1e-15)
        u_prev, z, hist = u, z + h * k2 * np.sign(s), [hist[-1], eta]
    assert np.abs(z).min() > 0


@pytest.mark.parametrize("case, bound", [(1, 5e-3), (2, 0.05)])
def test_closed_loop_converges_on_the_nominal_plant(case, bound):
    """No disturbance, 0.3 m / 0.1 rad start offset; case 2 with its mistuned Mbar (D12) converges more slowly."""
    cfg = acship.load_config(CFG / f"case{case}_tdc.toml", ["controller.kind=stsmc", *NOMINAL])
    a = acship.simulate(cfg).arrays
    e = np.abs(a["eta_d"][:, 0] - a["eta"][:, 0])
    assert e[0].max() == pytest.approx(0.3)
    assert e[-250:].max() < bound                       # the last 5 s
    assert np.abs(a["s"][-250:, 0]).max() < 10 * bound  # on (near) the sliding surface


@pytest.mark.parametrize("params, message", [
    ("{k1 = [0.0, 1.0, 1.0]}", r"controller\.params\.k1: \[0\.0, 1\.0, 1\.0\] is out of range; "
                               r"allowed: every value > 0"),
    ("{lam = [1.0, -1.0, 1.0]}", r"controller\.params\.lam: .* allowed: every value > 0"),
    ("{kp = 1.0}", r"unknown key 'controller\.params\.kp' for controller 'stsmc'; allowed keys: lam, k1, k2"),
])
def test_bad_parameters_are_one_line_errors(params, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(CFG / "case1_tdc.toml", ["controller.kind=stsmc", f"controller.params={params}"])


def test_runs_with_the_ekf_and_keeps_its_integral_apart_from_the_measurements():
    """ST-SMC records its integral as z_st: the sensors' z (T + 1 samples) and it (T samples) are two arrays."""
    cfg = acship.load_config(CFG / "case1_stsmc.toml", ["sim.duration=0.2", "sensors.enabled=true",
                                                        'estimator.kind="ekf"'], batch=2)
    a = acship.simulate(cfg).arrays
    assert a["z"].shape == (cfg.steps + 1, 2, 3) and a["z_st"].shape == (cfg.steps, 2, 3)


def test_a_record_field_that_the_observer_also_records_is_refused_by_name():
    from acship.engine.runner import simulate

    cfg = acship.load_config(CFG / "case1_stsmc.toml", ["sim.duration=0.1", "sensors.enabled=true"], batch=1)
    ctrl = STSMCController(STSMCController.Params(), h=cfg.sim.dt, mbar=cfg.controller.mbar)
    ctrl.record_fields = {"z": (3,)}
    with pytest.raises(ValueError, match=r"records z, which the observer .* records too"):
        simulate(cfg, controller=ctrl)
