"""The tuning cost of one parameter set: sum_m w_m * mean over the tuning ships of metric m (D31)."""

from __future__ import annotations

import contextlib
import logging

import numpy as np


@contextlib.contextmanager
def quiet_divergence():
    """acship's warnings (a diverged ship, a window past the end) off while a tuner tries gains:
    a diverged trial is recorded as pruned, and its lines would bury the progress."""
    log = logging.getLogger("acship")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def per_ship_metrics(result) -> dict:
    """A run's per-ship D31 metrics (B,) plus the position RMSE sqrt(rmse_x^2 + rmse_y^2) per window."""
    out = dict(result.per_ship)
    for w in ("all", "after"):
        out[f"rmse_pos_{w}"] = np.sqrt(np.asarray(out[f"rmse_x_{w}"]) ** 2 + np.asarray(out[f"rmse_y_{w}"]) ** 2)
    return out


def cost_of(metrics: dict, weights: dict) -> np.ndarray:
    """(B,) per-ship cost sum_m w_m metric_m; NaN for a diverged ship (its metrics are NaN)."""
    c = 0.0
    for m, w in weights.items():
        c = c + w * np.asarray(metrics[m], dtype=np.float64)
    return np.asarray(c, dtype=np.float64)


def run_chunks(cfg_dict: dict, space, overrides=()):
    """Yield (seed, per-ship cost (b,)) for each tuning seed in turn, so that a caller can report the
    running mean and stop early (pruning).  Every chunk is one batched episode of the public API."""
    from ..config import load_config
    from ..engine.runner import simulate

    for seed, n in zip(space.seeds, space.ships_per_seed()):
        cfg = load_config(cfg_dict, list(overrides), batch=n, seed=seed)
        with quiet_divergence():
            result = simulate(cfg)
        yield seed, cost_of(per_ship_metrics(result), space.cost)
