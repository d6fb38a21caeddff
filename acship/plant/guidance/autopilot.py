"""Heading autopilot and surge-speed controller for underactuated vessels.

``pid-pole-placement``: PVS's Otter heading autopilot (``otter.headingAutopilot`` with
``control.PIDpolePlacement`` and ``guidance.refModel3``; Fossen 2021, Ch. 15 on PID pole placement and
Ch. 12 on reference models).  For the yaw model m r_dot + d r = N with m = 41.4 kg m^2, d = m / T:

    N = -K_p e - K_d e_r - K_i z,   e = psi - psi_d,  e_r = r - r_d,  z[k+1] = z[k] + h e,
    K_p = m w_n^2 - k,   K_d = 2 zeta w_n m - d,   K_i = (w_n / 10) K_p,

where (psi_d, r_d, a_d) come from a third-order reference model of the commanded heading psi_ref,

    j_d = w_d^3 (psi_ref - psi_d) - (2 zeta_d + 1) w_d^2 r_d - (2 zeta_d + 1) w_d a_d,

integrated by forward Euler with |r_d| <= r_max.  ``wrap = true`` (the default) takes e through ssa and feeds
the reference model psi_d + ssa(psi_ref - psi_d), so that a guidance law's heading in [-pi, pi) never makes
the ship turn the long way; ``wrap = false`` is PVS's literal law (for an unwrapped psi_ref).

``surge-pi``: X = X_0 + d_u u_d + K_p (u_d - u) + K_i int (u_d - u): feed-forward of the linear surge damping
plus PI on the speed error (Fossen 2021, Ch. 15); X_0 alone is PVS's constant pilot surge force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..gnc import ssa
from ..vessels.base import param
from .base import AUTOPILOTS, SPEED_CONTROLLERS, Part


@AUTOPILOTS.register("pid-pole-placement")
class HeadingPID(Part):
    """PID heading autopilot by pole placement with a 3rd-order reference model (PVS's Otter); states (B,)."""

    table = "guidance.autopilot.params"

    @dataclass(frozen=True)
    class Params:
        """Defaults: PVS ``otter.py`` / ``control.PIDpolePlacement``."""

        m: float = param(41.4, "yaw inertia including added mass in the design model (kg m^2)", lo=0.0, lo_open=True)
        T: float = param(1.0, "yaw time constant of the design model: d = m / T (s)", lo=0.0, lo_open=True)
        k: float = param(0.0, "yaw spring constant of the design model (N m / rad)", lo=0.0)
        wn: float = param(2.5, "closed-loop natural frequency w_n (rad/s)", lo=0.0, lo_open=True)
        zeta: float = param(1.0, "closed-loop relative damping zeta (-)", lo=0.0, lo_open=True)
        wn_d: float = param(0.5, "reference-model natural frequency (rad/s)", lo=0.0, lo_open=True)
        zeta_d: float = param(1.0, "reference-model relative damping (-)", lo=0.0, lo_open=True)
        r_max_deg: float = param(10.0, "reference-model yaw-rate limit (deg/s)", lo=0.0, lo_open=True)
        wrap: bool = param(True, "errors through ssa and the command unwrapped near psi_d (false: PVS literal)")

    def reset(self, batch: int) -> None:
        """z = psi_d = r_d = a_d = 0 (PVS's initial states)."""
        z = torch.zeros(batch, dtype=self.dtype, device=self.device)
        self.e_int, self.psi_d, self.r_d, self.a_d = z, z.clone(), z.clone(), z.clone()

    def start(self, psi: torch.Tensor) -> None:
        """Start the reference model at the ships' headings psi: (B,) (no initial transient)."""
        self.psi_d = psi.clone()

    def moment(self, psi: torch.Tensor, r: torch.Tensor, psi_ref: torch.Tensor, h: float) -> torch.Tensor:
        """N: (B,) for heading psi, yaw rate r and commanded heading psi_ref: (B,); advances the states by h."""
        p = self.params
        d = 1.0 / (p.T / p.m)           # d = 1/K with K = T/m, as PVS computes it
        Kp = p.m * p.wn ** 2.0 - p.k
        Kd = p.m * 2.0 * p.zeta * p.wn - d
        Ki = (p.wn / 10.0) * Kp
        e = ssa(psi - self.psi_d) if p.wrap else psi - self.psi_d
        e_r = r - self.r_d
        N = -Kp * e - Kd * e_r - Ki * self.e_int
        self.e_int = self.e_int + h * e
        ref = self.psi_d + ssa(psi_ref - self.psi_d) if p.wrap else psi_ref
        w, z = p.wn_d, p.zeta_d
        j_d = w ** 3 * (ref - self.psi_d) - (2 * z + 1) * w ** 2 * self.r_d - (2 * z + 1) * w * self.a_d
        r_max = p.r_max_deg * math.pi / 180
        self.psi_d = self.psi_d + h * self.r_d
        self.r_d = (self.r_d + h * self.a_d).clamp(-r_max, r_max)
        self.a_d = self.a_d + h * j_d
        return N


@SPEED_CONTROLLERS.register("surge-pi")
class SurgePI(Part):
    """Surge-speed controller: X = X_0 + d_u u_d + K_p (u_d - u) + K_i int (u_d - u); states (B,)."""

    table = "guidance.speed.params"

    @dataclass(frozen=True)
    class Params:
        """Defaults suit the Otter (d_u = 24.4 g / (6 knots), PVS's surge damping)."""

        u_d: float = param(1.5, "desired surge speed (m/s)")
        X_0: float = param(0.0, "constant surge force (N); PVS's pilot input tau_X")
        d_u: float = param(24.4 * 9.81 / (6 * 0.5144), "linear surge damping for the feed-forward (N s/m)", lo=0.0)
        kp: float = param(50.0, "proportional gain (N s/m)", lo=0.0)
        ki: float = param(10.0, "integral gain (N/m)", lo=0.0)
        X_max: float = param(1.0e9, "|X| limit and anti-windup: the integral stops while X is clipped (N)",
                             lo=0.0, lo_open=True)

    def reset(self, batch: int) -> None:
        """int (u_d - u) = 0."""
        self.z = torch.zeros(batch, dtype=self.dtype, device=self.device)

    def force(self, u: torch.Tensor, h: float, u_d: torch.Tensor | float | None = None) -> torch.Tensor:
        """X: (B,) for surge speed u: (B,) (u_d: a (B,) tensor or a number overriding ``Params.u_d``)."""
        p = self.params
        ud = p.u_d if u_d is None else u_d
        e = ud - u
        X = p.X_0 + p.d_u * ud + p.kp * e + p.ki * self.z
        Xc = X.clamp(-p.X_max, p.X_max)
        self.z = torch.where(Xc == X, self.z + h * e, self.z)   # conditional integration (anti-windup)
        return Xc
