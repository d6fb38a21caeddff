"""Linear active disturbance rejection control (LADRC) with a linear extended state observer, per axis.

Z. Gao, "Scaling and bandwidth-parameterization based controller tuning", Proc. American Control
Conference 2003, pp. 4989-4996: each axis of eta (inertial frame) is taken as
y_ddot = f + b0 u, with u the axis' input U_i (D4) and everything else (the coupled, rotating
inertia, C, D, Gamma) lumped into the "total disturbance" f.  The third-order ESO

    z1_dot = z2 + beta1 (y - z1)
    z2_dot = z3 + beta2 (y - z1) + b0 u          beta = [3 w_o, 3 w_o^2, w_o^3]  (all poles at -w_o)
    z3_dot =      beta3 (y - z1)

estimates [y, y_dot, f]; the control law cancels f and places the tracking poles at -w_c:

    u = (u0 - z3) / b0,   u0 = y_d_ddot + Kd (y_d_dot - z2) + Kp (y_d - z1),   Kp = w_c^2, Kd = 2 w_c

(Gao 2003 with the reference's derivatives fed forward, the tracking form of LADRC).  b0 = 1 / m_i
with m_i the nominal mass of the axis, diag(M) of the plant (D1) times ``inertia_scale``.  The
ESO is discretised with the forward-Euler step of length h after the input is applied (z(0) =
[eta(0), 0, 0]: the ship starts at rest, D11); the yaw error y_d - z1 is wrapped (D15), psi itself
is continuous.  The Euler ESO's error poles are 1 - w_o h (triple): stable for w_o h < 2, and
w_o h < 1 (checked at load) keeps them positive, so the estimate does not alternate in sign.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..errors import ConfigError
from ..plant.gnc import wrap_angle
from .base import Controller, register_controller
from .common import check_gains, nominal_model


def eso_gains(w_o):
    """(beta1, beta2, beta3) = (3 w_o, 3 w_o^2, w_o^3): the ESO's characteristic polynomial (s + w_o)^3."""
    return 3.0 * w_o, 3.0 * w_o * w_o, w_o * w_o * w_o


def adrc_law(z1, z2, z3, ref, b0, w_c):
    """u: (B, 3) = (y_d_ddot + 2 w_c (y_d_dot - z2) + w_c^2 (y_d - z1) - z3) / b0."""
    err = ref.eta_d - z1
    err = torch.cat([err[:, :2], wrap_angle(err[:, 2:3])], -1)
    u0 = ref.eta_d_ddot + 2.0 * w_c * (ref.eta_d_dot - z2) + w_c * w_c * err
    return (u0 - z3) / b0


def eso_step(z1, z2, z3, y, u, b0, w_o, h: float):
    """One forward-Euler step of the ESO over h: (z1, z2, z3) at t + h from y(t), u(t)."""
    b1, b2, b3 = eso_gains(w_o)
    ey = y - z1
    return z1 + h * (z2 + b1 * ey), z2 + h * (z3 + b2 * ey + b0 * u), z3 + h * (b3 * ey)


@register_controller("adrc")
class ADRCController(Controller):
    """LADRC per axis; state: the ESO's (z1, z2, z3), each (B, 3)."""

    @dataclass(frozen=True)
    class Params:
        """Bandwidths (rad/s) of the tracking loop and of the ESO, per axis x, y, psi."""

        #: w_c, the closed-loop (controller) bandwidth: Kp = w_c^2, Kd = 2 w_c
        w_c: list = field(default_factory=lambda: [2.0, 2.0, 2.0])
        #: w_o, the observer bandwidth (Gao 2003 suggests 3 to 5 times w_c)
        w_o: list = field(default_factory=lambda: [10.0, 10.0, 10.0])
        #: b0 = 1 / (this times diag(M), D1): 1 = the exact diagonal masses
        inertia_scale: float = 1.0

    record_fields = {"f_hat": (3,)}
    tensorboard_scalars = {"f_hat": "control"}

    def __init__(self, params=None, h: float = 0.02, plant_params=None):
        self.p, self.h = params or self.Params(), h
        M, _ = nominal_model(plant_params, self.p.inertia_scale)
        self._mass = torch.diagonal(M).tolist()

    @classmethod
    def parse_params(cls, params):
        """``[controller.params]`` as ``Params``; every bandwidth and the inertia scale > 0."""
        p = super().parse_params(params)
        check_gains(p, 0.0, strict=True, names=("w_c", "w_o", "inertia_scale"))
        return p

    @classmethod
    def check_config(cls, cfg) -> None:
        """Refuse an observer bandwidth with w_o h >= 1 (the forward-Euler ESO diverges)."""
        p = cls.parse_params(cfg.controller.params)
        h = cfg.sim.dt
        if max(p.w_o) * h >= 1.0:
            raise ConfigError(f"controller.params.w_o: {p.w_o!r} with sim.dt = {h:g} gives w_o h >= 1; allowed: "
                              f"every value < {1.0 / h:g} (the forward-Euler ESO needs w_o h < 1)")

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: its Params, the step h and the plant's mass for b0."""
        return cls(cls.parse_params(cfg.controller.params), cfg.sim.dt, plant_params)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode: b0 and the bandwidths on the run's dtype and device, the ESO unset."""
        self.b0 = 1.0 / torch.tensor(self._mass, dtype=dtype, device=device)
        self.w_c, self.w_o = (torch.tensor(g, dtype=dtype, device=device) for g in (self.p.w_c, self.p.w_o))
        self.z = None

    def act(self, k, obs, ref):
        """(U_k: (B, 3), {}): the ADRC law on the ESO's estimates, then one ESO step."""
        y = obs.eta
        if self.z is None:
            self.z = (y, torch.zeros_like(y), torch.zeros_like(y))
        z1, z2, z3 = self.z
        u = adrc_law(z1, z2, z3, ref, self.b0, self.w_c)
        self.z = eso_step(z1, z2, z3, y, u, self.b0, self.w_o, self.h)
        return u, {"f_hat": z3}
