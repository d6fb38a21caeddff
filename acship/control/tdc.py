"""Time-delay control (paper eq. 5-19; D12-D16).

    u_TDC(t) = u_prev(t-h) - Mbar eta_ddot(t-h) + Mbar (eta_d_ddot + Kd e_dot + Kp e)   (eq. 17)
    eta_ddot(t-h) = (eta(t) - 2 eta(t-h) + eta(t-2h)) / h^2                               (eq. 18)

u_prev is the controller's own previous u_TDC (D16 `own`) or the previously
applied U (D16 `applied`): the controller's U where the actuators are ideal, and the force the
actuators delivered, U_app = R(psi) tau_applied, where an actuator model runs (handed over by
:meth:`TDCController.applied` after the step's :meth:`act`).
"""

from __future__ import annotations

import torch

from ..plant.gnc import body_to_inertial, wrap_angle
from .base import Controller, Observation, Reference, register_controller


def tracking_errors(eta, eta_dot, ref: Reference):
    """e = eta_d - eta (eq. 5, yaw wrapped, D15), e_dot = eta_d_dot - eta_dot (eq. 6)."""
    e = ref.eta_d - eta
    e = torch.cat([e[..., :2], wrap_angle(e[..., 2:3])], -1)
    return e, ref.eta_d_dot - eta_dot


def second_difference(eta, eta_1, eta_2, h: float):
    """eq. 18: eta_ddot(t - h) from eta(t), eta(t-h), eta(t-2h)."""
    return (eta - 2.0 * eta_1 + eta_2) / (h * h)


def tdc_law(u_prev, eta_ddot_prev, eta_d_ddot, e, e_dot, mbar, kp, kd):
    """eq. 17 with diagonal Mbar, Kp, Kd given as (3,) vectors."""
    return u_prev - mbar * eta_ddot_prev + mbar * (eta_d_ddot + kd * e_dot + kp * e)


@register_controller("tdc")
class TDCController(Controller):
    """Stateful shell: holds eta(t-h), eta(t-2h) and the previous input (D14)."""

    record_fields = {"u_tdc": (3,)}
    tensorboard_scalars = {"u_tdc": "control"}

    def __init__(self, h: float, mbar, kp, kd, velocity: str = "difference",
                 tde_recursion: str = "own"):
        if h <= 0:
            raise ValueError(f"sim.dt: must be > 0, got {h}")
        if velocity not in ("difference", "measured"):
            raise ValueError(f"controller.velocity: {velocity!r}; allowed: 'difference', 'measured'")
        if tde_recursion not in ("own", "applied"):
            raise ValueError(f"controller.tde_recursion: {tde_recursion!r}; allowed: 'own', 'applied'")
        self.h = h
        self._gains = [list(map(float, g)) for g in (mbar, kp, kd)]
        self.velocity, self.tde_recursion = velocity, tde_recursion

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: the step h and ``[controller]``'s gains and options (D12-D16)."""
        c = cfg.controller
        return cls(cfg.sim.dt, c.mbar, c.kp, c.kd, c.velocity, c.tde_recursion)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: gains on the device, u_TDC(-h) = 0 (D14)."""
        self.mbar, self.kp, self.kd = (torch.tensor(g, dtype=dtype, device=device) for g in self._gains)
        self.eta_1 = self.eta_2 = None
        self.u_prev = torch.zeros(batch, 3, dtype=dtype, device=device)  # D14: u_TDC(-h) = 0

    def tdc(self, obs: Observation, ref: Reference):
        """(u_TDC, e, e_dot) at this step; histories are advanced by :meth:`commit`."""
        eta = obs.eta
        if self.eta_1 is None:  # D14: missing past samples equal eta(0)
            self.eta_1 = self.eta_2 = eta
        if self.velocity == "measured" or obs.velocity_estimated:
            if obs.nu is None:
                raise ValueError("controller.velocity = 'measured' needs a velocity measurement or estimate")
            eta_dot = body_to_inertial(eta[..., 2], obs.nu)
        else:
            eta_dot = (eta - self.eta_1) / self.h  # D13 backward difference
        e, e_dot = tracking_errors(eta, eta_dot, ref)
        eta_ddot_prev = second_difference(eta, self.eta_1, self.eta_2, self.h)
        u = tdc_law(self.u_prev, eta_ddot_prev, ref.eta_d_ddot, e, e_dot, self.mbar, self.kp, self.kd)
        self._eta_now = eta
        return u, e, e_dot

    def commit(self, u_tdc, U_applied):
        """Advance the histories once U is known (D16 picks which input is remembered)."""
        self.u_prev = u_tdc if self.tde_recursion == "own" else U_applied
        self.eta_2, self.eta_1 = self.eta_1, self._eta_now

    def applied(self, k, U_applied, saturated):
        """D16 `applied`: the input the actuators delivered is the next step's u(t - h)."""
        if self.tde_recursion == "applied":
            self.u_prev = U_applied

    def act(self, k, obs, ref):
        """(U_k = u_TDC: (B, 3), {'u_tdc'}): the TDC law (eq. 17-22)."""
        u, _, _ = self.tdc(obs, ref)
        self.commit(u, u)
        return u, {"u_tdc": u}
