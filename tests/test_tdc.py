"""Time-delay control (eq. 17, 18; D12-D16): start-up values by hand, yaw wrapping, both
D16 recursions, and the closed-loop error against the closed form of e'' + Kd e' + Kp e = 0."""

import math

import numpy as np
import pytest
import torch

from acship.config import load_config
from acship.control import Observation, Reference
from acship.control.tdc import TDCController, second_difference, tdc_law, tracking_errors, wrap_angle
from acship.engine.runner import simulate

F64 = torch.float64
H = 0.02


def t64(*rows):
    return torch.tensor(rows, dtype=F64)


def ref(eta_d, eta_d_dot=(0.1, 0.2, 0.03), eta_d_ddot=(-0.05, 0.01, 0.0)):
    return Reference(t64(eta_d), t64(eta_d_dot), t64(eta_d_ddot))


def controller(mbar=(0.5, 0.4, 0.6), kp=(2.0, 2.0, 2.0), kd=(2.0, 2.0, 2.0), **kw):
    c = TDCController(H, mbar, kp, kd, **kw)
    c.reset(1, F64, "cpu")
    return c


# --------------------------------------------------------------------------
# D14: start-up, the first three steps by hand (case 2's Mbar = diag(0.5, 0.4, 0.6), Kp = Kd = 2)
# --------------------------------------------------------------------------

ETA = [(0.1, -0.2, 0.05), (0.102, -0.199, 0.0504), (0.105, -0.197, 0.051)]
ETA_D = [(0.0, 0.0, 0.0), (0.002, 0.004, 0.0006), (0.004, 0.008, 0.0012)]

# step 0: eta_dot = 0 (no past sample, eta(-h) = eta(0)); eta_ddot(-h) = 0; u_TDC(-h) = 0
#   e = (-0.1, 0.2, -0.05), e_dot = (0.1, 0.2, 0.03)
#   u0 = Mbar (eta_d_ddot + 2 e_dot + 2 e) = Mbar (-0.05, 0.81, -0.04)
U0 = (0.5 * -0.05, 0.4 * 0.81, 0.6 * -0.04)                 # (-0.025, 0.324, -0.024)
# step 1: eta_dot = (eta1 - eta0) / h = (0.1, 0.05, 0.02);
#   eta_ddot(0) = (eta1 - 2 eta0 + eta(-h)) / h^2 = (eta1 - eta0) / h^2 = (5, 2.5, 1)
#   e = (-0.1, 0.203, -0.0498), e_dot = (0, 0.15, 0.01), v = (-0.25, 0.716, -0.0796)
#   u1 = u0 - Mbar eta_ddot(0) + Mbar v
U1 = (-0.025 + 0.5 * (-0.25 - 5), 0.324 + 0.4 * (0.716 - 2.5), -0.024 + 0.6 * (-0.0796 - 1))
# step 2: eta_dot = (0.15, 0.1, 0.03); eta_ddot(1) = (eta2 - 2 eta1 + eta0) / h^2 = (2.5, 2.5, 0.5)
#   e = (-0.101, 0.205, -0.0498), e_dot = (-0.05, 0.1, 0), v = (-0.352, 0.62, -0.0996)
U2 = (U1[0] + 0.5 * (-0.352 - 2.5), U1[1] + 0.4 * (0.62 - 2.5), U1[2] + 0.6 * (-0.0996 - 0.5))


def test_startup_values_by_hand():
    assert U1 == pytest.approx((-2.65, -0.3896, -0.67176), abs=1e-12)
    assert U2 == pytest.approx((-4.076, -1.1416, -1.03152), abs=1e-12)
    c = controller()
    for k, expected in enumerate((U0, U1, U2)):
        u, info = c.act(k, Observation(t64(ETA[k])), ref(ETA_D[k]))
        assert u[0].tolist() == pytest.approx(expected, abs=1e-12), k
        assert torch.equal(info["u_tdc"], u)


def test_startup_in_a_run_case1():
    """Case 1, offset 0: u_TDC(0) = Mbar (eta_d_ddot(0) + Kd eta_d_dot(0)) with Mbar = I, Kd = 2."""
    cfg = load_config(None, ["sim.duration=0.04"])
    u0 = simulate(cfg).arrays["u_tdc"][0, 0]
    w = math.pi / 15
    assert u0.tolist() == pytest.approx([-5 * w * w, 2 * 5 * w, 2 * 0.01 * math.pi], abs=1e-14)


def test_recursion_own_vs_applied():
    """D16: the next step remembers u_TDC (own) or the applied U (applied); with the same
    measurements the two next inputs differ by exactly U - u_TDC."""
    own, app = controller(), controller(tde_recursion="applied")
    outs = []
    for c in (own, app):
        u, _, _ = c.tdc(Observation(t64(ETA[0])), ref(ETA_D[0]))
        c.commit(u, u + t64((1.0, -2.0, 0.5)))           # the applied U carries an extra term
        outs.append(c.tdc(Observation(t64(ETA[1])), ref(ETA_D[1]))[0])
    assert outs[0][0].tolist() == pytest.approx(U1, abs=1e-12)
    assert (outs[1] - outs[0])[0].tolist() == pytest.approx([1.0, -2.0, 0.5], abs=1e-12)


def test_measured_velocity():
    """D13 `measured`: eta_dot = R(psi) nu."""
    c = controller(velocity="measured")
    psi = math.pi / 2
    nu = t64((0.3, 0.1, 0.02))                           # eta_dot = (-0.1, 0.3, 0.02)
    u, e, e_dot = c.tdc(Observation(t64((0.0, 0.0, psi)), nu), ref((0.0, 0.0, psi)))
    assert e_dot[0].tolist() == pytest.approx([0.1 + 0.1, 0.2 - 0.3, 0.03 - 0.02], abs=1e-15)
    with pytest.raises(ValueError, match="velocity"):
        controller(velocity="measured").tdc(Observation(t64((0.0, 0.0, 0.0))), ref((0.0, 0.0, 0.0)))


def test_functional_pieces():
    assert second_difference(t64((3.0,)), t64((2.0,)), t64((0.0,)), 0.5)[0].tolist() == [-4.0]
    u = tdc_law(t64((1.0, 1.0, 1.0)), t64((2.0, 0.0, 0.0)), t64((0.0, 1.0, 0.0)), t64((1.0, 0.0, 0.0)),
                t64((0.0, 0.0, 1.0)), t64((2.0, 2.0, 2.0))[0], t64((3.0, 3.0, 3.0))[0], t64((4.0, 4.0, 4.0))[0])
    # u_prev - Mbar eta_ddot + Mbar (eta_d_ddot + Kd e_dot + Kp e)
    assert u[0].tolist() == [1 - 4 + 2 * 3, 1 + 2 * 1, 1 + 2 * 4]


def test_bad_options():
    with pytest.raises(ValueError, match="controller.velocity"):
        TDCController(H, [1] * 3, [2] * 3, [2] * 3, velocity="guess")
    with pytest.raises(ValueError, match="controller.tde_recursion"):
        TDCController(H, [1] * 3, [2] * 3, [2] * 3, tde_recursion="both")


# --------------------------------------------------------------------------
# D15: yaw error wrapped to [-pi, pi); differences on the continuous psi
# --------------------------------------------------------------------------

def test_wrap_angle_range_and_edges():
    x = torch.linspace(-20, 20, 4001, dtype=F64)
    w = wrap_angle(x)
    assert (w >= -math.pi).all() and (w < math.pi).all()
    k = (x - w) / (2 * math.pi)
    assert torch.allclose(k, k.round(), atol=1e-12)
    assert wrap_angle(t64((math.pi, -math.pi, 0.0)))[0].tolist() == [-math.pi, -math.pi, 0.0]


def test_yaw_error_wraps_across_pi():
    eta = t64((0.0, 0.0, -math.pi + 0.1))                # the same heading as pi + 0.1
    e, _ = tracking_errors(eta, torch.zeros(1, 3, dtype=F64), ref((0.0, 0.0, math.pi - 0.1)))
    assert e[0, 2].item() == pytest.approx(-0.2, abs=1e-14)   # not 2 pi - 0.2
    e, _ = tracking_errors(t64((0.0, 0.0, math.pi - 0.1)), torch.zeros(1, 3, dtype=F64),
                           ref((0.0, 0.0, -math.pi + 0.1)))
    assert e[0, 2].item() == pytest.approx(0.2, abs=1e-14)


def test_heading_crossing_pi_uses_continuous_psi():
    """The ship turns through pi at 1.5 rad/s (psi continuous, D6); the reference, 0.01 rad ahead,
    is given wrapped. e_psi stays 0.01, and the differences see no 2 pi jump:
    u0 = 2 * 1.5 + 2 * 0.01 = 3.02; u1 = u0 - (0.03 / h^2 = 75) + 2 * 0 + 2 * 0.01 = -71.96;
    u2 = u1 - 0 + 0.02 = -71.94 (Mbar = 1, Kp = Kd = 2)."""
    c = controller(mbar=(1.0, 1.0, 1.0))
    expected = (3.02, -71.96, -71.94)
    for k in range(3):
        psi = math.pi - 0.03 + 0.03 * k                  # crosses pi between steps 1 and 2
        psi_d = float(wrap_angle(t64((psi + 0.01,)))[0, 0])
        u, _ = c.act(k, Observation(t64((0.0, 0.0, psi))), ref((0.0, 0.0, psi_d), (0, 0, 1.5), (0, 0, 0)))
        assert u[0, 2].item() == pytest.approx(expected[k], abs=1e-9), k


# --------------------------------------------------------------------------
# Closed loop: Mbar = the true inertia, constant heading inertia, measured velocity
# --------------------------------------------------------------------------

KP = np.array([2.0, 3.0, 5.0])
KD = np.array([2.0, 2.0, 3.0])
OFFSET = np.array([0.5, -0.3, 0.1])


def closed_loop_error(h):
    """max |e_sim - e_closed| per axis over 6 s.

    The paper's M has m23 != 0 and m11 != m22, so the eta-frame inertia R M R^T is neither
    diagonal nor constant. The test ship has M = diag(25.8, 25.8, 2.76): with m11 = m22,
    R M R^T = M for every psi, so a diagonal Mbar = M is exact even as psi moves off psi_d.
    Then eq. 17 cancels M eta_ddot + H = U up to H(t) - H(t-h) = O(h), and e obeys
    e'' + Kd e' + Kp e = 0 to O(h), per axis: with a = kd / 2, w = sqrt(kp - a^2),
    e(t) = exp(-a t) (e0 cos(w t) + (e0' + a e0) / w sin(w t)).
    """
    cfg = load_config(None, [
        "path.kind=line", "path.params={speed = 0.2, course = 0.0, psi_rate = 0.0}",
        "plant.inertia_matrix=[[25.8, 0, 0], [0, 25.8, 0], [0, 0, 2.76]]",
        "controller.mbar=[25.8, 25.8, 2.76]", f"controller.kp={KP.tolist()}", f"controller.kd={KD.tolist()}",
        "controller.velocity='measured'", f"initial.offset={OFFSET.tolist()}",
        f"sim.dt={h}", "sim.duration=6.0"])
    assert not cfg.disturbance.stochastic_windows and not cfg.disturbance.deterministic_windows
    a = simulate(cfg).arrays
    e = (a["eta_d"] - a["eta"])[:, 0]
    t = a["t"][:, None]
    e0 = -OFFSET                                       # eta(0) = eta_d(0) + offset (D11)
    ed0 = np.array([0.2, 0.0, 0.0])                    # eta_d_dot(0) - R nu(0), nu(0) = 0
    al = KD / 2
    w = np.sqrt(KP - al ** 2)
    closed = np.exp(-al * t) * (e0 * np.cos(w * t) + (ed0 + al * e0) / w * np.sin(w * t))
    assert np.abs(closed[-1]).max() < 2e-3 and np.abs(closed).max(0) == pytest.approx(np.abs(e0))
    return np.abs(e - closed).max(0)


def test_closed_loop_error_dynamics_first_order_in_h():
    err_h = closed_loop_error(0.02)
    err_h2 = closed_loop_error(0.01)
    assert (err_h < 0.006).all(), err_h              # about 0.5% of |e0| per axis at h = 0.02
    ratio = err_h / err_h2
    assert ((ratio > 1.8) & (ratio < 2.2)).all(), ratio   # O(h): halving h halves the error
