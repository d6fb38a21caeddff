"""Disturbances Gamma = Gamma_bar + Gamma_tilde (paper eq. 3, 4, 53; D5, D7-D9).

Window membership is by step index (D8): step k is inside [t0, t1) when
round(t0 / h) <= k < round(t1 / h).  The config checks 0 <= t0 < t1 (issue 11);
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
        self.det_mask = window_mask(cfg.deterministic_windows, steps, h).tolist()
        self.det_scale = cfg.deterministic_scale
        delta = delta_schedule(cfg.stochastic_windows, cfg.stochastic_delta, steps, h) * cfg.delta_scale
        self.delta = delta.to(device, dtype)
        if cfg.stochastic_windows and cfg.delta_scale > 0:
            xi = per_ship_normal(seed, "disturbance", batch, (steps, 3), dtype, device, episode)
            self.stochastic = self.delta[:, None, :] * xi.transpose(0, 1) / h ** 0.5
        else:
            self.stochastic = torch.zeros(steps, batch, 3, dtype=dtype, device=device)

    def __call__(self, k: int, nu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(Gamma_k, Gamma_tilde_k), each (B, 3), evaluated once at t_k from nu_k (D6)."""
        g_tilde = self.stochastic[k]
        if self.det_mask[k] and self.det_scale > 0:
            return g_tilde + self.det_scale * deterministic_gamma(nu, k * self.h), g_tilde
        return g_tilde, g_tilde
