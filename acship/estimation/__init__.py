"""What the controller sees: the truth, noisy sensors, or a state estimator (D30, issue 5)."""

from __future__ import annotations

from ..runner import TruthObserver


def build_observer(cfg, params):
    """The observer for a config: truth unless sensors or an estimator are on."""
    if cfg.estimator.kind == "none" and not cfg.sensors.enabled:
        return TruthObserver()
    from .observers import build_sensor_observer

    return build_sensor_observer(cfg, params)
