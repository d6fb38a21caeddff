"""Line-of-sight path following over waypoints: LOS and integral LOS (Fossen 2021, Ch. 12).

Lookahead-based LOS (Fossen 2021, Ch. 12; proportional gain K_p = 1/Delta):

    psi_d = pi_p - atan(y_e / Delta).

Integral LOS of Borhaug, Pavlov and Pettersen (2008), as MSS's ``ILOSpsi.m`` writes it (Fossen 2021, Ch. 12):

    psi_d = pi_p - atan((y_e + kappa y_int) / Delta),
    y_int[k+1] = y_int[k] + h Delta y_e / (Delta^2 + (y_e + kappa y_int)^2),

which removes the steady cross-track offset that LOS keeps under a constant current (or a sideslip) by
converging kappa y_int to the crab term.  For a kinematic ship at speed U on a straight leg, LOS gives

    y_e' = U sin(psi_d - pi_p) = -U y_e / sqrt(Delta^2 + y_e^2),

whose closed-form solution tests/test_guidance.py checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..gnc import ssa
from ..vessels.base import param
from .base import GUIDANCE, GuidanceLaw, WaypointPath


@GUIDANCE.register("los")
class LOS(GuidanceLaw):
    """Proportional (lookahead-based) LOS: psi_d = pi_p - atan(y_e / Delta)."""

    @dataclass(frozen=True)
    class Params:
        """LOS parameters."""

        lookahead: float = param(10.0, "lookahead distance Delta (m); K_p = 1/Delta", lo=0.0, lo_open=True)

    def reset(self, batch: int) -> None:
        """LOS has no state."""

    def heading(self, path: WaypointPath, xy: torch.Tensor, h: float):
        """(psi_d: (B,) in [-pi, pi), errors); switches legs after computing them (MSS's order)."""
        x_e, y_e, pi_p = path.errors(xy)
        psi_d = ssa(pi_p - torch.atan(y_e / self.params.lookahead))
        path.advance(xy, x_e)
        return psi_d, {"x_e": x_e, "y_e": y_e, "pi_p": pi_p}


@GUIDANCE.register("ilos")
class ILOS(GuidanceLaw):
    """Integral LOS (Borhaug et al. 2008): psi_d = pi_p - atan((y_e + kappa y_int) / Delta)."""

    @dataclass(frozen=True)
    class Params:
        """ILOS parameters."""

        lookahead: float = param(10.0, "lookahead distance Delta (m)", lo=0.0, lo_open=True)
        kappa: float = param(0.1, "integral gain kappa (-): K_i = kappa K_p", lo=0.0)
        reset_on_switch: bool = param(False, "zero y_int when a ship switches to its next leg")

    def reset(self, batch: int) -> None:
        """y_int = 0 for every ship."""
        self.y_int = torch.zeros(batch, dtype=self.dtype, device=self.device)

    def heading(self, path: WaypointPath, xy: torch.Tensor, h: float):
        """(psi_d: (B,), errors with 'y_int'); y_int advanced by one Euler step of h."""
        D, kappa = self.params.lookahead, self.params.kappa
        x_e, y_e, pi_p = path.errors(xy)
        e = y_e + kappa * self.y_int
        psi_d = ssa(pi_p - torch.atan(e / D))
        info = {"x_e": x_e, "y_e": y_e, "pi_p": pi_p, "y_int": self.y_int}
        self.y_int = self.y_int + h * D * y_e / (D * D + e * e)
        before = path.index
        path.advance(xy, x_e)
        if self.params.reset_on_switch:
            self.y_int = torch.where(path.index != before, torch.zeros_like(self.y_int), self.y_int)
        return psi_d, info
