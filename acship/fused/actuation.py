"""The actuators the fused kernel runs, as its parameter arrays (acship/fused/abi.py; docs/KERNEL_ABI.md).

The kernel computes, inside its control step (LOOP: tau_dem = R(psi)^T U, tau_app held in the body
frame, U_app = R(psi) tau_app to the D16 ``applied`` recursion), the ``limits`` model
(:mod:`acship.plant.actuators.limits`) and CyberShip II's actuators with the clipped weighted
pseudo-inverse allocation (:mod:`acship.plant.actuators.cybership2`, ``allocation = 'pinv'``;
Skjetne, Smogeli and Fossen 2004; Fossen 2021 Sec. 11.2.2).  :func:`actuator_values` turns a model's
``Params`` into the kernel's integer and float entries; :data:`RECORD_FIELDS` says how the kernel's
``act_rec`` rows split into the model's ``record_fields``.
"""

from __future__ import annotations

import math

import numpy as np

#: actuator kind -> the kernel's code (abi.py ``actuator``)
ACTUATOR_CODES = {"ideal": 0, "limits": 1, "cybership2": 2}

#: actuator kind -> (name, values) of its recorded commands, in the order of the kernel's ``act_rec``
RECORD_FIELDS = {"ideal": (), "limits": (("tau_lag", 3),), "cybership2": (("n", 3), ("delta", 2), ("f", 5))}


def kernel_actuator(kind: str, params) -> tuple[bool, str]:
    """(True, "") where the kernel computes the actuator ``kind`` with ``params`` (its parsed
    ``Params``, or None); else (False, why)."""
    if kind not in ACTUATOR_CODES:
        return False, f"actuators.kind {kind!r} has no kernel (the kernel runs {', '.join(ACTUATOR_CODES)})"
    if kind == "cybership2" and getattr(params, "allocation", "pinv") != "pinv":
        return False, ("actuators.params.allocation = 'qp' (the OSQP box-constrained QP) has no kernel; "
                       "the kernel runs 'pinv'")
    return True, ""


def actuator_values(kind: str, params) -> tuple[dict, dict]:
    """(ints, floats): the kernel's entries for actuator ``kind`` with ``params`` (the model's parsed
    ``Params``; None for ``ideal``); every actuator entry of abi.py is in them (0 where unused)."""
    floats = {"act_max": [0.0] * 3, "act_rate_max": [0.0] * 3, "act_time_constant": [0.0] * 3,
              "cs2_thrust": [0.0] * 5, "cs2_lift": [0.0] * 4, "cs2_slip": [0.0] * 2, "cs2_bounds": [0.0] * 5,
              "cs2_Bc": [0.0] * 15, "cs2_pinv": [0.0] * 15, "cs2_tol": [0.0] * 2}
    n_rec = sum(size for _, size in RECORD_FIELDS[kind])
    ints = {"actuator": ACTUATOR_CODES[kind], "n_act_rec": n_rec}
    if kind == "limits":
        floats.update(act_max=list(params.max), act_rate_max=list(params.rate_max),
                      act_time_constant=list(params.time_constant))
    elif kind == "cybership2":
        import torch

        from ..plant.actuators.allocation import pseudo_inverse
        from ..plant.actuators.cybership2 import configuration_matrix

        p = params
        Bc = configuration_matrix(p, torch.float64)
        pinv_T = pseudo_inverse(Bc, torch.tensor(p.weights, dtype=torch.float64)).T      # (3, 5), as reset()
        floats.update(
            cs2_thrust=[p.T_nn_p, p.T_nu_p, p.T_nn_m, p.T_nu_m, p.T_n3n3],
            cs2_lift=[p.L_d_p, p.L_dd_p, p.L_d_m, p.L_dd_m],
            cs2_slip=[p.k_u, 8.0 / (math.pi * p.rho * p.d_prop ** 2)],          # as rudder_inflow forms c
            cs2_bounds=[p.n_max, p.n3_max, p.n_rate_max, math.radians(p.delta_max_deg),
                        math.radians(p.delta_rate_deg)],
            cs2_Bc=Bc.numpy().ravel().tolist(), cs2_pinv=pinv_T.numpy().ravel().tolist(),
            cs2_tol=[p.rtol, p.atol])
    return ints, floats


def actuator_state(actuator):
    """(B, 6): the Python model's per-ship state in the kernel's layout (limits [r, x]; cybership2
    [n, delta, 0]) (the vector env's step: the model object keeps the state between calls)."""
    import torch

    if actuator.kind == "limits":
        return torch.cat([actuator.r, actuator.x], -1).contiguous()
    return torch.cat([actuator.n, actuator.delta, torch.zeros_like(actuator.delta[:, :1])], -1).contiguous()


def set_actuator_state(actuator, state) -> None:
    """The model's per-ship state from the kernel's (B, 6) layout (:func:`actuator_state`)."""
    if actuator.kind == "limits":
        actuator.r, actuator.x = state[:, :3], state[:, 3:]
    else:
        actuator.n, actuator.delta = state[:, :3], state[:, 3:5]


def split_records(kind: str, rec: np.ndarray | None) -> dict:
    """{name: (Tu, B, *shape)} of the model's ``record_fields`` from the kernel's (Tu, B, n_act_rec) rows."""
    out, off = {}, 0
    for name, size in RECORD_FIELDS[kind]:
        out[name] = rec[:, :, off:off + size]
        off += size
    return out
