"""``vessel``: the vessel's own actuators (its :class:`~acship.plant.vessels.ActuatorModel`), as PVS drives them.

For a vessel with an actuator model (the Otter's two propellers, the supply vessel's six thrusters), each control
step k of length h with the demand tau_d = R(psi)^T U held (D4), in the order of PVS's ``mainLoop.simulate``
(``controlAllocation``, then ``dynamics``; :func:`acship.plant.vessels.step_actuated`):

    u_cmd   = allocate(tau_d)                        the vessel's allocation (PVS's ``controlAllocation``)
    s_k     = sat(u_k)                               the actuator state within its limits (shaft speeds)
    tau_app = force(s_k)                             held over the step, in BODY (surge, sway, yaw)
    u_{k+1} = s_k + h (u_cmd - s_k) / T              the first-order lag, forward Euler (PVS's integration)

The Otter's allocation solves (X, N) = B (T1, T2) for the two thrusts and ignores the sway demand, which it cannot
produce; the supply vessel's is the pseudo-inverse |n| n = B^T (B B^T)^-1 tau (Fossen 2021 Sec. 11.2).  A ship
is flagged ``saturated`` at step k when a command u_cmd is beyond the actuators' limits (the lag alone does not:
it delivers the command late).  The recorded fields are ``n_command`` and ``n_actual`` (B, m), u_cmd and s_k.
The actuator state starts at rest, u_0 = 0.
"""

from __future__ import annotations

import torch

from .base import ACTUATORS, Actuator

PLANAR = (0, 1, 5)


@ACTUATORS.register("vessel")
class VesselActuators(Actuator):
    """The actuator model of ``vessel`` (module docstring); built by the engine with the run's vessel."""

    def __init__(self, params=None, vessel=None):
        super().__init__(params)
        if vessel is None or vessel.actuators is None:
            kind = getattr(vessel, "kind", None)
            raise ValueError(f"actuators.kind = 'vessel' needs a vessel with its own actuator model, not {kind!r}")
        self.vessel, self.model = vessel, vessel.actuators
        m = len(self.model.names)
        self.record_fields = {"n_command": (m,), "n_actual": (m,)}

    def reset(self, batch, dtype, device):
        """Start an episode of ``batch`` ships: every actuator at rest (u = 0)."""
        self.u = torch.zeros(batch, len(self.model.names), dtype=dtype, device=device)

    def apply(self, k, tau_demand, nu, h):
        """(tau_applied: (B, 3), info): the force of the saturated actuator state; the state lags towards the
        allocated command (module docstring)."""
        act = self.model
        u_cmd = act.allocate(tau_demand)
        s = act.saturate(self.u)
        f = act.force(s)
        tau = f[:, PLANAR] if f.shape[-1] == 6 else f
        self.u = s + h * act.rate(s, u_cmd)
        saturated = (act.saturate(u_cmd) != u_cmd).any(-1)
        return tau, {"saturated": saturated, "n_command": u_cmd, "n_actual": s}
