"""An offshore supply vessel (L = 76.2 m, 6000 t): a linear 3-DOF DP model, six thrusters, fully actuated.

The model of Fossen, Sagatun and Sorensen (1996), in the bis system (Fossen 2021, App. D), as PVS's
``vehicles/supply.py`` (commit c717e073d7a839dcb5956cf20c595132f1fa249a) writes it:

    M nu_dot = tau - D (nu - nu_c),   M = m T^-1 M'' T^-1,   D = m sqrt(g/L) T^-1 D'' T^-1,   T^-1 = diag(1, 1, L),

eta_dot = R(psi) nu.  The current enters the damping only (no current acceleration term, as in PVS); the model
is meant for station keeping and low speed (U < 3 m/s, MSS ``supply.m``).  Actuators: two bow and two stern
tunnel thrusters and two main propellers, tau = B (|n| n), B = T_config K (Fossen 2021, Ch. 11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .base import Actuation, ActuatorModel, Vessel, param, register_vessel

MBIS = ((1.1274, 0.0, 0.0), (0.0, 1.8902, -0.0744), (0.0, -0.0744, 0.1278))
DBIS = ((0.0358, 0.0, 0.0), (0.0, 0.1183, -0.0124), (0.0, -0.0041, 0.0308))


@register_vessel("supply")
class Supply(Vessel):
    """The supply vessel; eta, nu, tau: (B, 3).  Its six thrusters are :attr:`actuators`."""

    dof = 3
    actuation = Actuation(("surge", "sway", "yaw"),
                          ("bow tunnel thrusters 1, 2 (sway, yaw)", "stern tunnel thrusters 3, 4 (sway, yaw)",
                           "main propellers 5 (right), 6 (left) (surge, yaw)"),
                          tuple(f"n{i}: shaft speed (RPM)" for i in range(1, 7)))
    integrator = "euler-pvs"

    @dataclass(frozen=True)
    class Params:
        """The supply vessel's parameters (defaults: PVS ``supply.py``)."""

        mass: float = param(6000.0e3, "mass m (kg)", lo=0.0, lo_open=True)
        length: float = param(76.2, "length L (m), the bis system's length scale", lo=0.0, lo_open=True)
        g: float = param(9.81, "acceleration of gravity (m/s^2)", lo=0.0, lo_open=True)
        thrust_coefficients: tuple = param((3.2, 3.2, 3.2, 3.2, 31.2, 31.2),
                                           "K_i: thrust = K_i |n_i| n_i (N/RPM^2)", lo=0.0, lo_open=True)
        lever_arms: tuple = param((30.0, 22.0, -22.0, -30.0, -8.0, 8.0),
                                  "yaw lever arm of each thruster in the configuration matrix (m)")
        n_max: tuple = param((250.0, 250.0, 250.0, 250.0, 160.0, 160.0), "shaft-speed limits +-n_max (RPM)",
                             lo=0.0, lo_open=True)
        T_n: float = param(1.0, "shaft-speed time constant (s)", lo=0.0, lo_open=True)

    def __init__(self, params=None, dtype: torch.dtype = torch.float64, device="cpu"):
        super().__init__(params, dtype, device)
        p = self.params
        Tinv = torch.diag(torch.tensor([1.0, 1.0, p.length], dtype=torch.float64))
        M = p.mass * Tinv @ torch.tensor(MBIS, dtype=torch.float64) @ Tinv
        D = p.mass * math.sqrt(p.g / p.length) * Tinv @ torch.tensor(DBIS, dtype=torch.float64) @ Tinv
        kw = dict(dtype=dtype, device=self.device)
        self._M, self.Minv, self.D = M.to(**kw), torch.linalg.inv(M).to(**kw), D.to(**kw)
        self._act = SupplyThrusters(p, dtype, self.device)

    @property
    def mass_matrix(self) -> torch.Tensor:
        """M: (3, 3)."""
        return self._M

    @property
    def actuators(self) -> "SupplyThrusters":
        """The six thrusters."""
        return self._act

    def derivative(self, eta, nu, tau, nu_c=None):
        """(eta_dot, nu_dot): (B, 3) each; ``nu_c``: (B, 3) body current (u_c, v_c, 0) or None."""
        nu_r = nu if nu_c is None else nu - torch.cat((nu_c[:, 0:2], torch.zeros_like(nu[:, 2:3])), -1)
        nu_dot = (tau - nu_r @ self.D.T) @ self.Minv.T
        psi = eta[:, 2]
        c, s = torch.cos(psi), torch.sin(psi)
        u, v = nu[:, 0], nu[:, 1]
        return torch.stack((c * u - s * v, s * u + c * v, nu[:, 2]), -1), nu_dot


class SupplyThrusters(ActuatorModel):
    """Six thrusters, u = n (RPM): tau = B (|n| n), B = T_config diag(K), n_i in [-n_max_i, n_max_i]."""

    names = ("n1", "n2", "n3", "n4", "n5", "n6")

    def __init__(self, p, dtype=torch.float64, device="cpu"):
        T = torch.tensor([[0, 0, 0, 0, 1, 1], [1, 1, 1, 1, 0, 0], list(p.lever_arms)], dtype=torch.float64)
        B = T @ torch.diag(torch.tensor(p.thrust_coefficients, dtype=torch.float64))
        kw = dict(dtype=dtype, device=device)
        self.B = B.to(**kw)
        self.B_pinv = (B.T @ torch.linalg.inv(B @ B.T)).to(**kw)   # B^T (B B^T)^-1, as PVS's controlAllocation
        self.n_max = torch.tensor(p.n_max, **kw)
        self.T_n = p.T_n

    def saturate(self, u):
        """(B, 6) clipped to +-n_max."""
        return torch.maximum(torch.minimum(u, self.n_max), -self.n_max)

    def force(self, u):
        """(X, Y, N): (B, 3)."""
        n = self.saturate(u)
        return (n.abs() * n) @ self.B.T

    def rate(self, u, u_cmd):
        """n_dot = (n_cmd - sat(n)) / T_n: (B, 6)."""
        return (u_cmd - self.saturate(u)) / self.T_n

    def allocate(self, tau3):
        """n: (B, 6) from the least-squares (pseudo-inverse) |n| n = B^T (B B^T)^-1 tau (unsaturated)."""
        a = tau3 @ self.B_pinv.T
        return torch.sign(a) * a.abs().sqrt()
