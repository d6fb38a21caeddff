"""CyberShip II (paper eq. 1, D1-D3) as a registered vessel, in the vessel interface's body-frame force tau.

The model itself is :mod:`acship.plant.cybership2` (both presets, ``paper`` and ``skjetne2004``); this is
only its face as a vessel: eta, nu, tau: (B, 3), fully actuated (the paper's generalised force), integrated
by RK4 as the runner does (D6).  With a current, the relative-velocity form (Fossen 2021, Ch. 10, for an
irrotational current constant in NED) is used:

    M nu_dot_r + C(nu_r) nu_r + D(nu_r) nu_r = tau,   nu_dot = nu_c_dot + nu_dot_r;

without one (``nu_c = None``) it is eq. 1 with tau_env = 0 exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..cybership2 import ShipParams, coriolis_times, damping_times
from .base import Actuation, Vessel, param, register_vessel
from .kinematics import current_acceleration

PRESETS = ("paper", "skjetne2004")


@register_vessel("cybership2")
class CyberShip2Vessel(Vessel):
    """CyberShip II, 3 DOF; ``params``: inertia and damping presets (D1, D3) and an inertia scale."""

    dof = 3
    actuation = Actuation(("surge", "sway", "yaw"), ("generalised force (X, Y, N), applied as commanded",))
    integrator = "rk4"

    @dataclass(frozen=True)
    class Params:
        """CyberShip II's presets (the ``plant`` table's meaning, D1, D3)."""

        inertia: str = field(default="paper", metadata=dict(doc="inertia preset M (D1)", choices=PRESETS))
        damping: str = field(default="paper", metadata=dict(doc="damping preset D(nu) (D3)", choices=PRESETS))
        inertia_scale: float = param(1.0, "multiplies M (D1)", lo=0.0, lo_open=True)

    def __init__(self, params=None, dtype: torch.dtype = torch.float64, device="cpu"):
        super().__init__(params, dtype, device)
        p = self.params
        self.ship = ShipParams.build(p.inertia, p.damping, inertia_scale=p.inertia_scale, dtype=dtype,
                                     device=self.device)

    @property
    def mass_matrix(self) -> torch.Tensor:
        """M: (3, 3) of the preset."""
        return self.ship.M

    def derivative(self, eta, nu, tau, nu_c=None):
        """(eta_dot, nu_dot): (B, 3) each; ``tau``: (B, 3) body force; ``nu_c``: (B, 3) or None."""
        if nu_c is None:
            nu_r, acc = nu, 0.0
        else:
            nu_r = nu - torch.cat((nu_c[:, 0:2], torch.zeros_like(nu[:, 2:3])), -1)
            acc = current_acceleration(nu_c, nu[:, 2])
        rhs = tau - coriolis_times(self.ship.M, nu_r) - damping_times(self.ship.damping, nu_r)
        nu_dot = acc + rhs @ self.ship.Minv.T
        psi = eta[:, 2]
        c, s = torch.cos(psi), torch.sin(psi)
        eta_dot = torch.stack((c * nu[:, 0] - s * nu[:, 1], s * nu[:, 0] + c * nu[:, 1], nu[:, 2]), -1)
        return eta_dot, nu_dot
