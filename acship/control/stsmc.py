"""Super-twisting sliding-mode control with time-delay estimation (ST-SMC + TDE).

The formulation of H. N. Esfahani, R. Szlapczynski, H. Ghaemi, "High performance super-twisting
sliding mode control for a maritime autonomous surface ship (MASS) using ADP-based adaptive gains
and time delay estimation", Ocean Engineering 191 (2019) 106526 (the AC-TDC paper's ref. [8] and
its stated next step), with constant gains (no ADP adaptation), which is the TDE + super-twisting
law of Y. Kali, M. Saad, K. Benjelloun, C. Khairallah, "Super-twisting algorithm with time delay
estimation for uncertain robot manipulators", Nonlinear Dynamics 93 (2018) 557-569, written in
this project's signs (e = eta_d - eta, D15):

    s = e_dot + Lambda e                                                   (sliding variable)
    H_hat(t) = u(t-h) - Mbar eta_ddot(t-h)                                 (TDE, eq. 16-18)
    u = H_hat + Mbar (eta_d_ddot + Lambda e_dot + k1 |s|^(1/2) sgn(s) + z)
    z_dot = k2 sgn(s)                                                      (super-twisting, Levant 1993)

With the TDE error eps = Mbar^-1 (H - H_hat), the closed loop is the perturbed super-twisting
algorithm s_dot = -k1 |s|^(1/2) sgn(s) - z + eps, z_dot = k2 sgn(s) (per axis; stable for
k1, k2 > 0 without perturbation and, for |eps_dot| <= L, for the gains of J. A. Moreno and
M. Osorio, "Strict Lyapunov functions for the super-twisting algorithm", IEEE TAC 57(4), 2012).

The TDE part is :class:`~acship.control.tdc.TDCController` itself (eq. 17 with Kp = 0 and
Kd = Lambda is exactly H_hat + Mbar (eta_d_ddot + Lambda e_dot)), so D13 (``controller.velocity``),
D14 (start-up) and ``controller.mbar`` (D12) mean what they mean for TDC.  The TDE remembers the
whole u (D16 `own` and `applied` coincide: nothing is added to u).  z (recorded as `z_st`) is integrated by the
rectangle rule after use (z(0) = 0); sgn(0) = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from .base import Controller, register_controller
from .common import check_gains
from .tdc import TDCController


def super_twisting(s, z, k1, k2):
    """(v, z_dot): v = k1 |s|^(1/2) sgn(s) + z, z_dot = k2 sgn(s); s, z: (B, 3), k1, k2: (3,)."""
    sg = torch.sign(s)
    return k1 * s.abs().sqrt() * sg + z, k2 * sg


@register_controller("stsmc")
class STSMCController(Controller):
    """ST-SMC + TDE; state: the TDE histories (in the TDC shell) and the super-twisting integral z."""

    @dataclass(frozen=True)
    class Params:
        """Gains of the sliding variable and of the super-twisting term (per axis x, y, psi)."""

        #: Lambda of s = e_dot + Lambda e (1/s)
        lam: list = field(default_factory=lambda: [1.0, 1.0, 1.0])
        #: k1, the proportional super-twisting gain (on |s|^(1/2) sgn(s); units of s^(1/2) / s)
        k1: list = field(default_factory=lambda: [1.5, 1.5, 1.5])
        #: k2, the integral super-twisting gain (on int sgn(s); units of an acceleration per s)
        k2: list = field(default_factory=lambda: [0.01, 0.01, 0.01])

    record_fields = {"s": (3,), "z_st": (3,)}   # z_st: not "z", the sensors' record
    tensorboard_scalars = {"s": "control", "z_st": "control"}

    def __init__(self, params=None, h: float = 0.02, mbar=(1.0, 1.0, 1.0), velocity: str = "difference"):
        self.p = params or self.Params()
        self.h = h
        self.tde = TDCController(h, mbar, [0.0, 0.0, 0.0], self.p.lam, velocity, "own")

    @classmethod
    def parse_params(cls, params):
        """``[controller.params]`` as ``Params``; every gain > 0."""
        p = super().parse_params(params)
        check_gains(p, 0.0, strict=True, names=("lam", "k1", "k2"))
        return p

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: its Params, the step h, Mbar and the velocity source."""
        c = cfg.controller
        return cls(cls.parse_params(c.params), cfg.sim.dt, c.mbar, c.velocity)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: the TDE reset, zero super-twisting state."""
        self.tde.reset(batch, dtype, device, episode)
        self.lam, self.k1, self.k2 = (torch.tensor(g, dtype=dtype, device=device)
                                      for g in (self.p.lam, self.p.k1, self.p.k2))
        self.z = torch.zeros(batch, 3, dtype=dtype, device=device)

    def act(self, k, obs, ref):
        """(U_k: (B, 3), per-step outputs): the TDE's equivalent control plus Mbar times the super-twisting term."""
        u_eq, e, e_dot = self.tde.tdc(obs, ref)          # H_hat + Mbar (eta_d_ddot + Lambda e_dot)
        s = e_dot + self.lam * e
        v, z_dot = super_twisting(s, self.z, self.k1, self.k2)
        u = u_eq + self.tde.mbar * v
        self.tde.commit(u, u)
        z = self.z
        self.z = z + self.h * z_dot
        return u, {"s": s, "z_st": z}
