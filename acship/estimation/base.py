"""The observer interface (an ``abc.ABC``), the truth observer, and the registries of
estimators and sensor models.

The runner calls, for k = 0..T, ``observe(k, eta, nu) -> (Observation, {field: (B, ...)})``
with the true state, and for k = 0..T-1 ``after_control(k, U)`` with the applied inertial
input U_k (D4).  ``record_fields`` names the (T+1, B, ...) arrays an observer records.

- ``estimator.kind`` picks a registered estimator (``none``: the controller sees the
  sensors' output, or the truth when ``sensors.enabled = false``; ``ekf``: D30);
- ``sensors.kind`` picks a registered sensor model (``gaussian``: D30).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ..config.fields import part_params
from ..control.base import Observation
from ..registry import Registry


class Observer(ABC):
    """What the controller sees of the ship."""

    #: name -> per-ship trailing shape of each recorded (T+1, B, *shape) array
    record_fields: dict = {}

    @abstractmethod
    def reset(self, eta0, nu0, episode: int = 0) -> None:
        """Start an episode at the true initial state."""

    @abstractmethod
    def observe(self, k: int, eta, nu):
        """(Observation, recorded fields) at step k from the true state."""

    def after_control(self, k: int, U) -> None:
        """U_k is known (an estimator predicts with it)."""


class TruthObserver(Observer):
    """The paper's assumption (Sect. 2.1): the controller sees the exact state."""

    record_fields: dict = {}

    def reset(self, eta0, nu0, episode=0):
        """Nothing to reset: the truth has no state."""
        pass

    def observe(self, k, eta, nu):
        """(Observation(eta, nu), {}): the true state."""
        return Observation(eta=eta, nu=nu), {}


class Estimator(ABC):
    """A registered estimator: builds the observer for a config from its sensors."""

    #: optional dataclass of the estimator's own settings, read from ``[estimator.params]``
    Params: type | None = None
    #: True for an estimator that runs on measurements (it needs sensors.enabled = true, D30)
    needs_measurements: bool = False

    @classmethod
    def settings(cls, cfg):
        """``cls.Params`` from ``[estimator.params]``, each key checked (None when it declares none)."""
        return part_params(cls, cfg.estimator.params, "estimator.params", "estimator")

    @classmethod
    @abstractmethod
    def build(cls, cfg, params, sensors, sigma) -> Observer:
        """The observer for ``cfg`` given the sensors and their stds ``sigma`` ((B, 3) or (3,))."""


class SensorModel(ABC):
    """A registered sensor model: ``build(cfg, sigma, device, streams)`` returns the sensors."""

    #: optional dataclass of the sensor model's own settings, read from ``[sensors.params]``
    Params: type | None = None

    @classmethod
    def settings(cls, cfg):
        """``cls.Params`` from ``[sensors.params]``, each key checked (None when it declares none)."""
        return part_params(cls, cfg.sensors.params, "sensors.params", "sensor")

    @classmethod
    @abstractmethod
    def build(cls, cfg, sigma, device, streams=None):
        """Sensors with ``measure(k, eta) -> (z, fresh)`` and ``reset(batch, episode)``."""


ESTIMATORS = Registry("estimator", "estimator.kind", Estimator)
SENSORS = Registry("sensor", "sensors.kind", SensorModel)
#: class decorator: an estimator available as ``estimator.kind = name`` (the registry's ``register``)
register_estimator = ESTIMATORS.register
#: class decorator: a sensor model available as ``sensors.kind = name`` (the registry's ``register``)
register_sensor = SENSORS.register
