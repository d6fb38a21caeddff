"""acship's PID (acship/control/pid.py) against the Python Vehicle Simulator's 3-DOF DP PID, to round-off.

The fixture tests/fixtures/pvs_pid_dp.json was written by tests/fixtures/make_pvs_pid_dp.py running PVS's
``DPpolePlacement`` (repository and commit in the fixture) in closed loop.  PVS's law (Fossen 2021,
Sec. 15.3) is, in the body frame, tau = -R^T Kp e_p - Kd nu - R^T Ki int e_p with e_p = eta - eta_d
(yaw by ``ssa``); acship's is, in the inertial frame (D4), U = Mff eta_d_ddot + Kp e + Ki int e + Kd e_dot
with e = eta_d - eta (D15) and e_dot = eta_d_dot - R(psi) nu (``velocity = "measured"``, D13).  The two
coincide, R^T U = tau, when Mff eta_d_ddot = 0 and eta_d_dot = 0 (PVS regulates to a set-point and
ignores its filter's rate) and R^T Kd R = Kd, i.e. equal surge and sway Kd (a rotation about z commutes
only with such a Kd).  What is compared: at each of the fixture's steps, acship's U fed PVS's eta, nu and
filtered set-point, rotated to the body, against PVS's tau; and acship's integral against -PVS's.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from acship.control.base import Observation, Reference
from acship.control.pid import PIDController

FIX = Path(__file__).parent / "fixtures" / "pvs_pid_dp.json"


def _gains(fx):
    """Fossen's DP pole placement (as PVS computes it), per axis: Kp = wn^2 m, Kd = 2 zeta wn m - d, Ki = wn Kp / 10."""
    m = np.diag(fx["M3"])
    d = np.diag(fx["D3"])
    wn, zeta = np.diag(fx["wn"]), np.diag(fx["zeta"])
    kp = wn * wn * m
    kd = 2.0 * zeta * wn * m - d
    return kp, wn * kp / 10.0, kd


def test_fixture_is_the_public_code_on_the_case_where_the_laws_coincide():
    fx = json.loads(FIX.read_text())
    assert fx["source"].startswith("cybergalactic/PythonVehicleSimulator") and "DPpolePlacement" in fx["source"]
    assert len(fx["commit"]) == 40
    kp, ki, kd = _gains(fx)
    assert abs(kd[0] - kd[1]) < 1e-12 and kd[2] != kd[0]      # equal surge / sway Kd: R^T Kd R = Kd
    psi, psi_d = np.array(fx["eta"])[:, 2], np.array(fx["eta_d"])[:, 2]
    assert (np.abs(psi - psi_d) > np.pi).all()                 # the yaw wrap acts at every step
    assert np.abs(fx["tau"]).max() > 1.0                       # a loop that does something


def test_dp_pid_matches_the_python_vehicle_simulator_to_round_off():
    fx = json.loads(FIX.read_text())
    kp, ki, kd = _gains(fx)
    c = PIDController(PIDController.Params(kp=kp.tolist(), ki=ki.tolist(), kd=kd.tolist(), mff=[0.0] * 3),
                      h=fx["sampleTime"], velocity="measured")
    c.reset(1, torch.float64, "cpu")
    zero = torch.zeros(1, 3, dtype=torch.float64)
    for k, (eta, nu, eta_d, tau, e_int) in enumerate(zip(fx["eta"], fx["nu"], fx["eta_d"], fx["tau"],
                                                         fx["e_int_after"])):
        obs = Observation(torch.tensor([eta], dtype=torch.float64), nu=torch.tensor([nu], dtype=torch.float64))
        U, info = c.act(k, obs, Reference(torch.tensor([eta_d], dtype=torch.float64), zero, zero))
        cs, sn = np.cos(eta[2]), np.sin(eta[2])
        Rt = np.array([[cs, sn, 0.0], [-sn, cs, 0.0], [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(Rt @ U[0].numpy(), tau, rtol=1e-12, atol=1e-12, err_msg=f"step {k}")
        np.testing.assert_allclose(info["e_int"][0].numpy(), -np.asarray(e_int), rtol=1e-12, atol=1e-14,
                                   err_msg=f"step {k}")


def test_unequal_surge_and_sway_kd_is_where_the_laws_part():
    """With Kd_x != Kd_y, acship's body-frame input differs from PVS's by exactly -(R^T Kd R - Kd) nu (hand-derived
    from the two laws above): the test above is not true by construction."""
    fx = json.loads(FIX.read_text())
    kp, ki, kd = _gains(fx)
    kd2 = kd.copy()
    kd2[0] += 7.0
    c = PIDController(PIDController.Params(kp=kp.tolist(), ki=ki.tolist(), kd=kd2.tolist(), mff=[0.0] * 3),
                      h=fx["sampleTime"], velocity="measured")
    c.reset(1, torch.float64, "cpu")
    zero = torch.zeros(1, 3, dtype=torch.float64)
    worst = 0.0
    for k, (eta, nu, eta_d, tau) in enumerate(zip(fx["eta"], fx["nu"], fx["eta_d"], fx["tau"])):
        obs = Observation(torch.tensor([eta], dtype=torch.float64), nu=torch.tensor([nu], dtype=torch.float64))
        U, _ = c.act(k, obs, Reference(torch.tensor([eta_d], dtype=torch.float64), zero, zero))
        cs, sn = np.cos(eta[2]), np.sin(eta[2])
        R = np.array([[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]])
        pvs_with_kd2 = np.asarray(tau) - np.diag(kd2 - kd) @ np.asarray(nu)     # PVS's law at Kd2
        expect = pvs_with_kd2 - (R.T @ np.diag(kd2) @ R - np.diag(kd2)) @ np.asarray(nu)
        np.testing.assert_allclose(R.T @ U[0].numpy(), expect, rtol=1e-11, atol=1e-12, err_msg=f"step {k}")
        worst = max(worst, float(np.abs(R.T @ U[0].numpy() - pvs_with_kd2).max()))
    assert worst > 1e-3
