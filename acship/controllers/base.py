"""The controller interface (issue 2) and its registry."""

from __future__ import annotations

from dataclasses import dataclass

import torch

CONTROLLERS: dict[str, type] = {}


def register_controller(name: str):
    def deco(cls):
        CONTROLLERS[name] = cls
        cls.kind = name
        return cls
    return deco


@dataclass
class Observation:
    """What the controller sees at t_k.

    eta: (B, 3) measured or estimated position (D13); nu: (B, 3) or None,
    the true or estimated body velocity, used with velocity = 'measured'.
    ``velocity_estimated``: nu is an estimator's nu_hat, which the controller
    then uses in place of the backward difference (D30: eta_dot = R(psi_hat) nu_hat).
    """

    eta: torch.Tensor
    nu: torch.Tensor | None = None
    velocity_estimated: bool = False


@dataclass
class Reference:
    """The path at t_k: each (1, 3) or (B, 3)."""

    eta_d: torch.Tensor
    eta_d_dot: torch.Tensor
    eta_d_ddot: torch.Tensor


class Controller:
    """Base class: ``reset`` once per episode, then ``act`` once per control step."""

    kind = "base"

    #: name -> per-ship trailing shape of each recorded (T, B, *shape) array.
    record_fields: dict[str, tuple] = {}

    def reset(self, batch: int, dtype: torch.dtype, device, episode: int = 0) -> None:
        raise NotImplementedError

    def act(self, k: int, obs: Observation, ref: Reference) -> tuple[torch.Tensor, dict]:
        """Return (U_k: (B, 3), {field: (B, *shape)})."""
        raise NotImplementedError

    def metrics_extra(self) -> dict:
        """Extra per-ship scalars for metrics.json (e.g. learner statistics)."""
        return {}


def build_controller(cfg, plant_params=None, seed: int = 0) -> Controller:
    from ..config import ConfigError

    kind = cfg.controller.kind
    if kind not in CONTROLLERS:
        raise ConfigError(f"controller.kind: {kind!r} is not allowed; allowed values: "
                          + ", ".join(repr(k) for k in CONTROLLERS))
    return CONTROLLERS[kind].from_config(cfg, plant_params=plant_params, seed=seed)
