"""The actuator layer between controller and plant: an ``abc.ABC`` and its registry.

Each control step the engine hands the actuator the controller's demand as a body-frame
generalised force, ``tau_demand = R(psi)^T U`` (D4), and the body velocity ``nu``; the actuator
returns the force it actually delivers over the step, ``tau_applied`` (B, 3), and per-ship
``info`` tensors::

    actuator.reset(B, dtype, device)                      # once per episode
    tau_applied, info = actuator.apply(k, tau_demand, nu, h)
    # info["saturated"]: (B,) bool, the demand was not delivered (|tau_applied - tau_demand| > tol)
    # info[name] for name in actuator.record_fields: (B, *shape) commands (shaft speeds, angles)

The engine integrates the plant with ``tau_applied`` held over the step (D6), rotates it back to
the inertial frame for the controller (``U_applied = R(psi) tau_applied``, what D16's ``applied``
TDE recursion uses) and hands the controller ``saturated`` (for anti-windup).  The recorder stores
``tau_demand``, ``tau_applied`` and each ``record_fields`` entry as (T, B, ...) arrays.

A model is one file: a subclass registered in :data:`ACTUATORS` with a frozen ``Params``
dataclass (config ``actuators.kind`` and ``actuators.params``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch

from ...registry import Registry
from .params import parse_part_params


class Actuator(ABC):
    """Base class: ``reset`` once per episode, then ``apply`` once per control step."""

    kind = "base"

    #: optional frozen dataclass of the model's parameters (``[actuators.params]``)
    Params: type | None = None

    #: name -> per-ship trailing shape of each recorded (T, B, *shape) command array
    record_fields: dict[str, tuple] = {}

    def __init__(self, params=None):
        self.params = self.parse(params)

    @classmethod
    def parse(cls, data, key: str = "actuators.params"):
        """``data`` (a dict, or an instance of ``Params``) as ``cls.Params``, checked key by key."""
        return parse_part_params(cls, data, key, "actuator")

    @abstractmethod
    def reset(self, batch: int, dtype: torch.dtype, device) -> None:
        """Start an episode of ``batch`` ships: actuator states at rest (zero force, zero commands)."""

    @abstractmethod
    def apply(self, k: int, tau_demand: torch.Tensor, nu: torch.Tensor, h: float):
        """(tau_applied: (B, 3), info) for step k of length h; tau_demand, nu: (B, 3), body frame."""

    def reset_ships(self, mask: torch.Tensor, batch: int, dtype: torch.dtype, device) -> None:
        """Put the ships in ``mask`` ((B,) bool) at rest, the others as they are (ships each in their own
        episode, the Gymnasium batch): the state of a fresh :meth:`reset` where ``mask``, else the old.
        Every per-ship tensor attribute (leading dimension B) is taken from the fresh reset where ``mask``;
        the parameters a reset makes are the same for every ship, so taking them anew changes nothing."""
        old = {n: v for n, v in vars(self).items() if isinstance(v, torch.Tensor)}
        self.reset(batch, dtype, device)
        for n, v in old.items():
            new = getattr(self, n)
            if isinstance(new, torch.Tensor) and new.shape == v.shape and v.dim() >= 1 and v.shape[0] == batch:
                m = mask.view(-1, *([1] * (v.dim() - 1)))
                setattr(self, n, torch.where(m, new, v))


ACTUATORS = Registry("actuator", "actuators.kind", Actuator)


def build_actuator(kind: str, params: dict | None = None) -> Actuator:
    """The registered actuator ``kind`` with its ``params`` (a ConfigError names a bad key)."""
    return ACTUATORS.get(kind)(params)


def demand_met(tau_demand: torch.Tensor, tau_applied: torch.Tensor, rtol: float, atol: float) -> torch.Tensor:
    """(B,) bool: |tau_applied - tau_demand| <= atol + rtol |tau_demand| on every axis."""
    return ((tau_applied - tau_demand).abs() <= atol + rtol * tau_demand.abs()).all(-1)
