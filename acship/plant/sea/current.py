"""``current``: an ocean current, constant or first-order Gauss-Markov in speed and direction.

Fossen 2021 Sec. 10.3: the current speed V_c and direction beta_c (NED, the direction the water
flows towards) each follow

    x_dot + mu x = w,    x = V_c - V_mean (or beta_c - beta_mean),   w white, intensity sigma^2,

stepped exactly (:func:`acship.plant.sea.base.ou_step_coefficients`) and kept within bounds
(V_min <= V_c <= V_max: Fossen's saturating limiter, here a clip of the state after each step;
the direction is unbounded).  sigma = 0 is the constant current.  The ship feels the current
through the relative velocity (:mod:`acship.plant.sea.base`); the model itself exerts no force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ...config.fields import opt
from ...errors import ConfigError
from ...seeding import per_ship_normal
from .base import SEA_MODELS, SeaModel, ned_to_body_current, ou_step_coefficients


@dataclass(frozen=True)
class CurrentParams:
    """Mean current and its Gauss-Markov variation (Fossen 2021 Sec. 10.3)."""

    speed: float = opt(0.0, "Mean current speed V_c (m/s).", lo=0.0)
    direction_deg: float = opt(0.0, "Mean direction beta_c the water flows towards (deg, NED, 0 = north).")
    speed_mu: float = opt(0.0, "mu of the speed's Gauss-Markov process (1/s; 0 = Wiener).", lo=0.0)
    speed_sigma: float = opt(0.0, "Intensity sigma of the speed's white noise (m/s per sqrt s; 0 = constant).",
                             lo=0.0)
    speed_min: float = opt(0.0, "Lower bound on V_c (m/s).", lo=0.0)
    speed_max: float = opt(10.0, "Upper bound on V_c (m/s).", lo=0.0)
    direction_mu: float = opt(0.0, "mu of the direction's Gauss-Markov process (1/s).", lo=0.0)
    direction_sigma_deg: float = opt(0.0, "Intensity of the direction's white noise (deg per sqrt s).", lo=0.0)

    def check(self, key: str) -> None:
        """Cross-field checks, naming ``key``: speed_min <= speed <= speed_max."""
        if not self.speed_min <= self.speed <= self.speed_max:
            raise ConfigError(f"{key}.speed: {self.speed!r} is out of range; allowed [speed_min, speed_max] = "
                              f"[{self.speed_min!r}, {self.speed_max!r}]")


@SEA_MODELS.register("current")
class Current(SeaModel):
    """V_c(t_k), beta_c(t_k) per ship (stream ``sea-current``), rotated into the body frame."""

    Params = CurrentParams
    record_fields = {"current_speed": (), "current_direction": ()}

    def reset(self, batch, steps, h, seed, episode, dtype, device):
        """Draw the episode's current speed and direction (Gauss-Markov, per ship) over the steps."""
        p = self.params
        T1 = steps + 1
        n = per_ship_normal(seed, self.stream, batch, (T1, 2), torch.float64, "cpu", episode).numpy()  # (B, T+1, 2)
        a_v, s_v = ou_step_coefficients(p.speed_mu, p.speed_sigma, h)
        a_d, s_d = ou_step_coefficients(p.direction_mu, math.radians(p.direction_sigma_deg), h)
        x = np.zeros((T1, batch, 2))
        xv, xd = np.zeros(batch), np.zeros(batch)
        lo, hi = p.speed_min - p.speed, p.speed_max - p.speed
        for k in range(1, T1):               # once per episode, at reset (a scan over time, not over ships)
            xv = np.clip(a_v * xv + s_v * n[:, k, 0], lo, hi)
            xd = a_d * xd + s_d * n[:, k, 1]
            x[k, :, 0], x[k, :, 1] = xv, xd
        self.V = (p.speed + torch.from_numpy(x[..., 0])).to(device, dtype)                     # (T+1, B)
        self.beta = (math.radians(p.direction_deg) + torch.from_numpy(x[..., 1])).to(device, dtype)

    def current(self, k, eta):
        """nu_c: (B, 3), the current in BODY at step k."""
        return ned_to_body_current(eta[:, 2], self.V[k], self.beta[k])

    def record(self, k):
        """The recorded fields at step k: (B,) each."""
        return {"current_speed": self.V[k], "current_direction": self.beta[k]}
