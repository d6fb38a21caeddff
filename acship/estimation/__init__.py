"""What the controller sees: the truth, noisy sensors, or a state estimator (D30, issue 5).

- sensors.py: position/heading measurements with seeded noise, lower rate, dropouts.
- model.py: the nominal CyberShip II discretised like the plant (D6), autograd Jacobians, Q (D8).
- ekf.py: the EKF, batched torch (default) and filterpy (reference) backends.
- observers.py: the observers the runner calls.
- validate.py: cross-field checks of [sensors] and [estimator].
"""

from __future__ import annotations

from ..runner import TruthObserver
from .validate import check_estimation_config


def build_observer(cfg, params):
    """The observer for a config: truth unless sensors or an estimator are on."""
    check_estimation_config(cfg)
    if cfg.estimator.kind == "none" and not cfg.sensors.enabled:
        return TruthObserver()
    from .observers import build_sensor_observer

    return build_sensor_observer(cfg, params)


__all__ = ["build_observer", "check_estimation_config"]
