"""NMPC's body-frame input limit (``controller.params.tau_max``, acship/control/mpc.py): the IPOPT optimum
against scipy's SLSQP with the same limit as nonlinear constraints on the plant's own RK4, a closed loop
under CyberShip II's actuators whose body-frame demand stays inside the limit, and bad values.

CasADi is the extra CI installs (scripts/install.sh), so these tests do not skip without it."""

from __future__ import annotations

from pathlib import Path

import casadi  # noqa: F401  (the extra under test: an ImportError here is a failure, not a skip)
import numpy as np
import pytest
import torch
from scipy.optimize import minimize

import acship
from acship.config import ConfigError
from acship.control.mpc import MPCController, MPCProblem
from acship.plant.cybership2 import ShipParams, rk4_step

ROOT = Path(__file__).resolve().parents[1]
TDC1 = str(ROOT / "research/configs/case1_tdc.toml")
#: CyberShip II's actuators at rest, each axis alone (docs/ACTUATORS.md, max_forces at u = 0)
ENVELOPE = [8.11, 2.68, 2.22]


def _body(psi: float, U: np.ndarray) -> np.ndarray:
    """tau = R(psi)^T U (D4), by hand."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([c * U[0] + s * U[1], -s * U[0] + c * U[1], U[2]])


def test_the_body_frame_limit_matches_scipy_with_the_same_constraints():
    """N = 3 steps of 0.1 s from a heading of 0.9 rad turning at 0.4 rad/s, a reference 2 m off: the body-frame
    limit binds.  IPOPT's U_0..U_2 (multiple shooting) equal SLSQP's (single shooting through
    acship.plant.cybership2.rk4_step, exact |.|), where SLSQP holds |R(psi_j)^T U_j| <= tau_max with psi_j the
    heading its own RK4 predicts at the start of step j."""
    N, dt = 3, 0.1
    p = MPCController.Params(horizon=N, dt_mpc=dt, q=[100.0, 100.0, 20.0], r=[1e-2, 1e-2, 1e-1],
                             r_rate=[1e-2, 1e-2, 1e-2], u_max=[50.0, 50.0, 10.0], tau_max=ENVELOPE, tol=1e-10)
    sp = ShipParams.build()
    prob = MPCProblem(p, sp.M.numpy(), sp.damping.numpy())
    assert prob.n_g == 9 * N                      # 6 N dynamics rows + 3 N body-frame rows
    x0 = np.array([0.0, 0.0, 0.9, 0.2, 0.05, 0.4])
    eta_d, eta_d_dot, eta_d_ddot, u_prev = [2.0, 1.0, 1.2], [0.3, 0.2, 0.0], [0.0, 0.0, 0.0], [4.0, 1.0, 0.5]
    param = np.concatenate([x0, eta_d, eta_d_dot, eta_d_ddot, u_prev])
    u0, nxt, ok, status, _, _ = prob.solve(param, None)
    assert ok and status == "Solve_Succeeded"
    W = nxt[0][:3 * N].reshape(N, 3)

    def rollout(w):
        eta, nu = torch.tensor(x0[None, :3]), torch.tensor(x0[None, 3:])
        etas, psis = [], []
        for j in range(N):
            psis.append(float(eta[0, 2]))
            eta, nu = rk4_step(sp, "paper-eq1", eta, nu, torch.tensor(w[3 * j:3 * j + 3][None]),
                               torch.zeros(1, 3, dtype=torch.float64), dt)
            etas.append(eta[0].numpy())
        return etas, psis

    def cost(w):
        etas, _ = rollout(w)
        J, prev = 0.0, np.array(u_prev)
        for j in range(N):
            Uj, t = w[3 * j:3 * j + 3], dt * (j + 1)
            err = etas[j] - (np.array(eta_d) + t * np.array(eta_d_dot) + 0.5 * t * t * np.array(eta_d_ddot))
            du = Uj - prev
            J += err @ (np.array(p.q) * err) + Uj @ (np.array(p.r) * Uj) + du @ (np.array(p.r_rate) * du)
            prev = Uj
        return J

    def slack(w):                                 # >= 0: tau_max - |tau_j| per axis and step
        _, psis = rollout(w)
        tau = np.concatenate([_body(psis[j], w[3 * j:3 * j + 3]) for j in range(N)])
        lim = np.tile(ENVELOPE, N)
        return np.concatenate([lim - tau, lim + tau])

    ref = minimize(cost, W.ravel(), method="SLSQP", bounds=[(-50, 50), (-50, 50), (-10, 10)] * N,
                   constraints=[{"type": "ineq", "fun": slack}], options={"ftol": 1e-14, "maxiter": 500})
    assert ref.success
    tau0 = _body(x0[2], u0)
    assert np.abs(tau0).max() > 0.99 * min(ENVELOPE)                   # the limit binds at U_0
    assert (np.abs(tau0) <= np.array(ENVELOPE) * (1 + 1e-6)).all()
    np.testing.assert_allclose(W.ravel(), ref.x, rtol=1e-3, atol=1e-3)


def test_under_the_actuators_the_body_frame_demand_stays_in_the_envelope():
    """case1_cs2act, 2 ships, 2 s at 10 Hz: at every solve step (every 5th), U turned into the body frame at the
    measured heading lies within tau_max (the NLP's X_0 heading is the measured one; between solves the held U
    turns with the ship), and no solve fails."""
    cfg = acship.load_config(str(ROOT / "acship/config/presets/case1_cs2act.toml"), [
        "controller.kind=mpc", "sim.duration=2", f"controller.params={{hold = 5, tau_max = {ENVELOPE}}}"], batch=2)
    r = acship.simulate(cfg)
    U = np.asarray(r.arrays["U"])                        # U_k over step k; eta has the final sample too
    psi = np.asarray(r.arrays["eta"])[:U.shape[0], :, 2]
    c, s = np.cos(psi), np.sin(psi)
    tau = np.stack([c * U[..., 0] + s * U[..., 1], -s * U[..., 0] + c * U[..., 1], U[..., 2]], -1)
    tau = tau[::5]
    assert (np.abs(tau) <= np.array(ENVELOPE) * (1 + 1e-6)).all() and np.abs(tau[..., 0]).max() > 8.0
    assert not r.diverged and (np.asarray(r.arrays["solver_failed"]) == 0).all()


@pytest.mark.parametrize("value, message", [
    ("[1.0, 2.0]", r"controller\.params\.tau_max: \[1\.0, 2\.0\]; allowed: \[\] or three values > 0"),
    ("[8.0, -1.0, 2.0]", r"controller\.params\.tau_max: .* allowed: every value > 0"),
])
def test_bad_tau_max_is_a_one_line_error(value, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(TDC1, ["controller.kind=mpc", f"controller.params={{tau_max = {value}}}"])
