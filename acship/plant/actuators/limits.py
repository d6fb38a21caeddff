"""``limits``: per-axis saturation, rate limit and first-order lag on the generalised force.

Per axis i (surge, sway, yaw), each control step k of length h with the demand tau_d held:

    c_k   = clip(tau_d, -max_i, max_i)                                saturation
    r_k   = r_{k-1} + clip(c_k - r_{k-1}, -rate_max_i h, rate_max_i h)  rate limit (r_{-1} = 0)
    T_i x_dot = r_k - x                                               lag, x(t_k) = x_k

The lag is discretised exactly for r held over the step (zero-order hold; Franklin, Powell and
Workman, *Digital Control of Dynamic Systems*, 3rd ed., Sec. 4.3.3): with a = exp(-h / T_i),

    x_{k+1}       = r_k + a (x_k - r_k)
    tau_applied_k = (1/h) int_{t_k}^{t_k+1} x dt = r_k + (x_k - r_k) (T_i / h) (1 - a)

so the held force the plant integrates carries the lag's exact impulse over the step (D6 holds
every input over a step).  T_i = 0 is no lag (a = 0, tau_applied = r_k); leaving ``max`` or
``rate_max`` out is no limit on that axis.  A ship is flagged ``saturated`` at step k when the bound
or the rate limit cut its demand on some axis (the lag alone does not: it delivers the demand late).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ...config.fields import opt
from .base import ACTUATORS, Actuator
from .params import NO_LIMIT, check_limits


@dataclass(frozen=True)
class LimitsParams:
    """Per-axis limits [surge, sway, yaw] on the body-frame generalised force."""

    max: list = opt([NO_LIMIT] * 3, "Largest |tau| per axis [N, N, N m]; left out: no limit.", length=3,
                    lo=0.0, lo_open=True)
    rate_max: list = opt([NO_LIMIT] * 3, "Largest |d tau / dt| per axis [N/s, N/s, N m/s]; left out: no limit.",
                         length=3, lo=0.0, lo_open=True)
    time_constant: list = opt([0.0] * 3, "First-order lag time constant T per axis (s); 0: no lag.", length=3,
                              lo=0.0)

    def check(self, key: str) -> None:
        """Cross-field checks, naming ``key``: limits > 0 (inf: none), time constants >= 0."""
        check_limits(key, "max", self.max)
        check_limits(key, "rate_max", self.rate_max)
        check_limits(key, "time_constant", self.time_constant, allow_zero=True)


@ACTUATORS.register("limits")
class Limits(Actuator):
    """Saturation, rate limit and exact first-order lag per axis (module docstring)."""

    Params = LimitsParams
    record_fields = {"tau_lag": (3,)}

    def reset(self, batch, dtype, device):
        """Start an episode of ``batch`` ships: zero force and lag states."""
        p = self.params
        self._max = torch.tensor(p.max, dtype=dtype, device=device)
        self._rate = torch.tensor(p.rate_max, dtype=dtype, device=device)
        self._T = [float(t) for t in p.time_constant]
        self.r = torch.zeros(batch, 3, dtype=dtype, device=device)
        self.x = torch.zeros(batch, 3, dtype=dtype, device=device)
        self._h = None

    def _coefficients(self, h: float, like: torch.Tensor):
        """(a, g): (3,) each, exp(-h / T) and (T / h)(1 - a), made once per step length (no per-step copies)."""
        if self._h != h:
            a = [math.exp(-h / T) if T > 0 else 0.0 for T in self._T]
            g = [(T / h) * (1.0 - ai) if T > 0 else 0.0 for T, ai in zip(self._T, a)]
            self._a = torch.tensor(a, dtype=like.dtype, device=like.device)
            self._g = torch.tensor(g, dtype=like.dtype, device=like.device)
            self._h = h
        return self._a, self._g

    def apply(self, k, tau_demand, nu, h):
        """(tau_applied: (B, 3), {'saturated': (B,)}): tau_demand bounded, rate limited and lagged."""
        c = torch.minimum(torch.maximum(tau_demand, -self._max), self._max)
        step = self._rate * h
        dc = c - self.r
        r = self.r + torch.minimum(torch.maximum(dc, -step), step)
        # saturated: a bound or the rate limit cut the demand on some axis (the lag alone does not count:
        # it delivers the demand, late; anti-windup is about what the actuator cannot deliver at all)
        sat = ((tau_demand.abs() > self._max) | (dc.abs() > step)).any(-1)
        a_t, g_t = self._coefficients(h, r)
        dx = self.x - r
        applied = r + dx * g_t
        self.x = r + dx * a_t
        self.r = r
        return applied, {"saturated": sat, "tau_lag": self.x}
