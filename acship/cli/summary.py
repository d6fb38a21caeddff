"""The lines a command prints about a run's D31 metrics: name, window, value, unit, interval."""

from __future__ import annotations

import math

AXES = ("x", "y", "psi")
UNITS = {"x": "m", "y": "m", "psi": "rad"}


def _g(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.4g}"


def metric_line(name: str, summary: dict, t_after: float) -> str:
    """'RMSE x (t >= 5 s)  0.113 m   95% CI 0.103 .. 0.123 (32 ships)'; one ship: no interval."""
    kind, ax, window = name.split("_")
    head = f"RMSE {ax} ({f't >= {t_after:g} s' if window == 'after' else 'whole run'})"
    n = summary.get("n", 0)
    value = f"{_g(summary['mean'])} {UNITS[ax]}"
    if n >= 2 and math.isfinite(summary.get("ci_low", float("nan"))):
        tail = f"95% CI {_g(summary['ci_low'])} .. {_g(summary['ci_high'])} {UNITS[ax]} over {n} ships"
    else:
        tail = f"{n} ship{'s' if n != 1 else ''}: no interval"
    return f"  {head:<22} {value:<12} {tail}"


def rmse_lines(aggregate: dict, t_after: float) -> list[str]:
    """RMSE of each axis after t_after and over the whole run (D31)."""
    return [metric_line(f"rmse_{ax}_{w}", aggregate[f"rmse_{ax}_{w}"], t_after)
            for w in ("after", "all") for ax in AXES if f"rmse_{ax}_{w}" in aggregate]


def short_rmse(means: dict, window: str = "all", t_after: float = 5.0) -> str:
    """'RMSE (whole run) x 0.1 m, y 0.2 m, psi 0.02 rad' from {metric: mean}."""
    w = "whole run" if window == "all" else f"t >= {t_after:g} s"
    parts = [f"{ax} {_g(means[f'rmse_{ax}_{window}'])} {UNITS[ax]}" for ax in AXES]
    return f"RMSE ({w}) " + ", ".join(parts)
