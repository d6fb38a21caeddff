"""LADRC (acship/control/adrc.py): Gao's bandwidth parameterisation, two steps against the law in numpy,
the ESO recovering a constant disturbance on an exact double integrator, the ship's nominal loop
tightening with the observer bandwidth, bad parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import acship
from acship.config import ConfigError
from acship.control.adrc import ADRCController, eso_gains
from acship.control.base import Observation, Reference
from acship.plant.cybership2 import ShipParams

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "research/configs"
NOMINAL = ["disturbance.stochastic_windows=[]", "disturbance.stochastic_delta=[]",
           "disturbance.deterministic_windows=[]", "initial.offset=[0.3, -0.2, 0.1]"]


def test_eso_gains_put_all_observer_poles_at_minus_w_o():
    for w in (0.5, 3.0, 12.0):
        np.testing.assert_allclose([1.0, *eso_gains(w)], np.poly([-w, -w, -w]), rtol=1e-14)   # (s + w_o)^3


def test_two_steps_against_the_law_in_numpy():
    h, w_c, w_o = 0.05, np.array([1.5, 2.0, 3.0]), np.array([6.0, 8.0, 10.0])
    c = ADRCController(ADRCController.Params(w_c=list(w_c), w_o=list(w_o)), h=h, plant_params=ShipParams.build())
    c.reset(1, torch.float64, "cpu")
    b0 = 1.0 / np.array([25.8, 33.8, 2.76])                       # diag(M) of D1's paper inertia
    b1, b2, b3 = 3 * w_o, 3 * w_o ** 2, w_o ** 3
    eta_d, eta_d_dot, eta_d_ddot = np.array([1.0, 2.0, 0.5]), np.array([0.3, -0.1, 0.02]), np.array([0.1, 0.2, 0.0])
    ref = Reference(*(torch.tensor(x[None]) for x in (eta_d, eta_d_dot, eta_d_ddot)))
    ys = [np.array([0.8, 2.1, 0.45]), np.array([0.82, 2.09, 0.46])]
    z1, z2, z3 = ys[0].copy(), np.zeros(3), np.zeros(3)                    # z(0) = [eta(0), 0, 0]
    for k, y in enumerate(ys):
        u = (eta_d_ddot + w_c ** 2 * (eta_d - z1) + 2 * w_c * (eta_d_dot - z2) - z3) / b0
        U, info = c.act(k, Observation(torch.tensor(y[None])), ref)
        np.testing.assert_allclose(U[0].numpy(), u, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(info["f_hat"][0].numpy(), z3, atol=1e-15)
        ey = y - z1
        z1, z2, z3 = z1 + h * (z2 + b1 * ey), z2 + h * (z3 + b2 * ey + b0 * u), z3 + h * b3 * ey
    assert np.abs(z3).min() > 0


def test_eso_recovers_a_constant_disturbance_on_an_exact_double_integrator():
    """y_ddot = f + b0 u per axis with u held over each step (exact discretisation), f constant: the ESO's
    z3 converges to f and y to the reference, as the law says for this plant (Gao 2003)."""
    h, b0, f = 0.02, 1.0 / np.array([25.8, 33.8, 2.76]), np.array([0.7, -0.4, 0.25])
    M = ShipParams.build()
    c = ADRCController(h=h, plant_params=M)
    c.reset(1, torch.float64, "cpu")
    ref = Reference(*(torch.tensor([[1.0, -1.0, 0.5]]), torch.zeros(1, 3, dtype=torch.float64),
                      torch.zeros(1, 3, dtype=torch.float64)))
    y, yd = np.zeros(3), np.zeros(3)
    for k in range(500):                                         # 10 s
        U, info = c.act(k, Observation(torch.tensor(y[None])), ref)
        a = f + b0 * U[0].numpy()
        y, yd = y + h * yd + 0.5 * h * h * a, yd + h * a
    np.testing.assert_allclose(info["f_hat"][0].numpy(), f, atol=1e-6)
    np.testing.assert_allclose(y, [1.0, -1.0, 0.5], atol=1e-6)


def test_nominal_ship_loop_tightens_with_the_observer_bandwidth():
    """On CyberShip II the axes are coupled and rotate, all of it in f: the residual tracking error is the ESO's
    lag, which shrinks as w_o grows (fourfold w_o: at least halved), and stays bounded well below the start's."""
    res = {}
    for w_o in (10.0, 40.0):
        cfg = acship.load_config(CFG / "case1_tdc.toml", ["controller.kind=adrc", *NOMINAL,
                                                          f"controller.params={{w_o = [{w_o}, {w_o}, {w_o}]}}"])
        a = acship.simulate(cfg).arrays
        res[w_o] = np.abs(a["eta_d"][-500:, 0] - a["eta"][-500:, 0]).max()
    assert res[10.0] < 0.3 * 0.3 and res[40.0] < 0.5 * res[10.0]


@pytest.mark.parametrize("params, message", [
    ("{w_c = [1.0, -2.0, 1.0]}", r"controller\.params\.w_c: \[1\.0, -2\.0, 1\.0\] is out of range; allowed: every "
                                 r"value > 0"),
    ("{w_o = [10.0, 60.0, 10.0]}", r"controller\.params\.w_o: \[10\.0, 60\.0, 10\.0\] with sim\.dt = 0\.02 gives "
                                   r"w_o h >= 1; allowed: every value < 50"),
    ("{b0 = 1.0}", r"unknown key 'controller\.params\.b0' for controller 'adrc'; allowed keys: w_c, w_o, "
                   r"inertia_scale"),
])
def test_bad_parameters_are_one_line_errors(params, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(CFG / "case1_tdc.toml", ["controller.kind=adrc", f"controller.params={params}"])
