"""Backstepping (acship/control/backstepping.py): one step against the design written out in numpy with
explicit matrices (R_dot by central differences), the Lyapunov function decreasing along nominal
closed-loop runs, convergence, a model error, bad parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import acship
from acship.config import ConfigError
from acship.control.backstepping import BacksteppingController
from acship.control.base import Observation, Reference
from acship.plant.cybership2 import DAMPING_PRESETS, INERTIA_PRESETS

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "research/configs"
NOMINAL = ["disturbance.stochastic_windows=[]", "disturbance.stochastic_delta=[]",
           "disturbance.deterministic_windows=[]", "initial.offset=[0.5, -0.4, 0.3]"]


def R(psi):
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def C_matrix(M, nu):
    """C(nu) of D2 (rigid body plus added mass for a symmetric M, m12 = m13 = 0)."""
    u, v, r = nu
    a, b = M[1, 1] * v + M[1, 2] * r, M[0, 0] * u
    return np.array([[0.0, 0.0, -a], [0.0, 0.0, b], [a, -b, 0.0]])


def D_matrix(tab, nu):
    """D(nu) of eq. 52 (D3): d11 = c0 + c1 |u| + c2 u^2, the others c0 + c1 |v| + c2 |r|."""
    u, v, r = nu
    f = {k: tab[k][0] + tab[k][1] * abs(v) + tab[k][2] * abs(r) for k in ("d22", "d23", "d32", "d33")}
    d11 = tab["d11"][0] + tab["d11"][1] * abs(u) + tab["d11"][2] * u * u
    return np.array([[d11, 0.0, 0.0], [0.0, f["d22"], f["d23"]], [0.0, f["d32"], f["d33"]]])


def test_one_step_against_the_design_in_numpy():
    M, tab = np.array(INERTIA_PRESETS["paper"]), DAMPING_PRESETS["paper"]
    lam, kp, kd = np.array([0.8, 1.2, 0.5]), np.array([20.0, 30.0, 3.0]), np.array([10.0, 15.0, 2.0])
    c = BacksteppingController(BacksteppingController.Params(lam=list(lam), kp=list(kp), kd=list(kd)), h=0.02,
                               velocity="measured")
    c.reset(1, torch.float64, "cpu")
    eta, nu = np.array([1.0, -0.5, 0.7]), np.array([0.4, -0.2, 0.15])
    eta_d, eta_d_dot, eta_d_ddot = np.array([1.2, -0.3, 0.6]), np.array([0.3, 0.5, 0.05]), np.array([-0.1, 0.2, 0.0])
    ref = Reference(*(torch.tensor(x[None]) for x in (eta_d, eta_d_dot, eta_d_ddot)))
    U, info = c.act(0, Observation(torch.tensor(eta[None]), nu=torch.tensor(nu[None])), ref)
    # by hand (module docstring), R_dot^T by a central difference along psi_dot = r
    psi, r, d = eta[2], nu[2], 1e-6
    z1 = eta - eta_d
    z1_dot = R(psi) @ nu - eta_d_dot
    alpha1 = R(psi).T @ (eta_d_dot - lam * z1)
    RdotT = (R(psi + r * d).T - R(psi - r * d).T) / (2 * d)
    alpha1_dot = RdotT @ (eta_d_dot - lam * z1) + R(psi).T @ (eta_d_ddot - lam * z1_dot)
    z2 = nu - alpha1
    tau = M @ alpha1_dot + C_matrix(M, nu) @ alpha1 + D_matrix(tab, nu) @ nu - R(psi).T @ (kp * z1) - kd * z2
    np.testing.assert_allclose(U[0].numpy(), R(psi) @ tau, rtol=1e-8, atol=1e-9)
    V = 0.5 * z1 @ (kp * z1) + 0.5 * z2 @ M @ z2
    assert float(info["V"][0]) == pytest.approx(V, rel=1e-13)
    assert float(info["V_dot_model"][0]) == pytest.approx(-(kp * lam) @ (z1 * z1) - kd @ (z2 * z2), rel=1e-13)


@pytest.mark.parametrize("case", [1, 2])
def test_lyapunov_function_decreases_along_nominal_runs(case):
    """V = 1/2 z1^T Kp z1 + 1/2 z2^T M z2 with the true nu (velocity = 'measured'), no disturbance: dV/dt < 0
    at every step until V reaches the floor the zero-order hold leaves (1e-5 of V(0)), and the sampled dV/dt
    agrees with the design's V_dot = -z1^T Kp Lambda z1 - z2^T Kd z2 (continuous time) to 10%."""
    cfg = acship.load_config(CFG / f"case{case}_tdc.toml",
                             ["controller.kind=backstepping", "controller.velocity=measured", *NOMINAL])
    a = acship.simulate(cfg).arrays
    V, V_dot = a["V"][:, 0], a["V_dot_model"][:, 0]
    h = cfg.sim.dt
    dV = np.diff(V) / h
    live = V[:-1] > 1e-5 * V[0]
    assert live[:100].all() and (dV[live] < 0).all()
    mid = V[1:-1] > 1e-3 * V[0]
    central = (V[2:] - V[:-2]) / (2 * h)
    np.testing.assert_allclose(central[mid], V_dot[1:-1][mid], rtol=0.1)
    assert V[-1] < 1e-5 * V[0]


def test_default_closed_loop_converges_and_a_model_error_costs_accuracy():
    """Default settings (D13 difference velocity): the exact model converges to the ZOH floor; a 30% light
    inertia and no damping in the model leave a larger error."""
    errs = {}
    for scale in ("1.0", "0.7"):
        p = "{}" if scale == "1.0" else f"{{inertia_scale = {scale}, damping_scale = 0.0}}"
        cfg = acship.load_config(CFG / "case1_tdc.toml", ["controller.kind=backstepping", f"controller.params={p}",
                                                          *NOMINAL])
        a = acship.simulate(cfg).arrays
        errs[scale] = np.abs(a["eta_d"][-250:, 0] - a["eta"][-250:, 0]).max()
    assert errs["1.0"] < 5e-3 and errs["0.7"] > 2 * errs["1.0"]


@pytest.mark.parametrize("params, message", [
    ("{kd = [1.0, 0.0, 1.0]}", r"controller\.params\.kd: \[1\.0, 0\.0, 1\.0\] is out of range; "
                               r"allowed: every value > 0"),
    ("{inertia_scale = -1.0}", r"controller\.params\.inertia_scale: -1\.0 is out of range; allowed: every value > 0"),
    ("{k1 = 1.0}", r"unknown key 'controller\.params\.k1' for controller 'backstepping'; allowed keys: lam, kp, kd, "
                   r"inertia_scale, damping_scale"),
])
def test_bad_parameters_are_one_line_errors(params, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(CFG / "case1_tdc.toml", ["controller.kind=backstepping", f"controller.params={params}"])
