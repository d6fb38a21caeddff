"""How the disturbance Gamma enters the plant (D5): one registered class per reading.

Each frame gives the body-frame generalised force tau = R(psi)^T U + tau_env
for the inertial-frame input U (D4) and the held Gamma, in two forms: the
hot path's (``tau``, with cos/sin of psi already computed, few tensor ops)
and the reference form written as the decision reads (``env_force``, for tests).
A new reading is one class registered in :data:`FRAMES`; its settings, if any, are its ``Params``
dataclass, read from ``disturbance.frame_params`` by the one parser
(:func:`acship.config.fields.part_params`).  :func:`build_frame` is the one place a frame is made.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from ..config.checks import register_check
from ..config.fields import part_params
from ..registry import Registry
from .gnc import inertial_to_body


def rotate_to_body(c: torch.Tensor, s: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """R(psi)^T X for X: (..., B, 3), with c = cos psi, s = sin psi: (B, 1)."""
    x0, x1 = X[..., 0:1], X[..., 1:2]
    return torch.cat((c * x0 + s * x1, c * x1 - s * x0, X[..., 2:3]), -1)


class DisturbanceFrame(ABC):
    """Base class of the D5 readings.  ``Params``: the frame's settings (a dataclass of
    :func:`acship.config.fields.opt` fields, empty for the built-in readings); ``params``: the parsed
    ``disturbance.frame_params`` of the run (set by :func:`build_frame`)."""

    @dataclass(frozen=True)
    class Params:
        """The built-in readings take no settings (``disturbance.frame_params`` stays empty)."""

    params = None

    @abstractmethod
    def tau(self, c, s, U, gamma, M_T) -> torch.Tensor:
        """tau: (B, 3) = R^T U + tau_env (hot path)."""

    @abstractmethod
    def env_force(self, M, psi, gamma) -> torch.Tensor:
        """tau_env: (B, 3), as D5 writes it."""


FRAMES = Registry("disturbance_frame", "disturbance.frame", DisturbanceFrame, params="disturbance.frame_params",
                  what="disturbance frame")
#: class decorator: a D5 reading available as ``disturbance.frame = name`` (the registry's ``register``)
register_frame = FRAMES.register


def build_frame(spec="paper-eq1", params=None) -> DisturbanceFrame:
    """The D5 frame of a run: ``spec`` is the ``[disturbance]`` section (its ``frame`` and ``frame_params``),
    a registered name (with ``params``, a ``frame_params`` table or None) or a built frame (returned as it is).

    An unregistered name or a ``frame_params`` key the frame does not declare is a one-line
    :class:`~acship.errors.ConfigError` naming the key."""
    if isinstance(spec, DisturbanceFrame):
        return spec
    if not isinstance(spec, str):
        spec, params = spec.frame, getattr(spec, "frame_params", None)
    cls = FRAMES.get(spec)
    frame = cls()
    frame.params = part_params(cls, params, FRAMES.params_key, FRAMES.what)
    return frame


@register_check("disturbance_frame")
def _check_frame(cfg) -> None:
    """``disturbance.frame`` registered and ``disturbance.frame_params`` its Params, at load."""
    build_frame(cfg.disturbance)


@register_frame("paper-eq1")
class PaperEq1(DisturbanceFrame):
    """tau_env = M R(psi)^T Gamma: eq. 1 read literally, Gamma an inertial acceleration."""

    def tau(self, c, s, U, gamma, M_T):
        """tau: (B, 3) = R^T U + M R^T Gamma (hot path)."""
        rot = rotate_to_body(c, s, torch.stack((U, gamma)))  # both rotated in one op
        return rot[0] + rot[1] @ M_T

    def env_force(self, M, psi, gamma):
        """tau_env: (B, 3) = M R(psi)^T Gamma (eq. 1)."""
        return inertial_to_body(psi, gamma) @ M.T


@register_frame("inertial-force")
class InertialForce(DisturbanceFrame):
    """tau_env = R(psi)^T Gamma, so that eq. 2 holds as printed."""

    def tau(self, c, s, U, gamma, M_T):
        """tau: (B, 3) = R^T (U + Gamma) (hot path)."""
        return rotate_to_body(c, s, U + gamma)

    def env_force(self, M, psi, gamma):
        """tau_env: (B, 3) = R(psi)^T Gamma."""
        return inertial_to_body(psi, gamma)


@register_frame("body-force")
class BodyForce(DisturbanceFrame):
    """tau_env = Gamma, a body-frame force."""

    def tau(self, c, s, U, gamma, M_T):
        """tau: (B, 3) = R^T U + Gamma (hot path)."""
        return rotate_to_body(c, s, U) + gamma

    def env_force(self, M, psi, gamma):
        """tau_env: (B, 3) = Gamma."""
        return gamma
