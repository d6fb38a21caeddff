"""Nonlinear (vectorial) backstepping for the fully actuated 3-DOF ship (``controller.kind = "backstepping"``).

The MIMO backstepping design for ships of Fossen (2021), Handbook of Marine Craft Hydrodynamics
and Motion Control, 2nd ed., Ch. 16 (backstepping with eta, nu and R(psi); also Fossen and Strand,
"Tutorial on nonlinear backstepping: applications to ship control", MIC 20(2), 1999), on the model
of eq. 1 (M nu_dot + C(nu) nu + D(nu) nu = tau, eta_dot = R nu):

    z1 = eta - eta_d  (yaw wrapped, D15)                          z2 = nu - alpha1
    alpha1 = R^T (eta_d_dot - Lambda z1)                          (virtual control, step 1)
    alpha1_dot = -r S R^T (eta_d_dot - Lambda z1) + R^T (eta_d_ddot - Lambda z1_dot),
        z1_dot = eta_dot - eta_d_dot,  S = [[0, -1, 0], [1, 0, 0], [0, 0, 0]]  (R_dot = r R S)
    tau = M alpha1_dot + C(nu) alpha1 + D(nu) nu - R^T Kp z1 - Kd z2           (step 2)
    U = R(psi) tau                                                 (the plant's input frame, D4)

    V = 1/2 z1^T Kp z1 + 1/2 z2^T M z2,     V_dot = -z1^T Kp Lambda z1 - z2^T Kd z2 <= 0

(C skew-symmetric, D2, so z2^T C(nu) z2 = 0).  The textbook's step 2 cancels D(nu) alpha1 and
keeps -D(nu) z2 as extra damping, which needs D(nu) + D(nu)^T > 0; eq. 52's damping of
CyberShip II is not (at nu = 0 its sway-yaw block [[0.89, 7.25], [0.03, 1.9]] has an indefinite
symmetric part), so here all of D(nu) nu is cancelled and V_dot holds as written for any ship.

M, C and D are the nominal model: the plant's own (D1-D3) times ``inertia_scale`` and
``damping_scale`` (1 = exact); nu = R(psi)^T eta_dot with eta_dot by D13 (``controller.velocity``).
The disturbance is not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..plant.cybership2 import coriolis, damping_times
from ..plant.gnc import body_to_inertial, inertial_to_body
from .base import Controller, register_controller
from .common import VelocitySource, check_gains, nominal_model
from .tdc import tracking_errors


def skew_rate(r, x):
    """-r S x for x: (B, 3), r: (B,): [r x_2, -r x_1, 0] (the R^T term of alpha1_dot)."""
    return torch.stack([r * x[:, 1], -r * x[:, 0], torch.zeros_like(r)], -1)


def backstepping_law(eta, eta_dot, ref, M, damping, lam, kp, kd):
    """(U, V, V_dot_model): U: (B, 3) inertial input; V and its model derivative: (B,) (module docstring)."""
    psi = eta[:, 2]
    e, e_dot = tracking_errors(eta, eta_dot, ref)
    z1, z1_dot = -e, -e_dot
    nu = inertial_to_body(psi, eta_dot)
    w = ref.eta_d_dot - lam * z1                                   # R alpha1
    alpha1 = inertial_to_body(psi, w)
    alpha1_dot = skew_rate(nu[:, 2], alpha1) + inertial_to_body(psi, ref.eta_d_ddot - lam * z1_dot)
    z2 = nu - alpha1
    C_alpha = (coriolis(M, nu) @ alpha1[..., None])[..., 0]
    tau = alpha1_dot @ M.T + C_alpha + damping_times(damping, nu) - inertial_to_body(psi, kp * z1) - kd * z2
    V = 0.5 * (kp * z1 * z1).sum(-1) + 0.5 * ((z2 @ M.T) * z2).sum(-1)
    V_dot = -(kp * lam * z1 * z1).sum(-1) - (kd * z2 * z2).sum(-1)
    return body_to_inertial(psi, tau), V, V_dot


@register_controller("backstepping")
class BacksteppingController(Controller):
    """Backstepping on the nominal model; state: the past eta (D13)."""

    @dataclass(frozen=True)
    class Params:
        """Gains of the two backstepping steps and the nominal model's error factors."""

        #: Lambda, the step-1 gain in alpha1 (1/s)
        lam: list = field(default_factory=lambda: [1.0, 1.0, 1.0])
        #: Kp, the z1 coupling gain of step 2 and the weight of z1 in V (N/m, N m/rad)
        kp: list = field(default_factory=lambda: [25.8, 33.8, 2.76])
        #: Kd, the z2 damping gain of step 2 (N s/m, N m s/rad)
        kd: list = field(default_factory=lambda: [25.8, 33.8, 2.76])
        #: the controller's M is the plant's M (D1) times this (1 = the exact inertia)
        inertia_scale: float = 1.0
        #: the controller's D(nu) is the plant's (D3) times this (1 = the exact damping)
        damping_scale: float = 1.0

    record_fields = {"V": (), "V_dot_model": ()}
    tensorboard_scalars = {"V": "control"}

    def __init__(self, params=None, h: float = 0.02, velocity: str = "difference", plant_params=None):
        self.p, self.h = params or self.Params(), h
        self.vel = VelocitySource(h, velocity)
        self._model = nominal_model(plant_params, self.p.inertia_scale, self.p.damping_scale)

    @classmethod
    def parse_params(cls, params):
        """``[controller.params]`` as ``Params``; gains and the inertia scale > 0, the damping scale >= 0."""
        p = super().parse_params(params)
        check_gains(p, 0.0, strict=True, names=("lam", "kp", "kd", "inertia_scale"))
        check_gains(p, 0.0, strict=False, names=("damping_scale",))
        return p

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: its Params, the step h, the velocity source and the plant's model."""
        return cls(cls.parse_params(cfg.controller.params), cfg.sim.dt, cfg.controller.velocity, plant_params)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode: the model and gains on the run's dtype and device."""
        p = self.p
        self.M, self.damping = (x.to(device, dtype) for x in self._model)
        self.lam, self.kp, self.kd = (torch.tensor(g, dtype=dtype, device=device) for g in (p.lam, p.kp, p.kd))
        self.vel.reset()

    def act(self, k, obs, ref):
        """(U_k: (B, 3), {'V', 'V_dot_model': (B,)}): the backstepping law and its Lyapunov function."""
        U, V, V_dot = backstepping_law(obs.eta, self.vel(obs), ref, self.M, self.damping, self.lam, self.kp, self.kd)
        return U, {"V": V, "V_dot_model": V_dot}
