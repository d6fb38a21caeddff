"""Why a ship diverged, in words a user reads: shared by the runner and the fused kernel."""

from __future__ import annotations

import numpy as np

STATE_NAMES = ("x", "y", "psi", "u", "v", "r")


def format_time(t: float) -> str:
    """A time in s as a user reads it: 8.04, not 8.040000000000001 (k h in floating point)."""
    return f"{round(float(t), 9):.12g}"


def _fmt_beyond(v: float, bound: float) -> str:
    """|v| > bound with the fewest significant digits (at least 3) that still read as beyond it."""
    for digits in range(3, 18):
        text = f"{v:.{digits}g}"
        if float(text) > bound:
            return text
    return repr(v)


def divergence_reason(state, position_bound: float, velocity_bound: float) -> str:
    """Why a ship diverged, from the [x, y, psi, u, v, r] that crossed: the first component that
    is not finite (``v = nan (not finite)``), else the first beyond its bound
    (``|y| = 5.13 > sim.position_bound = 5.1``)."""
    state = [float(x) for x in state]
    for name, x in zip(STATE_NAMES, state):
        if not np.isfinite(x):
            return f"{name} = {x} (not finite)"
    for i, (name, x) in enumerate(zip(STATE_NAMES, state)):
        key, bound = ("sim.position_bound", position_bound) if i < 3 else ("sim.velocity_bound", velocity_bound)
        if abs(x) > bound:
            return f"|{name}| = {_fmt_beyond(abs(x), bound)} > {key} = {bound:.15g}"
    return "state beyond sim.position_bound / sim.velocity_bound"  # pragma: no cover - not reached


def diverged_ships(div_step, div_state, steps: int, h: float, position_bound: float,
                   velocity_bound: float) -> tuple[np.ndarray, list[dict]]:
    """(mask (B,) bool, list of {ship, step, t, reason}) from the step each ship diverged at
    (``div_step``: (B,) int, > steps for a ship that did not) and the [eta, nu] that crossed
    (``div_state``: (B, 6)); shared by both backends of the engine."""
    div_step = np.asarray(div_step)
    mask = div_step <= steps
    diverged = []
    for b in np.nonzero(mask)[0]:
        s = int(div_step[b])
        diverged.append({"ship": int(b), "step": s, "t": round(s * h, 9),
                         "reason": divergence_reason(div_state[b], position_bound, velocity_bound)})
    return mask, diverged


def divergence_lines(diverged: list[dict]) -> list[str]:
    """One line per diverged ship (the runner logs them to the ``acship`` logger; it prints nothing)."""
    return [f"acship: ship {d['ship']} diverged at step {d['step']} (t = {format_time(d['t'])} s): "
            f"{d['reason']}; its later samples are NaN" for d in diverged]
