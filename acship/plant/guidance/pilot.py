"""Guidance, heading autopilot and speed control around a vessel with its own actuators (a batched loop).

Each step k, for B ships at once:

    psi_d = guidance(path, x, y);  N = autopilot(psi, r, psi_d);  X = speed(u);
    u_cmd = vessel.actuators.allocate((X, 0, N));  (eta, nu, u) <- step_actuated(vessel, ..., u_cmd, h, nu_c)

This is the vessel-level loop of the example and the tests; a closed loop elsewhere calls the same parts.
"""

from __future__ import annotations

import torch

from ..vessels.base import Vessel, step_actuated
from ..vessels.kinematics import current_in_body
from .base import GuidanceLaw, Part, WaypointPath


def follow_path(vessel: Vessel, path: WaypointPath, law: GuidanceLaw, autopilot: Part, speed: Part,
                eta: torch.Tensor, nu: torch.Tensor, u: torch.Tensor, steps: int, h: float,
                current: tuple[float, float] | None = None) -> dict:
    """Run ``steps`` steps; eta, nu: (B, dof), u: (B, m) actuator state.  ``current``: (V_c m/s, beta_c rad),
    constant in NED.  Returns (T+1, B, ...) tensors: eta, nu, u (actuator state), and (T, B) psi_d, y_e, x_e,
    leg, X, N, plus (T, B, m) u_cmd."""
    B = eta.shape[0]
    law.reset(B)
    autopilot.reset(B)
    speed.reset(B)
    autopilot.start(vessel.horizontal(eta, nu)[0][:, 2])
    out = {k: [] for k in ("psi_d", "y_e", "x_e", "leg", "X", "N", "u_cmd")}
    traj = {"eta": [eta], "nu": [nu], "u": [u]}
    if current is not None:
        V = torch.full((B,), float(current[0]), dtype=eta.dtype, device=eta.device)
        beta = torch.full((B,), float(current[1]), dtype=eta.dtype, device=eta.device)
    for _ in range(steps):
        eta3, nu3 = vessel.horizontal(eta, nu)
        leg = path.index
        psi_d, info = law.heading(path, eta3[:, 0:2], h)
        N = autopilot.moment(eta3[:, 2], nu3[:, 2], psi_d, h)
        nu_c = None if current is None else current_in_body(eta3[:, 2], V, beta)
        u_rel = nu3[:, 0] if nu_c is None else nu3[:, 0] - nu_c[:, 0]
        X = speed.force(u_rel, h)
        u_cmd = vessel.actuators.allocate(torch.stack((X, torch.zeros_like(X), N), -1))
        eta, nu, u = step_actuated(vessel, eta, nu, u, u_cmd, h, nu_c)
        for k, v in (("psi_d", psi_d), ("y_e", info["y_e"]), ("x_e", info["x_e"]), ("leg", leg), ("X", X),
                     ("N", N), ("u_cmd", u_cmd)):
            out[k].append(v)
        traj["eta"].append(eta)
        traj["nu"].append(nu)
        traj["u"].append(u)
    res = {k: torch.stack(v) for k, v in out.items()}
    res.update({k: torch.stack(v) for k, v in traj.items()})
    return res
