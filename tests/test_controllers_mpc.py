"""NMPC (acship/control/mpc.py, the optional extra 'mpc'): the CasADi model against the plant's eq. 1, the
IPOPT optimum against scipy on the plant's own RK4, input limits, warm start and solve time, a solver
failure kept to its ship, the worker pool, the missing extra and bad parameters.

CasADi is the extra CI installs (scripts/install.sh), so these tests do not skip without it."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import casadi  # noqa: F401  (the extra under test: an ImportError here is a failure, not a skip)
import numpy as np
import pytest
import torch
from scipy.optimize import minimize

import acship
from acship.cli import main
from acship.config import ConfigError
from acship.control import mpc
from acship.control.mpc import MPCController, MPCProblem, model_rhs
from acship.plant.cybership2 import ShipParams, derivative_reference, rk4_step

ROOT = Path(__file__).resolve().parents[1]
TDC1 = str(ROOT / "research/configs/case1_tdc.toml")
NOMINAL = ["disturbance.stochastic_windows=[]", "disturbance.stochastic_delta=[]", "initial.offset=[0.3, -0.2, 0.1]"]


def test_the_casadi_model_is_the_plant_of_eq_1():
    sp = ShipParams.build()
    M, D = sp.M.numpy(), sp.damping.numpy()
    x = casadi.SX.sym("x", 6)
    U = casadi.SX.sym("U", 3)
    f = casadi.Function("f", [x, U], [model_rhs(casadi, M, D, x, U)])
    for state, inp in [([1.0, -2.0, 0.7, 0.5, -0.3, 0.2], [3.0, -4.0, 0.5]), ([0.0, 0.0, -2.5, -0.8, 0.4, -0.3],
                                                                              [-1.0, 2.0, -0.2])]:
        got = np.asarray(f(state, inp)).ravel()
        eta, nu = torch.tensor([state[:3]], dtype=torch.float64), torch.tensor([state[3:]], dtype=torch.float64)
        ed, nd = derivative_reference(sp, "paper-eq1", eta, nu, torch.tensor([inp], dtype=torch.float64),
                                      torch.zeros(1, 3, dtype=torch.float64))
        # |y| ~ sqrt(y^2 + 1e-6) in the model: off by below 1e-6 / (2 |y|) per coefficient
        np.testing.assert_allclose(got, np.concatenate([ed[0].numpy(), nd[0].numpy()]), rtol=0, atol=1e-4)


def test_the_ipopt_optimum_matches_scipy_on_the_plants_own_rk4():
    """N = 3 steps of 0.1 s, one input bound active: U_0 from IPOPT (multiple shooting) equals SLSQP's (single
    shooting through acship.plant.cybership2.rk4_step, exact |.|) on the cost of the module docstring."""
    p = MPCController.Params(horizon=3, dt_mpc=0.1, q=[100.0, 50.0, 20.0], r=[1e-2, 1e-2, 1e-1],
                             r_rate=[1e-2, 1e-2, 1e-2], u_max=[50.0, 50.0, 0.1], tol=1e-10)
    sp = ShipParams.build()
    prob = MPCProblem(p, sp.M.numpy(), sp.damping.numpy())
    x0 = np.array([1.0, -0.5, 0.3, 0.6, -0.4, 0.25])
    eta_d, eta_d_dot, eta_d_ddot, u_prev = [1.1, -0.4, 0.45], [0.5, 0.3, 0.05], [0.0, 0.1, 0.0], [5.0, -3.0, 1.0]
    param = np.concatenate([x0, eta_d, eta_d_dot, eta_d_ddot, u_prev])
    u0, _, ok, status, _, seconds = prob.solve(param, None)
    assert ok and status == "Solve_Succeeded" and seconds > 0

    def cost(w):
        eta, nu = torch.tensor(x0[None, :3]), torch.tensor(x0[None, 3:])
        J, prev = 0.0, np.array(u_prev)
        for j in range(3):
            Uj = w[3 * j:3 * j + 3]
            eta, nu = rk4_step(sp, "paper-eq1", eta, nu, torch.tensor(Uj[None]), torch.zeros(1, 3, dtype=torch.float64),
                               0.1)
            t = 0.1 * (j + 1)
            err = eta[0].numpy() - (np.array(eta_d) + t * np.array(eta_d_dot) + 0.5 * t * t * np.array(eta_d_ddot))
            du = Uj - prev
            J += err @ (np.array(p.q) * err) + Uj @ (np.array(p.r) * Uj) + du @ (np.array(p.r_rate) * du)
            prev = Uj
        return J

    ref = minimize(cost, np.tile(u0, 3), method="SLSQP", bounds=[(-50, 50), (-50, 50), (-0.1, 0.1)] * 3,
                   options={"ftol": 1e-14, "maxiter": 500})
    assert abs(u0[2]) == pytest.approx(0.1, abs=1e-6)            # the yaw bound is active
    np.testing.assert_allclose(u0, ref.x[:3], rtol=1e-3, atol=1e-3)


def test_closed_loop_on_the_nominal_plant_within_limits_warm_started_and_timed():
    """The ship starts at rest on a path moving at 1 m/s: the input saturates, the error first grows, then
    settles to the small bias that R (a weight on U itself) leaves on a curved path."""
    cfg = acship.load_config(TDC1, ["controller.kind=mpc", "sim.duration=8", *NOMINAL,
                                    "controller.params={u_max = [30.0, 30.0, 5.0]}"], batch=2)
    r = acship.simulate(cfg)
    a = r.arrays
    e = np.abs(a["eta_d"][:, :] - a["eta"][:, :])
    assert e[0].max() == pytest.approx(0.3) and e.max() > 0.5 and e[-50:].max() < 0.02 and not r.diverged
    assert (np.abs(a["U"]) <= np.array([30.0, 30.0, 5.0]) + 1e-6).all()
    assert np.abs(a["U"][:10, :, 1]).max() == pytest.approx(30.0, abs=1e-6)     # the start saturates
    st = a["solve_time"]
    assert st.shape == (400, 2) and np.isfinite(st).all() and (st > 0).all()
    it = a["solver_iterations"]
    assert it[1:].mean() < it[0].mean()          # warm-started from the previous solution
    assert (a["solver_failed"] == 0).all() and a["mpc_failures"].shape == (0, 2)
    assert r.per_ship["mpc_solve_time_mean"] == pytest.approx(st.mean(0), rel=1e-9)


def test_a_solver_failure_is_kept_to_its_ship_and_step(monkeypatch, caplog):
    """Ship 1 fails at step 2: recorded there, its input NaN, the runner marks it diverged at step 3; ships 0
    and 2 are those of a run without the failure, bit for bit."""
    sets = ["controller.kind=mpc", "sim.duration=0.2"]
    clean = acship.simulate(acship.load_config(TDC1, sets, batch=3)).arrays
    orig, calls = MPCProblem.solve, []

    def failing(self, param, warm):
        out = orig(self, param, warm)
        calls.append(1)
        if len(calls) == 8:                       # steps 0 and 1: calls 1-6; step 2: ship 1 is call 8
            return (out[0], out[1], False, "Infeasible_Problem_Detected", out[4], out[5])
        return out

    monkeypatch.setattr(MPCProblem, "solve", failing)
    with caplog.at_level(logging.WARNING, logger="acship"):
        r = acship.simulate(acship.load_config(TDC1, sets, batch=3))
    a = r.arrays
    assert [(d["ship"], d["step"]) for d in r.diverged] == [(1, 3)]
    assert a["solver_failed"][2, 1] == 1 and np.nansum(a["solver_failed"]) == 1
    assert a["mpc_failures"].tolist() == [[1, 2]] and r.per_ship["mpc_failures"].tolist() == [0, 1, 0]
    assert any("ship 1, step 2" in m and "Infeasible_Problem_Detected" in m for m in caplog.messages)
    for key in ("U", "eta", "nu"):
        np.testing.assert_array_equal(a[key][:, [0, 2]], clean[key][:, [0, 2]])
    assert np.isnan(a["eta"][3:, 1]).all() and np.isfinite(a["eta"][:3, 1]).all()


def test_worker_processes_give_the_same_inputs():
    sets = ["controller.kind=mpc", "sim.duration=0.1"]
    one = acship.simulate(acship.load_config(TDC1, sets, batch=3)).arrays
    pool = acship.simulate(acship.load_config(TDC1, [*sets, "controller.params={workers = 2}"], batch=3)).arrays
    np.testing.assert_array_equal(one["U"], pool["U"])


def test_without_the_extra_mpc_is_one_line_naming_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "casadi", None)          # import casadi now raises ImportError
    with pytest.raises(ConfigError, match=r"^controller\.kind = 'mpc' needs the optional extra 'mpc' \(CasADi\): "
                                          r"pip install 'acship\[mpc\]'$"):
        acship.load_config(TDC1, ["controller.kind=mpc"])
    rc = main(["simulate", TDC1, "--set", "controller.kind=mpc", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].endswith(mpc.EXTRA) and not (tmp_path / "x").exists()


@pytest.mark.parametrize("params, message", [
    ("{horizon = 0}", r"controller\.params\.horizon: 0 is out of range; allowed: every value > 0"),
    ("{u_max = [1.0, -1.0, 1.0]}", r"controller\.params\.u_max: .* allowed: every value > 0"),
    ("{horizon = 2.5}", r"controller\.params\.horizon: expected a whole number, got 2\.5"),
    ("{n = 3}", r"unknown key 'controller\.params\.n' for controller 'mpc'; allowed keys: horizon, dt_mpc, q"),
])
def test_bad_parameters_are_one_line_errors(params, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(TDC1, ["controller.kind=mpc", f"controller.params={params}"])
