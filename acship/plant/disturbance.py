"""Disturbances Gamma = Gamma_bar + Gamma_tilde (paper eq. 3, 4, 53; D5, D7-D9).

Window membership is by step index (D8): step k is inside [t0, t1) when
round(t0 / h) <= k < round(t1 / h).  The config checks 0 <= t0 < t1;
a window past the run is cut at its end before rounding, so no end time, however
large, overflows the index.
"""

from __future__ import annotations

import torch

from ..seeding import per_ship_normal


def window_steps(t0: float, t1: float, steps: int, h: float) -> slice:
    """The steps of [t0, t1) (D8 rule), cut at the run's end."""
    end = steps * h
    return slice(int(round(min(t0, end) / h)), int(round(min(t1, end) / h)))


def window_mask(windows, steps: int, h: float) -> torch.Tensor:
    """(T,) bool: step k inside any window [t0, t1) (D8 rule)."""
    mask = torch.zeros(steps, dtype=torch.bool)
    for t0, t1 in windows:
        mask[window_steps(t0, t1, steps, h)] = True
    return mask


def delta_schedule(windows, deltas, steps: int, h: float) -> torch.Tensor:
    """(T, 3) Delta(t_k): piecewise constant, zero outside every window (D8)."""
    sched = torch.zeros(steps, 3, dtype=torch.float64)
    for (t0, t1), d in zip(windows, deltas):
        sched[window_steps(t0, t1, steps, h)] = torch.tensor(d, dtype=torch.float64)
    return sched


def deterministic_gamma(nu: torch.Tensor, t: float | torch.Tensor) -> torch.Tensor:
    """Gamma_bar of eq. 53 (D7) from the ship's own nu: (B, 3) and t in s."""
    u, v, r = nu.unbind(-1)
    st = 0.01 * torch.sin(torch.as_tensor(t, dtype=nu.dtype, device=nu.device))
    return torch.stack([0.1 * v ** 3 + 0.06 * u + st, u * r + 0.1 * u + st,
                        0.4 * u * r + v * v + st], -1)


class Disturbance:
    """Batched disturbance for one episode.

    ``xi``: (T, B, 3) standard normals, ship b from its own seeded stream (D8);
    ``stochastic``: (T, B, 3) the held Gamma_tilde_k = Delta(t_k) xi_k / sqrt(h),
    fixed at set-up, so that two controllers given the same seed see the
    same stochastic forcing ship by ship.
    """

    def __init__(self, cfg, steps: int, h: float, batch: int, seed: int, dtype, device,
                 episode: int = 0):
        self.h, self.steps = h, steps
        self.cfg, self.dtype, self.device = cfg, dtype, device
        mask = window_mask(cfg.deterministic_windows, steps, h)
        self.det_mask = mask.tolist()
        self.det_scale = cfg.deterministic_scale
        delta = delta_schedule(cfg.stochastic_windows, cfg.stochastic_delta, steps, h) * cfg.delta_scale
        self.delta = delta.to(device, dtype)
        self.stochastic = self.draw(seed, batch, episode)
        self._det_on = self.det_scale > 0 and bool(cfg.deterministic_windows)
        self._det_mask_t = mask.to(device)
        self._ships = None

    def draw(self, seed: int, batch: int, episode: int = 0) -> torch.Tensor:
        """(T, batch, 3) the held Gamma_tilde_k of ``batch`` ships from seed ``seed``'s streams (D8)."""
        cfg = self.cfg
        if cfg.stochastic_windows and cfg.delta_scale > 0:
            xi = per_ship_normal(seed, "disturbance", batch, (self.steps, 3), self.dtype, self.device, episode)
            return self.delta[:, None, :] * xi.transpose(0, 1) / self.h ** 0.5
        return torch.zeros(self.steps, batch, 3, dtype=self.dtype, device=self.device)

    def __call__(self, k, nu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(Gamma_k, Gamma_tilde_k), each (B, 3), evaluated once at t_k from nu_k (D6).

        ``k``: the step of every ship (an int), or a (B,) tensor of per-ship steps (ships each at
        its own step of its own episode; a step past the last is held at the last)."""
        if isinstance(k, torch.Tensor):
            return self._per_ship(k, nu)
        g_tilde = self.stochastic[k]
        if self.det_mask[k] and self.det_scale > 0:
            return g_tilde + self.det_scale * deterministic_gamma(nu, k * self.h), g_tilde
        return g_tilde, g_tilde

    def _per_ship(self, k: torch.Tensor, nu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """__call__ with k: (B,) per-ship steps; t_k = k h in double, then the run's dtype (D6)."""
        k = k.clamp(max=self.steps - 1)
        if self._ships is None or self._ships.shape[0] != k.shape[0]:
            self._ships = torch.arange(k.shape[0], device=k.device)
        g_tilde = self.stochastic[k, self._ships]
        if not self._det_on:
            return g_tilde, g_tilde
        t = (k.to(torch.float64) * self.h).to(self.dtype)
        det = g_tilde + self.det_scale * deterministic_gamma(nu, t)
        return torch.where(self._det_mask_t[k][:, None], det, g_tilde), g_tilde
