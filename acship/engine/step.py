"""The control step of the closed loop, written once (D6, D27).

Every way acship steps ships (a run of the runner, a training episode, the Gymnasium batch)
goes through :class:`ClosedLoop`.  Per control step k of B ships::

    obs_k, fields = observer.observe(k, eta_k, nu_k)          observe (truth, sensors or an estimator, D30)
    U_k, info     = controller.act(k, obs_k, ref_k)           control: the inertial demand (D4)
    Gamma_k, Gt_k = disturbance(k, nu_k)                      held over the step (D6-D8, eq. 3, 4, 53)
    actuators (``ideal``, the default: U_k is applied as it is, eq. 1's tau = R^T U; otherwise)
        tau_dem  = R(psi_k)^T U_k                             the demand in the body frame (D4), true heading
        tau_app, a = actuator.apply(k, tau_dem, nu_k, h)      what the actuators deliver, held in BODY
        U_app    = R(psi_k) tau_app                           told to the controller (D16 `applied`)
        controller.applied(k, U_app, a["saturated"])
    sea (``paper``, the default: nothing beyond Gamma; otherwise)
        tau_env  = sea.force(k, eta_k, nu_k)                  body frame, held over the step
        V_c^n    = R(psi_k) sea.current(k, eta_k)             the current, held in NED over the step
    record(k, U_k, info, Gamma_k, Gt_k, extra)                record and accumulate (the caller's hook)
    eta_{k+1}, nu_{k+1} = plant.step(eta_k, nu_k, U, Gamma_k, h, tau_body, current)   RK4 (D6):
        U the demand with ideal actuators (else none), tau_body = tau_app + tau_env, each RK4 stage
        rotating V_c^n into its own body frame, C and D at nu_r = nu - nu_c (Fossen 2021 Sec. 10.3)
    observer.after_control(k, U_app)
    divergence: a ship whose new state is not finite or is beyond sim.position_bound /
                sim.velocity_bound is frozen at its last finite state and leaves ``alive``
                (the controller is told through ``set_alive``: nothing of it learns on; a plant that
                keeps more than the planar state, a 6-DOF vessel, is told through ``keep``)

The plant is CyberShip II (acship.plant.cybership2) or another registered vessel behind the same
interface (acship.plant.vessels.plant.VesselPlant: its own integrator, the planar eta, nu here).

With the defaults (ideal actuators, the paper's sea) the step is eq. 1's path operation for
operation: no rotation, no extra force, no current.  ``extra`` holds, where an actuator model runs,
``tau_demand``, ``tau_applied``, ``U_applied`` (B, 3), ``saturated`` (B,) and the actuator's
``record_fields``; where a sea model runs, ``tau_env`` and the sea's ``record_fields``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import torch

from ..plant.frames import rotate_to_body


def identity_actuator(U: torch.Tensor) -> torch.Tensor:
    """The applied input is the demanded one: U: (B, 3) -> (B, 3) (eq. 1, tau = U)."""
    return U


def divergence_bounds(position_bound: float, velocity_bound: float, dtype, device) -> torch.Tensor:
    """(6,) the bound each of [x, y, psi, u, v, r] is held to (sim.position_bound, sim.velocity_bound)."""
    return torch.tensor([position_bound] * 3 + [velocity_bound] * 3, dtype=dtype, device=device)


def crossed(eta: torch.Tensor, nu: torch.Tensor, bounds: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(bad (B,) bool, state (B, 6)): the ships whose [eta, nu] is not finite or beyond ``bounds``.

    Computed on the device, no host sync; ``state`` is what crossed, kept for the reason a user reads
    (:func:`acship.engine.divergence.divergence_reason`)."""
    state = torch.cat([eta, nu], -1)
    return ~torch.isfinite(state).all(-1) | (state.abs() > bounds).any(-1), state


@dataclass
class StepOutput:
    """What one control step gives: the input, the controller's info, the disturbance, the new state.

    U, gamma, gamma_tilde, eta, nu: (B, 3); bad: (B,) the ships that diverged at this step;
    alive: (B,) the ships still running after it; state: (B, 6) the [eta, nu] the plant reached."""

    U: torch.Tensor
    info: dict
    gamma: torch.Tensor
    gamma_tilde: Any
    eta: torch.Tensor
    nu: torch.Tensor
    bad: torch.Tensor
    alive: torch.Tensor
    state: torch.Tensor
    U_applied: torch.Tensor | None = None
    extra: dict | None = None


def body_to_inertial_fast(c: torch.Tensor, s: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """R(psi) X for X: (B, 3), with c = cos psi, s = sin psi: (B, 1)."""
    x0, x1 = X[:, 0:1], X[:, 1:2]
    return torch.cat((c * x0 - s * x1, s * x0 + c * x1, X[:, 2:3]), -1)


class ClosedLoop:
    """The parts of a closed loop and its one control step (module docstring).

    plant: ``step(eta, nu, U, gamma, h[, tau_body, current])``; controller: ``act(k, obs, ref) -> (U, info)``,
    ``set_alive(alive)`` and ``applied(k, U_applied, saturated)``; observer: ``observe(k, eta, nu) ->
    (obs, fields)`` and ``after_control(k, U)``; disturbance: ``(k, nu) -> (Gamma, Gamma_tilde)``, k an int or
    a (B,) tensor of per-ship steps; actuator: an :class:`~acship.plant.actuators.Actuator` (reset by the
    caller) or None for ``ideal``; sea: a :class:`~acship.plant.sea.SeaModel` (reset by the caller) or None
    for ``paper``.
    """

    def __init__(self, plant, controller, observer, disturbance, h: float, bounds: torch.Tensor,
                 actuator=None, sea=None):
        self.plant, self.controller, self.observer = plant, controller, observer
        self.disturbance, self.h, self.bounds = disturbance, h, bounds
        self.actuator, self.sea = actuator, sea
        self._keep = getattr(plant, "keep", None)

    def observe(self, k, eta: torch.Tensor, nu: torch.Tensor):
        """(obs, fields): what the controller sees at step k, and the observer's fields to record."""
        return self.observer.observe(k, eta, nu)

    def step(self, k, eta: torch.Tensor, nu: torch.Tensor, obs, ref, alive: torch.Tensor,
             record: Callable | None = None) -> StepOutput:
        """Control step k from (eta, nu): (B, 3) seen as ``obs``, tracking ``ref``; ``alive``: (B,).

        ``record(k, U, info, gamma, gamma_tilde, extra)`` is called with the controller's input, the held
        disturbance and the actuators' and sea's fields (``extra``, None with the defaults) before the plant
        moves (recording, metrics, logging)."""
        U, info = self.controller.act(k, obs, ref)
        gamma, gamma_tilde = self.disturbance(k, nu)
        if self.actuator is None and self.sea is None:
            if record is not None:
                record(k, U, info, gamma, gamma_tilde, None)
            eta_n, nu_n = self.plant.step(eta, nu, U, gamma, self.h)
            U_app, extra = U, None
        else:
            U_app, extra, U_plant, tau_b, Vc = self._world(k, eta, nu, U)
            if record is not None:
                record(k, U, info, gamma, gamma_tilde, extra)
            eta_n, nu_n = self.plant.step(eta, nu, U_plant, gamma, self.h, tau_b, Vc)
        self.observer.after_control(k, U_app)
        bad, state = crossed(eta_n, nu_n, self.bounds)
        bad = alive & bad
        alive = alive & ~bad
        self.controller.set_alive(alive)   # from this step on nothing of a diverged ship changes
        a = alive[:, None]
        if self._keep is not None:         # a plant with a state beyond the planar one (a 6-DOF vessel)
            self._keep(a)
        return StepOutput(U, info, gamma, gamma_tilde, torch.where(a, eta_n, eta), torch.where(a, nu_n, nu),
                          bad, alive, state, U_app, extra)

    def _world(self, k, eta, nu, U):
        """(U_applied, extra, U for the plant, tau_body, current) of the actuator and sea models (module
        docstring): the body-frame force and NED current the plant holds over step k."""
        psi = eta[:, 2:3]
        c, s = torch.cos(psi), torch.sin(psi)
        extra: dict = {}
        tau_b = Vc = None
        U_plant, U_app = U, U
        if self.actuator is not None:
            tau_dem = rotate_to_body(c, s, U)
            tau_app, ainfo = self.actuator.apply(k, tau_dem, nu, self.h)
            sat = ainfo["saturated"]
            U_app = body_to_inertial_fast(c, s, tau_app)
            self.controller.applied(k, U_app, sat)
            extra.update({"tau_demand": tau_dem, "tau_applied": tau_app, "U_applied": U_app, "saturated": sat})
            extra.update({n: ainfo[n] for n in self.actuator.record_fields})
            tau_b, U_plant = tau_app, torch.zeros_like(U)
        if self.sea is not None:
            tau_env = self.sea.force(k, eta, nu)
            nu_c = self.sea.current(k, eta)
            Vc = torch.cat((c * nu_c[:, 0:1] - s * nu_c[:, 1:2], s * nu_c[:, 0:1] + c * nu_c[:, 1:2]), -1)
            tau_b = tau_env if tau_b is None else tau_b + tau_env
            extra["tau_env"] = tau_env
            extra["current_body"] = nu_c
            extra.update(self.sea.record(k))
        return U_app, extra, U_plant, tau_b, Vc
