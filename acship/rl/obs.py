"""The observation, the action-to-input map and the cost of the RL parts.

Functions of tensors only, shared by the environments (through :mod:`acship.rl.core`) and the
trained-policy controller (:mod:`acship.rl.policy`), so a policy sees in ``acship simulate``
exactly what it saw in training.  docs/RL.md tabulates the observation and its scales.
"""

from __future__ import annotations

import torch

from ..plant import body_to_inertial, inertial_to_body
from .options import EnvOptions


def obs_size(opts: EnvOptions, underactuated: bool = False) -> int:
    """Length of the observation vector: ``opts.obs_dim`` on a fully actuated vessel; on the Otter
    (``underactuated``, no u_TDC: acship.rl.vessels.check_action) 14 + 3 for nu, + 2 for the last
    action (a_X, a_N) when included."""
    if not underactuated:
        return opts.obs_dim
    return 17 + 2 * opts.include_last_action


def observation(e, e_dot, psi, ref, u_tdc, last_action, opts: EnvOptions, nu=None) -> torch.Tensor:
    """(B, obs_size) in the run's dtype.

    e, e_dot: (B, 3) inertial tracking errors as the TDC forms them (eq. 5, 6; e_psi wrapped,
    D15; e_dot from the backward difference, D13); psi: (B,) the heading the controller sees;
    ref: the path at t_k, rows (1, 3) or (B, 3).  Vectors are rotated into the body frame with
    R(psi)^T so that the policy sees a problem that does not change as the ship turns.
    nu: (B, 3) the body velocity (u, v, r) the observer gives, appended / scale_velocity after
    the path's terms on an underactuated vessel (None elsewhere): its sway velocity v, which no
    actuator drives, and the sideslip it gives (the course is psi + atan2(v, u), Fossen 2021
    Sec. 12.1) are what a policy that steers by heading alone must see.
    """
    B = e.shape[0]
    d_dot, d_ddot = ref.eta_d_dot.expand(B, 3), ref.eta_d_ddot.expand(B, 3)
    parts = [inertial_to_body(psi, e) / opts.scale_position,
             inertial_to_body(psi, e_dot) / opts.scale_velocity,
             torch.sin(e[:, 2:3]), torch.cos(e[:, 2:3]),
             inertial_to_body(psi, d_dot) / opts.scale_velocity,
             inertial_to_body(psi, d_ddot) / opts.scale_acceleration]
    if nu is not None:
        parts.append(nu / opts.scale_velocity)
    if opts.include_u_tdc:
        parts.append(inertial_to_body(psi, u_tdc) / opts.scale_force)
    if opts.include_last_action:
        parts.append(last_action)
    return torch.cat(parts, -1).clamp(-opts.obs_clip, opts.obs_clip)


def residual_gain(mbar: torch.Tensor, opts: EnvOptions) -> torch.Tensor:
    """G of eq. 23: Mbar^-1 (`inverse`) or Mbar (`mbar`), D17; (3,)."""
    return 1.0 / mbar if opts.gain == "inverse" else mbar


def input_from_action(a, u_tdc, psi, gain, opts: EnvOptions) -> torch.Tensor:
    """U: (B, 3), the inertial-frame input of D4, from the action a: (B, 3) in [-1, 1], or, on an
    underactuated vessel, a: (B, 2) = (a_X, a_N): the body force tau = (action_scale_direct a_X, 0,
    action_scale_direct_yaw a_N) turned into U = R(psi) tau, as the guidance controller forms its
    demand (no force in sway; acship.control.guidance)."""
    if a.shape[-1] == 2:
        X = opts.action_scale_direct * a[:, 0]
        tau = torch.stack((X, torch.zeros_like(X), opts.action_scale_direct_yaw * a[:, 1]), -1)
        return body_to_inertial(psi, tau)
    if opts.action_frame == "body":
        a = body_to_inertial(psi, a)
    if opts.mode == "direct":
        return opts.action_scale_direct * a
    return u_tdc + gain * (opts.action_scale * a)  # eq. 23 with u_AC = action_scale a (D17)


def stage_cost(e, e_dot, a, opts: EnvOptions) -> torch.Tensor:
    """(B,): w_e (||e||^2 + ||e_dot||^2) + w_u ||a||^2, in SI units (m, rad, m/s, rad/s).

    D22's r = g^T P g with g = [q; u_AC] and P = 0.1 I, written with the current errors only
    (D22 stacks omega(t - h) and omega(t)) and the action instead of u_AC.
    """
    return opts.w_e * ((e * e).sum(-1) + (e_dot * e_dot).sum(-1)) + opts.w_u * (a * a).sum(-1)
