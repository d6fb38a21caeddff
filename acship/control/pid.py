"""PID with acceleration feed-forward in the inertial frame (the built-in ``controller.kind = "pid"``).

    U = Mff eta_d_ddot + Kp e + Ki int_0^t e dt + Kd e_dot        (inertial frame, D4)

per axis (diagonal Mff, Kp, Ki, Kd), with e = eta_d - eta, the yaw error wrapped (D15), and
e_dot = eta_d_dot - eta_dot, eta_dot by D13 (``controller.velocity``) with D14's start-up.
The integral is the rectangle rule applied after use, int_k = int_(k-1) + h e_k, so U_k sees the
integral to t_k (Fossen 2021, Ch. 15, PID pole placement with acceleration feed-forward; the same update as
the Python Vehicle Simulator's ``PIDpolePlacement``, whose values tests/test_controllers_pid.py
matches).  The law is the one of ``examples/pid_controller.py`` (the plugin template, ``pid_ff``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from .base import Controller, register_controller
from .common import VelocitySource, check_gains
from .tdc import tracking_errors


def pid_law(e, e_int, e_dot, eta_d_ddot, kp, ki, kd, mff):
    """U: (B, 3) = Mff eta_d_ddot + Kp e + Ki e_int + Kd e_dot, each gain a (3,) diagonal."""
    return mff * eta_d_ddot + kp * e + ki * e_int + kd * e_dot


@register_controller("pid")
class PIDController(Controller):
    """PID + feed-forward; state: the integral of e and the past eta (D13)."""

    @dataclass(frozen=True)
    class Params:
        """Diagonal gains of the PID law (inertial frame, per axis x, y, psi)."""

        #: Kp (N/m, N m/rad)
        kp: list = field(default_factory=lambda: [40.0, 40.0, 10.0])
        #: Ki (N/(m s), N m/(rad s))
        ki: list = field(default_factory=lambda: [5.0, 5.0, 1.25])
        #: Kd (N s/m, N m s/rad)
        kd: list = field(default_factory=lambda: [25.0, 25.0, 5.0])
        #: Mff, the acceleration feed-forward mass (kg, kg m^2); the default is about diag(M) (D1)
        mff: list = field(default_factory=lambda: [25.8, 33.8, 2.76])

    record_fields = {"e_int": (3,)}
    tensorboard_scalars = {"e_int": "control"}

    def __init__(self, params=None, h: float = 0.02, velocity: str = "difference"):
        self.p, self.h = params or self.Params(), h
        self.vel = VelocitySource(h, velocity)

    @classmethod
    def parse_params(cls, params):
        """``[controller.params]`` as ``Params``; every gain >= 0."""
        p = super().parse_params(params)
        check_gains(p, 0.0, strict=False, names=("kp", "ki", "kd", "mff"))
        return p

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: its Params, the step h and the velocity source."""
        return cls(cls.parse_params(cfg.controller.params), cfg.sim.dt, cfg.controller.velocity)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: gains on the device, zero integral."""
        p = self.p
        self.gains = [torch.tensor(g, dtype=dtype, device=device) for g in (p.kp, p.ki, p.kd, p.mff)]
        self.e_int = torch.zeros(batch, 3, dtype=dtype, device=device)
        self.vel.reset()

    def act(self, k, obs, ref):
        """(U_k: (B, 3), {'e_int': (B, 3)}): the PID law, then the integral's rectangle step."""
        kp, ki, kd, mff = self.gains
        e, e_dot = tracking_errors(obs.eta, self.vel(obs), ref)
        U = pid_law(e, self.e_int, e_dot, ref.eta_d_ddot, kp, ki, kd, mff)
        self.e_int = self.e_int + self.h * e      # rectangle rule, after use
        return U, {"e_int": self.e_int}
