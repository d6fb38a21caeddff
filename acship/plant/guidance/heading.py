"""``fixed-heading``: a constant desired heading, no path (PVS's Otter ``headingAutopilot`` set point).

    psi_d = heading_deg pi / 180   for every ship and step,

handed to the heading autopilot as it is (PVS's ``otter('headingAutopilot', psi_d, ...)``); the waypoints are
not used.  With the autopilot and a constant surge force it is PVS's Otter closed loop (tests/test_vessel_engine.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..vessels.base import param
from .base import GUIDANCE, GuidanceLaw, WaypointPath


@GUIDANCE.register("fixed-heading")
class FixedHeading(GuidanceLaw):
    """psi_d = heading_deg (rad), constant; the path is not followed (its errors are reported)."""

    @dataclass(frozen=True)
    class Params:
        """The set point."""

        heading_deg: float = param(0.0, "desired heading psi_d (deg, NED)")

    def reset(self, batch: int) -> None:
        """No state."""

    def heading(self, path: WaypointPath, xy: torch.Tensor, h: float):
        """(psi_d: (B,), the path's errors without switching legs)."""
        x_e, y_e, pi_p = path.errors(xy)
        psi_d = torch.full_like(x_e, self.params.heading_deg * math.pi / 180)
        return psi_d, {"x_e": x_e, "y_e": y_e, "pi_p": pi_p}
