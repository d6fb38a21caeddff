"""Replaying a recorded run's input through an actuator model, open loop (for "how often would it saturate").

The recorded inertial input U (T, B, 3) of a run with ideal actuation is rotated into the body frame
with the recorded heading (tau_demand = R(psi_k)^T U_k, D4) and fed, step by step, to an actuator
model together with the recorded body velocity nu_k; the ship's motion is not re-simulated (the
actuator's shortfall does not feed back), so the share is that of the demand the ideal run made.
"""

from __future__ import annotations

import torch

from ..gnc import inertial_to_body
from .base import Actuator


def replay(actuator: Actuator, U: torch.Tensor, eta: torch.Tensor, nu: torch.Tensor, h: float) -> dict:
    """{'tau_demand', 'tau_applied': (T, B, 3), 'saturated': (T, B) bool} for U: (T, B, 3) and
    eta, nu: (T or T + 1, B, 3) recorded at the same steps (the first T are used)."""
    T, B = U.shape[0], U.shape[1]
    actuator.reset(B, U.dtype, U.device)
    demand = inertial_to_body(eta[:T, :, 2], U)
    applied = torch.empty_like(demand)
    sat = torch.empty(T, B, dtype=torch.bool, device=U.device)
    for k in range(T):
        applied[k], info = actuator.apply(k, demand[k], nu[k], h)
        sat[k] = info["saturated"]
    return {"tau_demand": demand, "tau_applied": applied, "saturated": sat}
