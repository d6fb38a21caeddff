"""The control step of the closed loop, written once (D6, D27).

Every way acship steps ships (a run of the runner, a training episode, the Gymnasium batch)
goes through :class:`ClosedLoop`.  Per control step k of B ships::

    obs_k, fields = observer.observe(k, eta_k, nu_k)          observe (truth, sensors or an estimator, D30)
    U_k, info     = controller.act(k, obs_k, ref_k)           control
    U_k           = actuator(U_k)                             apply the input (the slot below)
    Gamma_k, Gt_k = disturbance(k, nu_k)                      held over the step (D6-D8, eq. 3, 4, 53)
    record(k, U_k, info, Gamma_k, Gt_k)                       record and accumulate (the caller's hook)
    eta_{k+1}, nu_{k+1} = plant.step(eta_k, nu_k, U_k, Gamma_k, h)      RK4 of eq. 1 (D6)
    observer.after_control(k, U_k)
    divergence: a ship whose new state is not finite or is beyond sim.position_bound /
                sim.velocity_bound is frozen at its last finite state and leaves ``alive``
                (the controller is told through ``set_alive``: nothing of it learns on)

The actuator slot maps the demanded input to the applied one; here it is the identity (the
plant of eq. 1 takes tau = U).  A thrust or rate-limit model fills it without touching the rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import torch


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


class ClosedLoop:
    """The parts of a closed loop and its one control step (module docstring).

    plant: ``step(eta, nu, U, gamma, h)``; controller: ``act(k, obs, ref) -> (U, info)`` and
    ``set_alive(alive)``; observer: ``observe(k, eta, nu) -> (obs, fields)`` and
    ``after_control(k, U)``; disturbance: ``(k, nu) -> (Gamma, Gamma_tilde)``, k an int or a (B,)
    tensor of per-ship steps; actuator: demanded U -> applied U (default: the identity).
    """

    def __init__(self, plant, controller, observer, disturbance, h: float, bounds: torch.Tensor,
                 actuator: Callable[[torch.Tensor], torch.Tensor] | None = None):
        self.plant, self.controller, self.observer = plant, controller, observer
        self.disturbance, self.h, self.bounds = disturbance, h, bounds
        self.actuator = actuator or identity_actuator

    def observe(self, k, eta: torch.Tensor, nu: torch.Tensor):
        """(obs, fields): what the controller sees at step k, and the observer's fields to record."""
        return self.observer.observe(k, eta, nu)

    def step(self, k, eta: torch.Tensor, nu: torch.Tensor, obs, ref, alive: torch.Tensor,
             record: Callable | None = None) -> StepOutput:
        """Control step k from (eta, nu): (B, 3) seen as ``obs``, tracking ``ref``; ``alive``: (B,).

        ``record(k, U, info, gamma, gamma_tilde)`` is called with the applied input and the held
        disturbance before the plant moves (recording, metrics, logging)."""
        U, info = self.controller.act(k, obs, ref)
        U = self.actuator(U)
        gamma, gamma_tilde = self.disturbance(k, nu)
        if record is not None:
            record(k, U, info, gamma, gamma_tilde)
        eta_n, nu_n = self.plant.step(eta, nu, U, gamma, self.h)
        self.observer.after_control(k, U)
        bad, state = crossed(eta_n, nu_n, self.bounds)
        bad = alive & bad
        alive = alive & ~bad
        self.controller.set_alive(alive)   # from this step on nothing of a diverged ship changes
        a = alive[:, None]
        return StepOutput(U, info, gamma, gamma_tilde, torch.where(a, eta_n, eta), torch.where(a, nu_n, nu),
                          bad, alive, state)
