"""Checks that span fields, run after every field is valid on its own.

The checks that belong to a part above the config layer (the plant's inertia,
a path's parameters, a controller's own parameters, the estimator, the
learner's implementation) are registered by that part with
:func:`register_check`, so this module imports nothing above it and a
plugin can add its own.
"""

from __future__ import annotations

from typing import Callable

from ..errors import ConfigError
from .fields import is_number

#: (name, check) pairs; each check raises ConfigError naming the key
CHECKS: list[tuple[str, Callable]] = []


def register_check(name: str):
    """Decorator: run ``fn(cfg)`` on every config after the core checks (one entry per name)."""
    def deco(fn):
        CHECKS[:] = [(n, f) for n, f in CHECKS if n != name]
        CHECKS.append((name, fn))
        return fn
    return deco


def _windows(key: str, windows) -> None:
    for i, w in enumerate(windows):
        if (not isinstance(w, list) or len(w) != 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w)
                or not w[0] < w[1]):
            raise ConfigError(f"{key}[{i}]: expected [t0, t1] with t0 < t1, got {w!r}")


def core_checks(cfg) -> None:
    d = cfg.disturbance
    _windows("disturbance.deterministic_windows", d.deterministic_windows)
    _windows("disturbance.stochastic_windows", d.stochastic_windows)
    if len(d.stochastic_delta) != len(d.stochastic_windows):
        raise ConfigError("disturbance.stochastic_delta: needs one [Du, Dv, Dr] per stochastic window "
                          f"({len(d.stochastic_windows)}), got {len(d.stochastic_delta)}")
    for i, dl in enumerate(d.stochastic_delta):
        if (not isinstance(dl, list) or len(dl) != 3
                or not all(isinstance(x, (int, float)) and x >= 0 for x in dl)):
            raise ConfigError(f"disturbance.stochastic_delta[{i}]: expected three numbers >= 0, got {dl!r}")
    m = cfg.plant.inertia_matrix
    if m:
        if (len(m) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in m)
                or not all(is_number(x) for r in m for x in r)):
            raise ConfigError(f"plant.inertia_matrix: expected a 3x3 list of lists of numbers, got {m!r}")
    allowed_d = {"d11", "d22", "d23", "d32", "d33"}
    for k, v in cfg.plant.damping_coefficients.items():
        if k not in allowed_d:
            raise ConfigError(f"unknown key 'plant.damping_coefficients.{k}'; allowed keys: "
                              + ", ".join(sorted(allowed_d)))
        if not isinstance(v, list) or len(v) != 3 or not all(is_number(x) for x in v):
            raise ConfigError(f"plant.damping_coefficients.{k}: expected three numbers, got {v!r}")
    ln = cfg.controller.learner
    for key in ("actor_hidden", "critic_hidden"):
        sizes = getattr(ln, key)
        if not sizes or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes):
            raise ConfigError(f"controller.learner.{key}: expected a non-empty list of positive integers, "
                              f"got {sizes!r}")
    if any((not isinstance(s, int)) or s < 0 for s in cfg.record.ships):
        raise ConfigError(f"record.ships: expected ship indices >= 0, got {cfg.record.ships!r}")
    if cfg.steps < 1:
        raise ConfigError("sim.duration: must be at least one control step (sim.dt)")


def check_config(cfg) -> None:
    """Every cross-field check: the core ones, then each registered one in registration order."""
    core_checks(cfg)
    for _, fn in CHECKS:
        fn(cfg)
