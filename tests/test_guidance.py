"""Guidance: PVS's Otter heading autopilot to round-off, and LOS / ILOS against hand-derived cases.

Hand-derived cases (Fossen 2021, Ch. 12), a kinematic ship at speed U on the straight leg along north, its
heading the guidance law's, a current V_y across the leg:

- LOS, no current: y_e' = U sin(-atan(y_e/Delta)) = -U y_e / sqrt(Delta^2 + y_e^2).  Separating,
  sqrt(Delta^2 + y^2)/y dy = -U dt, and d/dy [sqrt(Delta^2 + y^2) - Delta asinh(Delta/y)] = sqrt(Delta^2 + y^2)/y,
  so F(y(t)) = F(y_0) - U t with F(y) = sqrt(Delta^2 + y^2) - Delta asinh(Delta/y), for y > 0;
- LOS, current V_y: y_e' = -U y_e / sqrt(Delta^2 + y_e^2) + V_y = 0 at y_ss = Delta (V_y/U) / sqrt(1 - (V_y/U)^2);
- ILOS, current V_y: at its fixed point y_int' = 0 needs y_e = 0, and y_e' = 0 then needs
  kappa y_int = y_ss (the same crab term), so the offset goes and the integral holds it.

For the Otter in 6 DOF under the same current the last two hold exactly at steady state (r = 0 and, the hull being
symmetric, v_r = 0 there, so y_e' = u_r sin(psi - pi_p) + V_y with u_r = u_d held by the speed controller's
integral).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.optimize import brentq

from acship.errors import ConfigError
from acship.plant.guidance import AUTOPILOTS, GUIDANCE, SPEED_CONTROLLERS, WaypointPath, follow_path
from acship.plant.vessels import build_vessel, current_in_body, step_actuated

FIX = np.load(Path(__file__).parent / "fixtures" / "pvs_vessels.npz")
F64 = torch.float64


def t(x):
    return torch.as_tensor(np.asarray(x), dtype=F64)


@pytest.mark.parametrize("wrap", [False, True])
def test_otter_heading_autopilot_closed_loop_matches_pvs(wrap):
    """PVS main.py's Otter case: autopilot to 100 deg, tau_X = 200 N, current 0.3 m/s towards -30 deg, 1000 steps
    of h = 0.02, acship's autopilot and allocation in the loop (PVS's initial reference-model states: 0)."""
    data, h = FIX["otter_autopilot_data"], float(FIX["otter_autopilot_h"])
    V_c, beta_c = FIX["otter_autopilot_current"]
    v = build_vessel("otter")
    ap = AUTOPILOTS.get("pid-pole-placement")({"wrap": wrap})
    ap.reset(1)
    eta, nu, u = t(data[:1, 0:6]), t(data[:1, 6:12]), t(data[:1, 14:16])
    psi_ref = t([100.0 * math.pi / 180])
    rows = []
    for _ in range(data.shape[0]):
        N = ap.moment(eta[:, 5], nu[:, 5], psi_ref, h)
        u_cmd = v.actuators.allocate(torch.stack((t([200.0]), t([0.0]), N), -1))
        rows.append(torch.cat((eta, nu, u_cmd, u), -1)[0].numpy().copy())
        nu_c = current_in_body(eta[:, 5], t([V_c]), t([beta_c]))
        eta, nu, u = step_actuated(v, eta, nu, u, u_cmd, h, nu_c)
    ours = np.array(rows)
    err = np.max(np.abs(ours - data) / np.maximum(1.0, np.abs(data)))
    assert err < 1e-12
    assert abs(data[-1, 5] - 100 * math.pi / 180) < 0.05       # PVS's run reaches its heading: a real check


def _kinematic_run(law, path, y0, U, V_y, h, steps, rk4=False):
    """x' = U cos psi_d, y' = U sin psi_d + V_y with psi_d the law's, from (0, y0) (B ships); returns (T+1, B) y."""
    B = U.shape[0]
    law.reset(B)
    xy = torch.zeros(B, 2, dtype=F64)
    xy[:, 1] = y0
    ys = [xy[:, 1].clone()]

    def f(p):
        psi, _ = law.heading(path, p, 0.0)
        return torch.stack((U * torch.cos(psi), U * torch.sin(psi) + V_y), -1)

    for _ in range(steps):
        if rk4:
            k1 = f(xy)
            k2 = f(xy + 0.5 * h * k1)
            k3 = f(xy + 0.5 * h * k2)
            k4 = f(xy + h * k3)
            xy = xy + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
        else:
            psi, _ = law.heading(path, xy, h)   # the law's own Euler step of its integral state
            xy = xy + h * torch.stack((U * torch.cos(psi), U * torch.sin(psi) + V_y), -1)
        ys.append(xy[:, 1].clone())
    return torch.stack(ys)


def test_los_cross_track_error_follows_the_closed_form():
    U = t([1.0, 2.0, 1.5])
    Delta = 8.0
    path = WaypointPath([[0.0, 0.0], [1.0e4, 0.0]], 3, 5.0)
    y0 = t([30.0, 5.0, 0.5])                              # far (linear decay), near, very near (exponential)
    law = GUIDANCE.get("los")({"lookahead": Delta})
    h, steps = 0.02, 1000
    y = _kinematic_run(law, path, y0, U, 0.0, h, steps, rk4=True)

    def F(yy):
        return math.sqrt(Delta ** 2 + yy ** 2) - Delta * math.asinh(Delta / yy)

    for b in range(3):
        for k in (250, 500, 1000):
            target = F(float(y0[b])) - float(U[b]) * k * h
            exact = brentq(lambda yy: F(yy) - target, 1e-12, float(y0[b]))
            assert abs(float(y[k, b]) - exact) < 1e-9 * max(1.0, exact)
    assert bool((y[1:] < y[:-1]).all()) and bool((y > 0).all())   # |y_e| decreases monotonically, no overshoot


def test_los_keeps_the_hand_derived_offset_and_ilos_removes_it():
    U, V_y, Delta = t([1.5]), 0.3, 10.0
    y_ss = Delta * (V_y / 1.5) / math.sqrt(1 - (V_y / 1.5) ** 2)
    path = WaypointPath([[0.0, 0.0], [1.0e4, 0.0]], 1, 5.0)
    y = _kinematic_run(GUIDANCE.get("los")({"lookahead": Delta}), path, 0.0, U, V_y, 0.1, 3000)
    assert abs(float(y[-1, 0]) - y_ss) < 1e-9 and y_ss > 2.0
    ilos = GUIDANCE.get("ilos")({"lookahead": Delta, "kappa": 0.5})
    path = WaypointPath([[0.0, 0.0], [1.0e4, 0.0]], 1, 5.0)
    y = _kinematic_run(ilos, path, 0.0, U, V_y, 0.1, 6000)
    assert abs(float(y[-1, 0])) < 1e-6
    assert abs(0.5 * float(ilos.y_int[0]) - y_ss) < 1e-5


def test_waypoint_switching_by_circle_of_acceptance():
    path = WaypointPath([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], 3, 2.0)
    xy = t([[8.5, 0.0], [7.9, 0.0], [11.0, 1.0]])
    x_e, y_e, pi_p = path.errors(xy)
    assert torch.allclose(x_e, t([8.5, 7.9, 11.0])) and torch.allclose(y_e, t([0.0, 0.0, 1.0]))
    path.advance(xy, x_e)
    assert path.index.tolist() == [1, 0, 1]                  # inside the 2 m circle around (10, 0): next leg
    x_e, y_e, pi_p = path.errors(xy)
    assert torch.allclose(pi_p[[0, 2]], t([math.pi / 2] * 2)) and torch.allclose(y_e[2], t(-1.0))
    path.advance(t([[10.0, 9.0]] * 3), x_e)
    assert path.index.tolist() == [2, 0, 2] and path.done.tolist() == [True, False, True]
    # past the last waypoint the last leg's line holds: cross-track to x = 10
    assert torch.allclose(path.errors(t([[12.0, 30.0]] * 3))[1][0], t(-2.0))


def _otter_on_a_leg(kind, params, steps=1600, h=0.05):
    v = build_vessel("otter")
    path = WaypointPath([[0.0, 0.0], [1.0e4, 0.0]], 1, 5.0)
    law = GUIDANCE.get(kind)(params)
    ap, sp = AUTOPILOTS.get("pid-pole-placement")(), SPEED_CONTROLLERS.get("surge-pi")({"u_d": 1.5})
    z = torch.zeros(1, 6, dtype=F64)
    with torch.inference_mode():
        return follow_path(v, path, law, ap, sp, z, z.clone(), torch.zeros(1, 2, dtype=F64), steps, h,
                           current=(0.3, math.pi / 2)), law


def test_otter_with_los_settles_at_the_hand_derived_offset():
    """6-DOF Otter, LOS (Delta = 10 m), u_d = 1.5 m/s, 0.3 m/s current across the leg: y_ss = 2.0412 m."""
    r, _ = _otter_on_a_leg("los", {"lookahead": 10.0})
    y_ss = 10.0 * 0.2 / math.sqrt(1 - 0.04)
    y = r["y_e"][:, 0].numpy()
    tail = y[-200:]                                         # the last 10 s
    assert abs(tail.mean() - y_ss) < 0.01 * y_ss and np.ptp(tail) < 0.02 * y_ss
    nu, psi = r["nu"][-1], r["eta"][-1, :, 5]
    nu_r = nu[0, (0, 1)] - current_in_body(psi, t([0.3]), t([math.pi / 2]))[0, 0:2]
    assert abs(float(nu_r[0]) - 1.5) < 1e-3 and abs(float(nu_r[1])) < 1e-3   # u_r = u_d and v_r = 0
    assert abs(r["nu"][-1, 0, 5]) < 1e-3                   # r -> 0: the steady state the formula assumes


def test_otter_with_ilos_removes_most_of_the_offset():
    """Same case with ILOS (Delta = 15 m, kappa = 0.5): after 80 s |y_e| is below a tenth of the offset LOS keeps
    at this Delta, 15 (0.2) / sqrt(0.96) = 3.06 m, and still shrinking (the exact fixed point: the kinematic test)."""
    r, law = _otter_on_a_leg("ilos", {"lookahead": 15.0, "kappa": 0.5})
    y_ss = 15.0 * 0.2 / math.sqrt(1 - 0.04)
    y = np.abs(r["y_e"][:, 0].numpy())
    assert y.max() > 0.5 * y_ss                              # it was pushed off the line first
    assert y[-1] < 0.1 * y_ss and y[-1] < y[-400]
    assert 0.5 * float(law.y_int[0]) > 0.5 * y_ss           # the integral carries most of the crab term


@pytest.mark.parametrize("make, expect", [
    (lambda: GUIDANCE.get("lost"),
     "guidance.kind: 'lost' is not allowed; allowed values: 'fixed-heading', 'los', 'ilos'"),
    (lambda: GUIDANCE.get("los")({"lookahead": 0.0}), "guidance.params.lookahead: 0.0 is out of range; allowed (0.0"),
    (lambda: GUIDANCE.get("ilos")({"kapa": 1.0}), "unknown key 'guidance.params.kapa' for guidance 'ilos'; allowed"),
    (lambda: AUTOPILOTS.get("pid-pole-placement")({"wn": -1.0}), "guidance.autopilot.params.wn: -1.0 is out of"),
    (lambda: SPEED_CONTROLLERS.get("surge-pi")({"kp": "x"}), "guidance.speed.params.kp: expected a finite number"),
    (lambda: WaypointPath([[0, 0]], 1, 1.0), "guidance.waypoints: expected a list of at least 2 [x, y] points"),
    (lambda: WaypointPath([[0, 0], [3, 0]], 1, 5.0), "guidance.radius: 5.0 must be below the shortest leg, 3.0 m"),
    (lambda: WaypointPath([[0, 0], [3, 0]], 1, 1.0, "square"), "guidance.switching: 'square' is not allowed"),
])
def test_bad_guidance_input_is_one_line(make, expect):
    with pytest.raises(ConfigError) as e:
        make()
    assert str(e.value).startswith(expect) and "\n" not in str(e.value)


def test_otter_follows_the_example_waypoint_path():
    """examples/otter_waypoints.py's parts on a shorter path (two legs, one 90 deg turn), one ship 5 m off.
    At the switch the ship is inside the circle of acceptance around the corner, so its cross-track error on
    the new leg starts at |y_e| <= R (the corner is the new leg's start); 20 s into that leg it is below 0.5 m."""
    import importlib.util
    import tomllib

    ex = Path(__file__).resolve().parents[1] / "examples"
    spec = importlib.util.spec_from_file_location("otter_waypoints", ex / "otter_waypoints.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cfg = tomllib.loads((ex / "otter_waypoints.toml").read_text())
    cfg["ships"]["start"] = [[0.0, -5.0, 0.0]]
    cfg["guidance"]["waypoints"] = [[0.0, 0.0], [50.0, 0.0], [50.0, 40.0]]
    cfg["sim"]["duration"] = 70.0
    out = mod.run(cfg)
    y, leg = out["y_e"][:, 0], out["leg"][:, 0]
    R, h = cfg["guidance"]["radius"], cfg["sim"]["h"]
    k = int((leg == 1).nonzero()[0])
    assert bool(out["done"][0]) and k * h < 40.0
    assert abs(float(y[k])) <= R
    assert float(y[k + int(20 / h):].abs().max()) < 0.5
