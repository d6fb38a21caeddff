"""What the controller sees: the truth, noisy sensors, or a state estimator (D30).

- base.py: the Observer ABC, the truth observer, the estimator and sensor registries;
- sensors.py: position/heading measurements with seeded noise, lower rate, dropouts;
- model.py: the nominal CyberShip II discretised like the plant (D6), autograd Jacobians, Q (D8);
- ekf.py: the EKF, batched torch (default) and filterpy (reference) backends;
- observers.py: the registered sensor models and estimators, and the observers they build;
- validate.py: cross-field checks of [sensors] and [estimator] (registered with the config).
"""

from __future__ import annotations

from .base import ESTIMATORS, SENSORS, Estimator, Observer, SensorModel, TruthObserver
from .observers import build_sensor_observer
from .validate import check_estimation_config


def build_observer(cfg, params):
    """The observer for a config: truth unless sensors or an estimator are on."""
    check_estimation_config(cfg)
    if cfg.estimator.kind == "none" and not cfg.sensors.enabled:
        return TruthObserver()
    return build_sensor_observer(cfg, params)


__all__ = ["ESTIMATORS", "Estimator", "Observer", "SENSORS", "SensorModel", "TruthObserver", "build_observer",
           "build_sensor_observer", "check_estimation_config"]
