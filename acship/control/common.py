"""Pieces the model-based and observer-based controllers share (PID, backstepping, ADRC, MPC).

- :class:`VelocitySource`: eta_dot as D13 reads it (backward difference of eta, or R(psi) nu),
  with the start-up rule of D14 (no past sample: eta_dot(0) = 0);
- :func:`check_gains`: a ``[controller.params]`` gain vector checked against its range, with the
  config loader's kind of one-line error naming ``controller.params.<key>``;
- :func:`nominal_model`: the controller's nominal M and damping table from the plant's own
  (D1, D3), scaled by the controller's model-error factors.
"""

from __future__ import annotations

import dataclasses

import torch

from ..errors import ConfigError
from ..plant.gnc import body_to_inertial


def check_gains(params, lo: float = 0.0, strict: bool = True, names: tuple = ()) -> None:
    """Each named field of ``params`` (a number or a 3-vector) above ``lo`` (``strict``) or at least
    ``lo``; else a :class:`ConfigError` naming ``controller.params.<key>`` and what is allowed."""
    for name in names:
        v = getattr(params, name)
        vals = list(v) if isinstance(v, (list, tuple)) else [v]
        bad = [x for x in vals if (x <= lo if strict else x < lo)]
        if bad:
            allowed = f"> {lo:g}" if strict else f">= {lo:g}"
            raise ConfigError(f"controller.params.{name}: {v!r} is out of range; allowed: every value {allowed}")


def params_dict(params) -> dict:
    """A parsed ``Params`` as a plain dict (for a controller's metadata and tests)."""
    return dataclasses.asdict(params)


class VelocitySource:
    """eta_dot: (B, 3) per D13 (``difference``: (eta(t) - eta(t-h)) / h; ``measured``: R(psi) nu, or an
    estimator's nu_hat, D30) with D14's start-up (eta(-h) = eta(0), so eta_dot(0) = 0 by difference)."""

    def __init__(self, h: float, velocity: str = "difference"):
        if velocity not in ("difference", "measured"):
            raise ValueError(f"controller.velocity: {velocity!r}; allowed: 'difference', 'measured'")
        self.h, self.velocity = h, velocity
        self.eta_prev = None

    def reset(self) -> None:
        """Forget the past sample (a new episode)."""
        self.eta_prev = None

    def __call__(self, obs) -> torch.Tensor:
        """eta_dot at this step from ``obs`` (an :class:`~acship.control.base.Observation`); advances the history."""
        eta = obs.eta
        if self.velocity == "measured" or obs.velocity_estimated:
            if obs.nu is None:
                raise ValueError("controller.velocity = 'measured' needs a velocity measurement or estimate")
            eta_dot = body_to_inertial(eta[..., 2], obs.nu)
        elif self.eta_prev is None:
            eta_dot = torch.zeros_like(eta)
        else:
            eta_dot = (eta - self.eta_prev) / self.h
        self.eta_prev = eta
        return eta_dot


def nominal_model(plant_params, inertia_scale: float = 1.0, damping_scale: float = 1.0):
    """(M, damping): the plant's M (3, 3) and damping table (5, 3) (D1, D3) times the controller's
    model factors, as float64 CPU tensors (the controller moves them to the run's device and dtype)."""
    if plant_params is None:
        from ..plant.cybership2 import ShipParams

        plant_params = ShipParams.build()
    M = plant_params.M.detach().to("cpu", torch.float64) * inertia_scale
    D = plant_params.damping.detach().to("cpu", torch.float64) * damping_scale
    return M, D
