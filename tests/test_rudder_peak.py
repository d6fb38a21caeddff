"""CyberShip II's rudder angle from its lift at and near the lift peak (acship.plant.actuators.cybership2).

The lift map L = (L_d delta - L_dd |delta| delta) |u_rud| u_rud (Skjetne, Smogeli and Fossen 2004) peaks at
delta* = L_d / (2 L_dd) (0.551 rad for u_rud >= 0, inside the 35 deg limit), where its inverse has an infinite
slope.  Checked: the angle against an independent root (scipy's brentq on the forward map), the peak angle itself
for the lifts the allocation's box gives a saturated rudder (g* u_rud^2, back as g* give or take an ulp), and a
lift within PEAK_RTOL of the peak giving delta* (a lift error of at most PEAK_RTOL, relative).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy.optimize import brentq

from acship.plant.actuators import build_actuator
from acship.plant.actuators.cybership2 import PEAK_RTOL, _lift_peak, rudder_angle, rudder_lift

P = build_actuator("cybership2", {}).params
DMAX = math.radians(P.delta_max_deg)


def t(x):
    return torch.as_tensor(np.asarray(x, float), dtype=torch.float64)


def test_angle_matches_an_independent_root_below_the_peak():
    d_star, g_star = _lift_peak(P, True, DMAX)
    assert d_star == P.L_d_p / (2 * P.L_dd_p) < DMAX                 # the peak is inside the limit
    u_rud = t([0.3, 0.7, 1.2, 0.5, 0.9])
    frac = t([0.1, 0.5, 0.9, 0.999, 1 - 1e-9])
    L = frac * g_star * u_rud * u_rud
    d = rudder_angle(P, L, u_rud, DMAX)
    for i in range(5):
        f = lambda x: float(rudder_lift(P, t([x]), u_rud[i:i + 1])[0] - L[i])  # noqa: E731
        root = brentq(f, 0.0, d_star, xtol=1e-15, rtol=1e-15)
        assert abs(float(d[i]) - root) < 1e-7 * d_star + 1e-6 * math.sqrt(1 - float(frac[i])), i
    assert torch.allclose(rudder_lift(P, d, u_rud), L, rtol=1e-12, atol=0)


def test_a_saturated_rudder_sits_at_the_peak_angle_exactly():
    d_star, g_star = _lift_peak(P, True, DMAX)
    u_rud = t(np.linspace(0.05, 2.0, 41))
    L = g_star * u_rud * u_rud                                         # the box's bound on the lift
    for k in (-3, -1, 0, 1, 3):                                        # a few ulps either side
        Lk = torch.nextafter(L, torch.full_like(L, math.copysign(math.inf, k))) if k else L
        for _ in range(abs(k) - 1):
            Lk = torch.nextafter(Lk, torch.full_like(L, math.copysign(math.inf, k)))
        d = rudder_angle(P, Lk, u_rud, DMAX)
        assert torch.equal(d, torch.full_like(d, d_star)), k
        assert torch.equal(rudder_angle(P, -Lk, u_rud, DMAX), torch.full_like(d, -d_star)), k
    g = (1 - 2 * PEAK_RTOL) * g_star                                   # just outside the band: the root
    d = float(rudder_angle(P, t([g]), t([1.0]), DMAX)[0])
    assert d < d_star and abs(float(rudder_lift(P, t([d]), t([1.0]))[0]) - g) < 1e-15 * g_star * 10


def test_the_negative_branch_peak_is_beyond_the_limit():
    d_star, g_star = _lift_peak(P, False, DMAX)
    assert P.L_d_m / (2 * P.L_dd_m) > DMAX and d_star == DMAX
    assert g_star == P.L_d_m * DMAX - P.L_dd_m * DMAX * DMAX
    d = rudder_angle(P, t([g_star]), t([-1.0]), DMAX)                  # u_rud < 0: lift per |u| u = -1
    assert float(d[0]) == -DMAX
