"""``cybership2``: CyberShip II's own actuators (Skjetne, Smogeli and Fossen 2004).

Skjetne, Smogeli and Fossen, "A nonlinear ship manoeuvering model: identification and adaptive
control with experiments for a model ship", *Modeling, Identification and Control* 25(1), 2004:
two main propellers (shaft speeds n1, n2 in rev/s) each with a rudder behind it (angles delta1,
delta2 in rad) and a bow thruster (n3).  Per propeller i = 1, 2, with surge speed u:

    n_bar_u = max(0, T_nu+ / T_nn+ u),  n_bar_l = min(0, T_nu- / T_nn- u)
    T_i = T_nn+ |n| n - T_nu+ |n| u   for n >= n_bar_u
        = T_nn- |n| n - T_nu- |n| u   for n <= n_bar_l
        = 0                            otherwise
    T_3 = T_n3n3 |n3| n3

each rudder in its propeller's slipstream (momentum theory; k_u the induced-velocity factor,
D_p the propeller diameter, rho the water density):

    u_rud,i = u + k_u (sqrt(max(0, 8 T_i / (pi rho D_p^2) + u^2)) - u)   for u >= 0, else u
    L_i = (L_d+ delta - L_dd+ |delta| delta) |u_rud| u_rud   for u_rud >= 0 (L_d-, L_dd- below 0)

and the body-frame force of the extended thrust vector f = [T1, T2, T3, L1, L2] is tau = B_c f,
a surge force at (x, y) giving [1, 0, -y] and a sway force at (x, y) giving [0, 1, x]
(Fossen 2021, Sec. 11.2.1).  The model has rudder lift only (no rudder drag), as the paper's.

Each step: the demand is allocated over f (``allocation``: ``pinv``, the weighted pseudo-inverse
clipped to the actuator box, or ``qp``, the box-constrained QP; :mod:`.allocation`) with the
box of the current state (propeller thrust range at u; rudder lift range in the current
slipstream); each force is inverted to its command (the thrust map on its branch, the lift map
on its monotone branch |delta| <= L_d / (2 L_dd)); the commands pass the shaft-speed and angle
rate limits and bounds; the force applied is the forward map of the commands actually reached,
so tau_applied is always what the actuators deliver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ...config.fields import opt
from ...errors import ConfigError
from .allocation import BoxQP, pseudo_inverse
from .base import ACTUATORS, Actuator, demand_met
from .params import NO_LIMIT

RPM = 1.0 / 60.0


@dataclass(frozen=True)
class CyberShip2ActuatorParams:
    """CyberShip II's actuators: Skjetne et al. (2004) as coded in TUD_RL (docs/ACTUATORS.md)."""

    T_nn_p: float = opt(3.65034e-3, "Thrust coefficient T_|n|n+ (N s^2), n >= n_bar_u.", lo=0.0, lo_open=True)
    T_nu_p: float = opt(1.52468e-4, "Thrust coefficient T_|n|u+ (N s^2 / m).", lo=0.0)
    T_nn_m: float = opt(5.10256e-3, "Thrust coefficient T_|n|n- (N s^2), n <= n_bar_l.", lo=0.0, lo_open=True)
    T_nu_m: float = opt(4.55822e-2, "Thrust coefficient T_|n|u- (N s^2 / m).", lo=0.0)
    T_n3n3: float = opt(1.56822e-4, "Bow thruster coefficient T_|n3|n3 (N s^2).", lo=0.0, lo_open=True)
    L_d_p: float = opt(6.43306, "Rudder lift coefficient L_delta+ (N s^2 / (m^2 rad)).", lo=0.0, lo_open=True)
    L_dd_p: float = opt(5.83594, "Rudder lift coefficient L_|delta|delta+ (N s^2 / (m^2 rad^2)).", lo=0.0,
                        lo_open=True)
    L_d_m: float = opt(3.19573, "Rudder lift coefficient L_delta- (u_rud < 0).", lo=0.0, lo_open=True)
    L_dd_m: float = opt(2.34356, "Rudder lift coefficient L_|delta|delta- (u_rud < 0).", lo=0.0, lo_open=True)
    k_u: float = opt(0.5, "Induced-velocity factor of the slipstream at the rudder.", lo=0.0, hi=1.0)
    d_prop: float = opt(0.06, "Propeller diameter D_p (m).", lo=0.0, lo_open=True)
    rho: float = opt(1014.0, "Water density (kg/m^3).", lo=0.0, lo_open=True)
    propeller_y: list = opt([-0.078, 0.078], "y of the main propellers (m, body frame; port < 0); their x "
                            "(-0.499 m) does not enter B_c (a surge force's moment arm is y).", length=2)
    bow_x: float = opt(0.466, "x of the bow thruster (m).")
    rudder_x: list = opt([-0.549, -0.549], "x of the rudders (m); their y (-+0.078 m) does not enter B_c "
                         "(lift only, a sway force).", length=2)
    n_max: float = opt(2000.0 * RPM, "Largest |n1|, |n2| (rev/s; 2000 rpm).", lo=0.0, lo_open=True)
    n3_max: float = opt(2000.0 * RPM, "Largest |n3| of the bow thruster (rev/s).", lo=0.0, lo_open=True)
    n_rate_max: float = opt(NO_LIMIT, "Largest |dn/dt| of every shaft (rev/s^2); left out: no limit.",
                            lo=0.0, lo_open=True)
    delta_max_deg: float = opt(35.0, "Largest |delta| (deg).", lo=0.0, lo_open=True, hi=90.0)
    delta_rate_deg: float = opt(5.0, "Largest |d delta / dt| (deg/s).", lo=0.0, lo_open=True)
    allocation: str = opt("pinv", "Thrust allocation: 'pinv' (weighted pseudo-inverse, clipped to the box; "
                          "batched torch) or 'qp' (box-constrained QP, OSQP; needs the qp extra).",
                          choices=("pinv", "qp"))
    weights: list = opt([1.0, 1.0, 1.0, 1.0, 1.0], "W: allocation weights on [T1, T2, T3, L1, L2].", length=5,
                        lo=0.0, lo_open=True)
    slack_weight: list = opt([1e8, 1e8, 1e8], "Q: weight of the unmet demand (surge, sway, yaw) in the qp.",
                             length=3, lo=0.0, lo_open=True)
    rtol: float = opt(1e-6, "A ship is flagged saturated when |applied - demand| > atol + rtol |demand|.",
                      lo=0.0)
    atol: float = opt(1e-6, "See rtol (N, N m).", lo=0.0)

    def check(self, key: str) -> None:
        """Cross-field checks, naming ``key``: a rate limit, when set, > 0."""
        if self.n_rate_max != NO_LIMIT and not self.n_rate_max > 0:
            raise ConfigError(f"{key}.n_rate_max: {self.n_rate_max!r} is out of range; allowed (0, inf)")


def configuration_matrix(p: CyberShip2ActuatorParams, dtype=torch.float64, device="cpu") -> torch.Tensor:
    """B_c: (3, 5) of f = [T1, T2, T3, L1, L2] (Fossen 2021 Sec. 11.2.1)."""
    y1, y2 = p.propeller_y
    xr1, xr2 = p.rudder_x
    return torch.tensor([[1.0, 1.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, 1.0, 1.0, 1.0],
                         [-y1, -y2, p.bow_x, xr1, xr2]], dtype=dtype, device=device)


def safe_sqrt(x: torch.Tensor) -> torch.Tensor:
    """sqrt(max(x, 0)) with a finite gradient everywhere (0 where x <= 0), so that autograd through a
    torch.where branch not taken gives 0, not 0 * inf = NaN."""
    pos = x > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, x, torch.ones_like(x))), torch.zeros_like(x))


def propeller_thrust(p, n: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """T(n, u) of a main propeller (Skjetne et al. 2004): n, u broadcastable, rev/s and m/s."""
    an = n.abs()
    hi = p.T_nn_p * an * n - p.T_nu_p * an * u
    lo = p.T_nn_m * an * n - p.T_nu_m * an * u
    n_up = torch.clamp_min((p.T_nu_p / p.T_nn_p) * u, 0.0)
    n_lo = torch.clamp_max((p.T_nu_m / p.T_nn_m) * u, 0.0)
    return torch.where(n >= n_up, hi, torch.where(n <= n_lo, lo, torch.zeros_like(hi)))


def propeller_speed(p, T: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """n with propeller_thrust(n, u) = T (the branch root; T = 0 -> n = 0), rev/s."""
    bp, bm = p.T_nu_p * u, p.T_nu_m * u
    n_pos = (bp + safe_sqrt(bp * bp + 4.0 * p.T_nn_p * T)) / (2.0 * p.T_nn_p)
    n_neg = (bm - safe_sqrt(bm * bm - 4.0 * p.T_nn_m * T)) / (2.0 * p.T_nn_m)
    return torch.where(T > 0, n_pos, torch.where(T < 0, n_neg, torch.zeros_like(T)))


def bow_thrust(p, n3: torch.Tensor) -> torch.Tensor:
    """T3 = T_n3n3 |n3| n3."""
    return p.T_n3n3 * n3.abs() * n3


def bow_speed(p, T3: torch.Tensor) -> torch.Tensor:
    """n3 with bow_thrust(n3) = T3."""
    return torch.sign(T3) * safe_sqrt(T3.abs() / p.T_n3n3)


def rudder_inflow(p, T: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """u_rud: the flow speed at a rudder behind a propeller of thrust T (momentum theory)."""
    c = 8.0 / (math.pi * p.rho * p.d_prop ** 2)
    slip = u + p.k_u * (safe_sqrt(c * T + u * u) - u)
    return torch.where(u >= 0, slip, u)


def rudder_lift(p, delta: torch.Tensor, u_rud: torch.Tensor) -> torch.Tensor:
    """L(delta, u_rud) = (L_d delta - L_dd |delta| delta) |u_rud| u_rud (+ or - set by sign(u_rud))."""
    q = u_rud.abs() * u_rud
    pos = (p.L_d_p * delta - p.L_dd_p * delta.abs() * delta) * q
    neg = (p.L_d_m * delta - p.L_dd_m * delta.abs() * delta) * q
    return torch.where(u_rud >= 0, pos, neg)


#: a rudder lift within this relative distance of the largest is the largest (rudder_angle)
PEAK_RTOL = 1e-14


def _lift_peak(p, positive: bool, delta_max: float) -> tuple[float, float]:
    """(delta*, g*): the angle of largest lift within |delta| <= delta_max, and that lift per |u_rud| u_rud."""
    Ld, Ldd = (p.L_d_p, p.L_dd_p) if positive else (p.L_d_m, p.L_dd_m)
    peak = Ld / (2.0 * Ldd)
    if peak <= delta_max:   # the peak itself: g* = L_d^2 / (4 L_dd), the value rudder_angle's root reaches there
        return peak, Ld * Ld / (4.0 * Ldd)
    return delta_max, Ld * delta_max - Ldd * delta_max * delta_max


def rudder_angle(p, L: torch.Tensor, u_rud: torch.Tensor, delta_max: float) -> torch.Tensor:
    """delta on the monotone branch with rudder_lift(delta, u_rud) = L, clipped to the largest lift;
    u_rud = 0 (no lift possible) -> 0.

    delta = (L_d - sqrt(4 L_dd (g_pk - |g|))) / (2 L_dd) with g_pk = L_d^2 / (4 L_dd) the lift at the peak: the
    discriminant L_d^2 - 4 L_dd |g| written so that it is exactly 0 there (not the round-off of a difference of
    two large terms, which a fused multiply-add rounds otherwise).  A lift within PEAK_RTOL of the largest,
    |g| >= g* (1 - PEAK_RTOL), gives delta* itself: the allocation's box clips a saturated lift to g* u_rud^2,
    which comes back here as g* give or take an ulp, where the root's slope is infinite (sqrt(eps) in delta);
    the lift of the angle so taken is within PEAK_RTOL of the root's.  The kernel computes the same operations
    (acship/fused/csrc/fused.cpp, cs2_angle)."""
    q = u_rud.abs() * u_rud
    safe = torch.where(q == 0, torch.ones_like(q), q)
    g = torch.where(q == 0, torch.zeros_like(q), L / safe)             # lift per unit |u_rud| u_rud
    out = []
    for positive in (True, False):
        Ld, Ldd = (p.L_d_p, p.L_dd_p) if positive else (p.L_d_m, p.L_dd_m)
        d_star, g_star = _lift_peak(p, positive, delta_max)
        ga = torch.clamp_max(g.abs(), g_star)
        g_pk = Ld * Ld / (4.0 * Ldd)                      # the lift at the peak (also g* where the peak <= delta_max)
        d = (Ld - safe_sqrt(4.0 * Ldd * (g_pk - ga))) / (2.0 * Ldd)
        d = torch.where(ga >= g_star * (1.0 - PEAK_RTOL), torch.full_like(d, d_star), d)   # the largest lift: delta*
        out.append(torch.sign(g) * torch.clamp_max(d, d_star))
    return torch.where(u_rud >= 0, out[0], out[1])


def max_forces(p, u: float = 0.0) -> dict:
    """The largest body forces the actuators deliver at surge speed u (N, N m), each axis alone.

    surge: both propellers at +n_max; sway: bow thruster at n3_max plus both rudders at their lift
    peak in the slipstream of propellers at +n_max; yaw: the larger of the yaw moments of the
    propeller pair at +-n_max (differential thrust) with bow thruster and rudders both turning the
    same way."""
    ut = torch.tensor(float(u), dtype=torch.float64)
    n = torch.tensor(p.n_max, dtype=torch.float64)
    Tp, Tm = float(propeller_thrust(p, n, ut)), float(propeller_thrust(p, -n, ut))
    T3 = float(bow_thrust(p, torch.tensor(p.n3_max, dtype=torch.float64)))
    dmax = math.radians(p.delta_max_deg)
    ur = float(rudder_inflow(p, torch.tensor(Tp, dtype=torch.float64), ut))
    Lmax = _lift_peak(p, ur >= 0, dmax)[1] * ur * ur          # the magnitude, either sign of u_rud
    (y1, y2), xr = p.propeller_y, p.rudder_x
    yaw_diff = abs(y1) * Tp + abs(y2) * abs(Tm)
    # rudders lift in the slipstream (only of a forward-running propeller) at x < 0, bow thruster at x > 0
    yaw = yaw_diff + p.bow_x * T3 + abs(xr[0]) * Lmax + abs(xr[1]) * Lmax
    return {"surge": 2 * Tp, "surge_astern": 2 * Tm, "sway": T3 + 2 * Lmax, "yaw": yaw,
            "thrust_per_propeller": Tp, "bow_thrust": T3, "rudder_lift": Lmax, "rudder_inflow": ur}


@ACTUATORS.register("cybership2")
class CyberShip2Actuators(Actuator):
    """Two propellers with rudders and a bow thruster, allocated and limited (module docstring)."""

    Params = CyberShip2ActuatorParams
    record_fields = {"n": (3,), "delta": (2,), "f": (5,)}

    def __init__(self, params=None):
        super().__init__(params)
        if self.params.allocation == "qp":
            p = self.params
            self._qp = BoxQP(configuration_matrix(p), torch.tensor(p.weights, dtype=torch.float64),
                             torch.tensor(p.slack_weight, dtype=torch.float64))

    def reset(self, batch, dtype, device):
        """Start an episode of ``batch`` ships at rest: the allocation matrices on the device, zero shaft speeds and
        angles."""
        p = self.params
        self.Bc = configuration_matrix(p, dtype, device)
        self.W = torch.tensor(p.weights, dtype=dtype, device=device)
        self.pinv_T = pseudo_inverse(self.Bc, self.W).T.contiguous()        # (3, 5)
        self.n = torch.zeros(batch, 3, dtype=dtype, device=device)
        self.delta = torch.zeros(batch, 2, dtype=dtype, device=device)
        self.dmax = math.radians(p.delta_max_deg)
        self.n_lim = torch.tensor([p.n_max, p.n_max, p.n3_max], dtype=dtype, device=device)

    def box(self, u: torch.Tensor):
        """(lo, hi): (B, 5) bounds on f at surge speed u (B,) and the current shaft speeds."""
        p = self.params
        u1 = u[:, None]
        nm = torch.full_like(u1, p.n_max)
        Tp, Tm = propeller_thrust(p, nm, u1), propeller_thrust(p, -nm, u1)
        T3 = p.T_n3n3 * p.n3_max ** 2 * torch.ones_like(u1)
        ur = rudder_inflow(p, propeller_thrust(p, self.n[:, :2], u1), u1)            # (B, 2)
        gp, gm = _lift_peak(p, True, self.dmax)[1], _lift_peak(p, False, self.dmax)[1]
        Lmax = torch.where(ur >= 0, gp * ur * ur, gm * ur * ur)
        lo = torch.cat([Tm, Tm, -T3, -Lmax], -1)
        hi = torch.cat([Tp, Tp, T3, Lmax], -1)
        return lo, hi

    def apply(self, k, tau_demand, nu, h):
        """(tau_applied: (B, 3), info): allocate tau_demand to the actuators within their limits at surge speed nu[:,
        0]."""
        p = self.params
        u = nu[:, 0]
        lo, hi = self.box(u)
        if p.allocation == "qp":
            f, _, _ = self._qp.solve(tau_demand, lo, hi)
        else:
            f = torch.minimum(torch.maximum(tau_demand @ self.pinv_T, lo), hi)
        u1 = u[:, None]
        n_cmd = torch.cat([propeller_speed(p, f[:, 0:2], u1), bow_speed(p, f[:, 2:3])], -1)
        n_lim = self.n_lim
        dn = n_cmd - self.n
        if p.n_rate_max != NO_LIMIT:
            dn = torch.clamp(dn, -p.n_rate_max * h, p.n_rate_max * h)
        n = torch.minimum(torch.maximum(self.n + dn, -n_lim), n_lim)
        T = propeller_thrust(p, n[:, 0:2], u1)
        T3 = bow_thrust(p, n[:, 2:3])
        ur = rudder_inflow(p, T, u1)
        d_cmd = rudder_angle(p, f[:, 3:5], ur, self.dmax)
        step = math.radians(p.delta_rate_deg) * h
        delta = torch.clamp(self.delta + torch.clamp(d_cmd - self.delta, -step, step), -self.dmax, self.dmax)
        L = rudder_lift(p, delta, ur)
        f_applied = torch.cat([T, T3, L], -1)
        tau = f_applied @ self.Bc.T
        self.n, self.delta = n, delta
        sat = ~demand_met(tau_demand, tau, p.rtol, p.atol)
        return tau, {"saturated": sat, "n": n, "delta": delta, "f": f_applied}
