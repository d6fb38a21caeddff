"""Observers the runner calls: raw noisy sensors, or sensors plus an EKF (D30).

The runner's observer interface (acship.runner): ``record_fields``, ``reset(eta0, nu0, episode)``,
``observe(k, eta, nu) -> (Observation, {field: (B, ...)})`` for k = 0..T with the true state, and
``after_control(k, U)`` for k = 0..T-1 with the applied inertial input U_k (D4).

- :class:`SensorObserver`: the controller sees the measurement z_k (D30 "without the
  estimator, the controller sees the noisy measurement directly"), with the heading
  unwrapped again so that the controller's finite differences use a continuous psi (D15).
- :class:`EKFObserver`: the controller sees eta_hat and nu_hat (D30, D13 'measured':
  the TDC then uses eta_dot = R(psi_hat) nu_hat).

Recorded (T+1, B, ...) arrays: ``z`` (the sensor output, heading wrapped when
sensors.heading_wrap), ``z_fresh`` (1 where a new sample arrived), and with the EKF
``eta_hat``, ``nu_hat`` and the posterior covariance diagonals ``P_eta``, ``P_nu``
(plus ``b_hat``, ``P_b`` with the bias augmented).
"""

from __future__ import annotations

import math

import torch

from ..config.fields import params_class, section_params
from ..config.load import is_validated
from ..config.schema import EstimatorConfig, SensorConfig
from ..control.base import Observation
from ..plant.cybership2 import ShipParams
from ..plant.gnc import wrap_angle
from .base import ESTIMATORS, SENSORS, Estimator, Observer, SensorModel, register_estimator, register_sensor
from .ekf import BACKENDS
from .model import DiscreteShipModel
from .sensors import Sensors, delay_steps, sensor_sigma
from .validate import check_estimation_config


class SensorObserver(Observer):
    """Raw sensors: Observation(eta = z_k with psi unwrapped, nu = None)."""

    record_fields = {"z": (3,), "z_fresh": ()}

    def __init__(self, sensors: Sensors):
        self.sensors = sensors

    def reset(self, eta0, nu0, episode=0):
        """Start an episode at the true eta0: (B, 3): the sensors reset, the heading unwrapping unset."""
        self.dtype = eta0.dtype
        self.sensors.reset(eta0.shape[0], episode)
        self.psi = None

    def _measure(self, k, eta):
        z, fresh = self.sensors.measure(k, eta)
        return z, fresh, {"z": z, "z_fresh": fresh.to(torch.float64)}

    def observe(self, k, eta, nu):
        """(Observation(eta = z with psi unwrapped), recorded fields) at step k."""
        z, fresh, fields = self._measure(k, eta)
        zpsi = z[:, 2:3]
        self.psi = zpsi if self.psi is None else self.psi + wrap_angle(zpsi - self.psi)
        seen = torch.cat([z[:, 0:2], self.psi], -1).to(self.dtype)
        return Observation(eta=seen, nu=None), fields

    def after_control(self, k, U):
        """Nothing: raw sensors do not use the input."""
        pass


class EKFObserver(SensorObserver):
    """Sensors plus an EKF: Observation(eta = eta_hat, nu = nu_hat, velocity_estimated = True)."""

    def __init__(self, sensors: Sensors, model: DiscreteShipModel, backend: str, meas_std,
                 est_cfg):
        super().__init__(sensors)
        self.model, self.backend, self.meas_std, self.ec = model, backend, meas_std, est_cfg
        self.record_fields = {**SensorObserver.record_fields, "eta_hat": (3,), "nu_hat": (3,),
                              "P_eta": (3,), "P_nu": (3,)}
        if model.bias:
            self.record_fields.update({"b_hat": (3,), "P_b": (3,)})

    def reset(self, eta0, nu0, episode=0):
        """Start an episode: the sensors and a new filter with R, Q from the EKF's settings."""
        super().reset(eta0, nu0, episode)
        B, dev = eta0.shape[0], eta0.device
        ec = self.ec
        R = (self.meas_std.to(dev).expand(B, 3).clamp_min(ec.measurement_floor)) ** 2
        qw, add = self.model.noise_diag(ec.process_noise, ec.position_process_noise, ec.bias_noise, dev)
        self.filter = BACKENDS[self.backend](self.model, R, qw, add)
        self.R = R
        self.eta0, self.nu0 = eta0.to(torch.float64), nu0.to(torch.float64)

    def _start(self, z):
        """x_hat(0), P(0) (EstimatorConfig.init)."""
        ec, B, n = self.ec, z.shape[0], self.model.n
        if ec.init == "measurement":
            eta_hat, var_eta = z, self.R
        else:
            eta_hat = self.eta0
            var_eta = torch.tensor([ec.p0_position, ec.p0_position, math.radians(ec.p0_heading_deg)],
                                   dtype=torch.float64, device=z.device).expand(B, 3) ** 2
        parts = [eta_hat, self.nu0]
        var = [var_eta, torch.full((B, 3), ec.p0_velocity ** 2, dtype=torch.float64, device=z.device)]
        if self.model.bias:
            parts.append(torch.zeros(B, 3, dtype=torch.float64, device=z.device))
            var.append(torch.full((B, 3), ec.bias_p0 ** 2, dtype=torch.float64, device=z.device))
        x0, P0 = torch.cat(parts, -1), torch.diag_embed(torch.cat(var, -1))
        assert x0.shape == (B, n)
        self.filter.reset(x0, P0)

    def observe(self, k, eta, nu):
        """(Observation(eta_hat, nu_hat), recorded fields) at step k, after the measurement update."""
        z, fresh, fields = self._measure(k, eta)
        if k == 0:
            self._start(z)
            if self.ec.init == "truth":
                self.filter.update(z, fresh)
        else:
            self.filter.update(z, fresh)
        x, P = self.filter.x, self.filter.P
        Pd = torch.diagonal(P, dim1=-2, dim2=-1)
        fields.update({"eta_hat": x[:, 0:3], "nu_hat": x[:, 3:6], "P_eta": Pd[:, 0:3], "P_nu": Pd[:, 3:6]})
        if self.model.bias:
            fields.update({"b_hat": x[:, 6:9], "P_b": Pd[:, 6:9]})
        obs = Observation(eta=x[:, 0:3].to(self.dtype), nu=x[:, 3:6].to(self.dtype), velocity_estimated=True)
        return obs, fields

    def after_control(self, k, U):
        """The filter's prediction with the applied U_k: (B, 3)."""
        self.filter.predict(U)


def build_sensor_observer(cfg, params, noise_scale=None, noise_streams=None):
    """The observer for ``cfg.sensors`` / ``cfg.estimator`` (after :func:`check_estimation_config`).

    ``noise_scale`` (optional, (B,)): multiplies the sensor stds ship by ship, so
    that one batch holds several noise levels (the robustness study); the
    filter's R follows the scaled stds unless estimator.measurement_noise is set.
    ``noise_streams`` (optional, (B,)): the ship whose sensor and dropout
    streams each ship draws (default its own), for common random numbers.
    """
    if not is_validated(cfg):   # a config built or changed in code gets the loader's messages
        check_estimation_config(cfg)
    dev = params.M.device
    sigma = sensor_sigma(cfg.sensors, noise_scale, cfg.batch, dev)
    sensors = SENSORS.get(cfg.sensors.kind).build(cfg, sigma, dev, noise_streams)
    return ESTIMATORS.get(cfg.estimator.kind).build(cfg, params, sensors, sigma)


@register_sensor("gaussian")
class GaussianSensors(SensorModel):
    """D30: x, y with N(0, sigma_p^2), psi with N(0, sigma_psi^2), at the sensors' rate, with dropouts."""

    #: its settings, declared once as the keys of [sensors] and read like a plugin's (here or in [sensors.params])
    Params = params_class("GaussianSensorParams", SensorConfig, ("rate_divisor", "delay", "dropout", "heading_wrap"))

    @classmethod
    def settings(cls, cfg):
        """``Params`` from the [sensors] keys, each overridden by [sensors.params] (one key in one place)."""
        return section_params(cls.Params, cfg.sensors, "sensors", f"sensor {cls.kind!r}")

    @classmethod
    def build(cls, cfg, sigma, device, streams=None):
        """The sensors of ``cfg`` with stds ``sigma`` and the model's settings."""
        s = cls.settings(cfg)
        return Sensors(sigma, cfg.steps, s.rate_divisor, s.dropout, s.heading_wrap, cfg.seed, device, streams,
                       delay_steps(s.delay, cfg.sim.dt))


@register_estimator("none")
class NoEstimator(Estimator):
    """The controller sees the sensors' output directly (D30, "without the estimator")."""

    @classmethod
    def build(cls, cfg, params, sensors, sigma):
        """The raw-sensor observer."""
        return SensorObserver(sensors)


#: the [estimator] keys that are the EKF's own settings
EKF_KEYS = ("backend", "process_noise", "position_process_noise", "bias", "bias_noise", "bias_p0", "init",
            "p0_position", "p0_heading_deg", "p0_velocity", "measurement_noise", "measurement_floor", "model")


@register_estimator("ekf")
class EKFEstimator(Estimator):
    """The EKF of D30 over [eta, nu] (optionally with a disturbance bias) on its own model of the
    ship, ``[estimator.model]`` (default the nominal paper preset), not the true plant's ``params``:
    a model-mismatch study changes the true ship and leaves the filter's belief alone."""

    #: its settings, declared once as the keys of [estimator] and read like a plugin's (here or in
    #: [estimator.params])
    Params = params_class("EKFParams", EstimatorConfig, EKF_KEYS)
    needs_measurements = True

    @classmethod
    def settings(cls, cfg):
        """``Params`` from the [estimator] keys, each overridden by [estimator.params] (one key in one place)."""
        return section_params(cls.Params, cfg.estimator, "estimator", f"estimator {cls.kind!r}")

    @classmethod
    def build(cls, cfg, params, sensors, sigma):
        """The EKF observer of ``cfg``: its settings, its own ship model and the measurement stds."""
        ec = cls.settings(cfg)
        dev = params.M.device
        if ec.measurement_noise:
            mx, my, mpsi = ec.measurement_noise
            meas = torch.tensor([mx, my, math.radians(mpsi)], dtype=torch.float64, device=dev)
        else:
            meas = sigma
        believed = ShipParams.from_config(ec.model, torch.float64, dev)
        model = DiscreteShipModel(believed, cfg.disturbance, cfg.sim.dt, cfg.sim.substeps, ec.bias)
        return EKFObserver(sensors, model, ec.backend, meas, ec)
