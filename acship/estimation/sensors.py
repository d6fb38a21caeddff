"""Position and heading sensors (D30).

    z_k = [x_k + sigma_p n_x, y_k + sigma_p n_y, psi_k + sigma_psi n_psi],   n ~ N(0, 1) i.i.d.

per ship from its own seeded stream ("sensors"; acship.seeding), drawn at
reset for every step 0..T so that a ship's noise does not depend on the batch
or on the controller (two controllers with the same seed see the same sensor
noise, ship by ship).  A new sample arrives every ``rate_divisor`` control
steps; each sample is lost with probability ``dropout`` (stream "dropout";
the sample at k = 0 is never lost).  Between new samples the last one is held.
The compass reports psi wrapped to [-pi, pi) when ``heading_wrap`` is on.

Delay (``sensors.delay`` in s, rounded to d = round(delay / dt) control steps): the output at step k
is the held sample of step k - d, so a sample taken at step j (every ``rate_divisor`` steps) reaches
the controller at step j + d and stays until the next one arrives:

    z_out(k) = z_held(max(k - d, 0)),    fresh_out(k) = fresh(k - d) for k > d, (k == 0) for k <= d,

that is, for the first d steps the output is the initial measurement z_held(0) = z(0) (a delayed
sensor switched on at t = 0 reports its first sample at once and holds it; this keeps k = 0
well defined for every estimator), and each sample is flagged fresh once (the sample of step 0
at k = 0, not again at k = d).  The noise of a sample is the noise drawn for the step it was
taken at, so a delayed sensor reports exactly the undelayed sensor's samples, d steps late.
"""

from __future__ import annotations

import math

import torch

from ..config.checks import register_check
from ..errors import ConfigError
from ..plant.gnc import wrap_angle
from ..seeding import per_ship_normal, per_ship_uniform
from .base import SENSORS


class Sensors:
    """Batched sensor model for one run.

    ``sigma``: (B, 3) or (3,) stds [m, m, rad] (a per-ship std lets one batch
    hold several noise levels; see :func:`acship.estimation.observers.build_sensor_observer`).
    ``streams``: optional (B,) ship indices whose random streams each ship draws
    (default ship b draws stream b); a study can so give several ships the same
    standardised noise (common random numbers).
    ``delay_steps``: d >= 0, the measurement delay in control steps (module docstring).
    """

    def __init__(self, sigma, steps: int, rate_divisor: int = 1, dropout: float = 0.0,
                 heading_wrap: bool = True, seed: int = 0, device="cpu", streams=None, delay_steps: int = 0):
        self.sigma = torch.as_tensor(sigma, dtype=torch.float64, device=device)
        if isinstance(delay_steps, bool) or not isinstance(delay_steps, int) or delay_steps < 0:
            raise ValueError(f"sensors.delay: expected a whole number of control steps >= 0, got {delay_steps!r}")
        self.delay_steps = delay_steps
        self.steps, self.rate_divisor, self.dropout = steps, int(rate_divisor), float(dropout)
        self.heading_wrap, self.seed, self.device = heading_wrap, seed, device
        self.streams = None if streams is None else torch.as_tensor(streams, dtype=torch.long).reshape(-1)

    def reset(self, batch: int, episode: int = 0) -> None:
        """Draw the noise (T+1, B, 3) and the arrival mask (T+1, B) for one episode."""
        T1, dev = self.steps + 1, self.device
        sigma = self.sigma.expand(batch, 3)
        ids = torch.arange(batch) if self.streams is None else self.streams
        if ids.numel() != batch or int(ids.min()) < 0:
            raise ValueError(f"sensor streams: expected {batch} ship indices >= 0, got {ids.tolist()}")
        n_streams = int(ids.max()) + 1
        n = per_ship_normal(self.seed, "sensors", n_streams, (T1, 3), torch.float64, dev, episode)[ids.to(dev)]
        self.noise = n.transpose(0, 1) * sigma                                  # (T+1, B, 3)
        k = torch.arange(T1, device=dev)
        fresh = (k % self.rate_divisor == 0)[:, None].expand(T1, batch).clone()
        if self.dropout > 0:
            u = per_ship_uniform(self.seed, "dropout", n_streams, (T1,), torch.float64, dev, episode)[ids.to(dev)]
            fresh &= u.transpose(0, 1) >= self.dropout
        fresh[0] = True
        self.fresh = fresh
        self.z = None
        self._held: list = []            # held samples of steps k - d .. k (a delay line of d + 1 entries)

    def measure(self, k: int, eta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(z_k: (B, 3) float64, the sample held when none arrived; fresh_k: (B,) bool, a new sample)."""
        z = eta.to(torch.float64) + self.noise[k]
        if self.heading_wrap:
            z = torch.cat([z[:, 0:2], wrap_angle(z[:, 2:3])], -1)
        fresh = self.fresh[k]
        if self.z is not None:
            z = torch.where(fresh[:, None], z, self.z)
        self.z = z
        d = self.delay_steps
        if d == 0:
            return z, fresh
        self._held.append(z)
        if len(self._held) > d + 1:
            self._held.pop(0)
        if k <= d:
            return self._held[0], fresh if k == 0 else torch.zeros_like(fresh)
        return self._held[0], self.fresh[k - d]


def delay_steps(delay: float, dt: float) -> int:
    """d = floor(delay / dt + 1/2): a delay in s as whole control steps (half a step rounds up)."""
    return int(math.floor(delay / dt + 0.5))


@register_check("sensor_delay")
def _check_delay(cfg) -> None:
    """A delay that rounds to no step would be a silent no-op: refused (nothing a user types may be one)."""
    s = SENSORS.get(cfg.sensors.kind).settings(cfg)
    d = getattr(s, "delay", 0.0)
    if d > 0 and delay_steps(d, cfg.sim.dt) == 0:
        raise ConfigError(f"sensors.delay: {d!r} s rounds to 0 control steps (sim.dt = {cfg.sim.dt:g} s); "
                          f"allowed: 0, or at least half a step ({cfg.sim.dt / 2:g} s)")


def sensor_sigma(sensors_cfg, noise_scale=None, batch: int | None = None, device="cpu") -> torch.Tensor:
    """(B, 3) or (3,) stds [sigma_p, sigma_p, sigma_psi] in m, m, rad; ``noise_scale``: (B,) multiplies them."""
    s = torch.tensor([sensors_cfg.sigma_p, sensors_cfg.sigma_p, math.radians(sensors_cfg.sigma_psi_deg)],
                     dtype=torch.float64, device=device)
    if noise_scale is None:
        return s
    scale = torch.as_tensor(noise_scale, dtype=torch.float64, device=device).reshape(-1)
    if batch is not None and scale.numel() != batch:
        raise ValueError(f"noise_scale: expected one factor per ship ({batch}), got {scale.numel()}")
    if (scale < 0).any() or not torch.isfinite(scale).all():
        raise ValueError("noise_scale: factors must be finite and >= 0")
    return scale[:, None] * s
