"""Guidance-navigation-control helpers shared by every vehicle, controller and observer.

One ``ssa`` (smallest signed angle, D15) and one R(psi) (Fossen 2011, NED,
SNAME notation) for the whole package, instead of a copy in each module.
All take a leading ship dimension: ``psi: (B,)``, ``x: (B, 3)``.
"""

from __future__ import annotations

import math

import torch


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    """Map to [-pi, pi) (D15; Fossen's ssa)."""
    return torch.remainder(x + math.pi, 2.0 * math.pi) - math.pi


ssa = wrap_angle


def rotation(psi: torch.Tensor) -> torch.Tensor:
    """R(psi): (B, 3, 3), body to inertial (Fossen 2011)."""
    c, s = torch.cos(psi), torch.sin(psi)
    z, o = torch.zeros_like(psi), torch.ones_like(psi)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(psi.shape + (3, 3))


def body_to_inertial(psi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """R(psi) x for x: (B, 3), without forming R."""
    c, s = torch.cos(psi), torch.sin(psi)
    return torch.stack([c * x[..., 0] - s * x[..., 1], s * x[..., 0] + c * x[..., 1], x[..., 2]], -1)


def inertial_to_body(psi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """R(psi)^T x for x: (B, 3)."""
    c, s = torch.cos(psi), torch.sin(psi)
    return torch.stack([c * x[..., 0] + s * x[..., 1], -s * x[..., 0] + c * x[..., 1], x[..., 2]], -1)
