"""Cross-field checks of the [sensors] and [estimator] sections.

The config loader checks each field on its own (types, ranges, list lengths).
These checks span fields, and repeat the per-field ones, so that a config
built or changed in code (not through the loader) gets the same clear error.
"""

from __future__ import annotations

import math

from ..config.checks import register_check
from ..errors import ConfigError
from ..plant.cybership2 import ShipParams
from .base import ESTIMATORS, SENSORS


def _numbers(path: str, values, length: int | None, allow_empty: bool = False) -> None:
    if not isinstance(values, (list, tuple)):
        raise ConfigError(f"{path}: expected a list of numbers, got {values!r}")
    if allow_empty and len(values) == 0:
        return
    if length is not None and len(values) != length:
        allowed = f"[] or {length} values" if allow_empty else f"{length} values"
        raise ConfigError(f"{path}: expected {allowed}, got {len(values)}: {list(values)!r}")
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{path}[{i}]: expected a finite number, got {v!r}")
        if v < 0:
            raise ConfigError(f"{path}[{i}]: a standard deviation must be >= 0, got {v!r}")


def _scalar(path: str, v, positive: bool = False) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{path}: expected a finite number, got {v!r}")
    if positive and v <= 0:
        raise ConfigError(f"{path}: must be > 0, got {v!r}")
    if v < 0:
        raise ConfigError(f"{path}: a standard deviation must be >= 0, got {v!r}")


def _check_model(cfg, pc=None, key: str = "estimator.model.") -> None:
    """estimator.model (or ``pc`` under ``key``): an inertia that D1/D2 allow (as plant is checked), named by
    its own key."""
    pc = cfg.estimator.model if pc is None else pc
    try:
        ShipParams.build(pc.inertia, pc.damping, pc.inertia_matrix or None, pc.inertia_scale,
                         pc.damping_coefficients)
    except ValueError as exc:
        raise ConfigError(str(exc).replace("plant.", key, 1)) from None


@register_check("estimation")
def check_estimation_config(cfg) -> None:
    """Raise ConfigError naming the field when [sensors] / [estimator] do not fit together."""
    s, e, c = cfg.sensors, cfg.estimator, cfg.controller
    estimator = ESTIMATORS.get(e.kind)  # a ConfigError naming estimator.kind and the registered estimators
    sensor = SENSORS.get(s.kind)
    if e.backend not in ("torch", "filterpy"):
        raise ConfigError(f"estimator.backend: {e.backend!r} is not allowed; allowed values: 'torch', 'filterpy'")
    if e.init not in ("measurement", "truth"):
        raise ConfigError(f"estimator.init: {e.init!r} is not allowed; allowed values: 'measurement', 'truth'")
    _scalar("sensors.sigma_p", s.sigma_p)
    _scalar("sensors.sigma_psi_deg", s.sigma_psi_deg)
    if isinstance(s.rate_divisor, bool) or not isinstance(s.rate_divisor, int) or s.rate_divisor < 1:
        raise ConfigError(f"sensors.rate_divisor: expected an integer >= 1, got {s.rate_divisor!r}")
    if not isinstance(s.dropout, (int, float)) or not 0.0 <= s.dropout < 1.0:
        raise ConfigError(f"sensors.dropout: {s.dropout!r} is out of range; allowed [0, 1) "
                          "(1 would lose every measurement after t = 0)")
    _numbers("estimator.process_noise", e.process_noise, 3)
    _numbers("estimator.measurement_noise", e.measurement_noise, 3, allow_empty=True)
    _scalar("estimator.position_process_noise", e.position_process_noise)
    _scalar("estimator.bias_noise", e.bias_noise)
    for key in ("p0_position", "p0_heading_deg", "p0_velocity", "bias_p0", "measurement_floor"):
        _scalar(f"estimator.{key}", getattr(e, key), positive=True)

    _check_model(cfg)
    # each part's own settings, [estimator.params] / [sensors.params] included, through its Params spec
    settings = estimator.settings(cfg)
    sensor.settings(cfg)
    if getattr(settings, "model", None) is not None and settings.model != e.model:
        _check_model(cfg, settings.model, "estimator.params.model.")
    if estimator.needs_measurements and not s.enabled:
        raise ConfigError(f"estimator.kind = {e.kind!r} needs sensors.enabled = true (the filter runs on the "
                          "noisy measurements of D30); set sensors.enabled = true or estimator.kind = 'none'")
    if s.enabled and e.kind == "none" and c.velocity == "measured":
        raise ConfigError("controller.velocity = 'measured' needs a velocity: the sensors measure eta only "
                          "(D13, D30); set estimator.kind = 'ekf' (the controller then uses nu_hat) or "
                          "controller.velocity = 'difference'")
