"""``ideal``: the controller's force is applied exactly, instantly and without bound (paper eq. 1)."""

from __future__ import annotations

import torch

from .base import ACTUATORS, Actuator


@ACTUATORS.register("ideal")
class Ideal(Actuator):
    """tau_applied = tau_demand (the same tensor: a run with it is bit-identical to one without)."""

    def reset(self, batch, dtype, device):
        """Start an episode of ``batch`` ships (nothing saturates)."""
        self._never = torch.zeros(batch, dtype=torch.bool, device=device)

    def apply(self, k, tau_demand, nu, h):
        """(tau_demand, {'saturated': (B,) False}): the demand as it is."""
        return tau_demand, {"saturated": self._never}
