"""The fused kernel's entry points, described once (docs/KERNEL_ABI.md).

``fused_run`` / ``fused_run_f32`` (csrc/fused.cpp) take three arrays: integer parameters (int64),
float parameters (float64, an n-vector taking n slots) and pointers.  This table is their order;
:mod:`acship.engine.fused_backend` builds its arrays from it, and the C++ enums (``IParam``, ``DParam``,
``PParam``, each written once as an X-macro list in fused.cpp) are checked against it name by name
when the library is loaded (:func:`check`): a library whose lists differ is refused, naming the
first entry that differs.

:data:`ABI_VERSION` is defined here only: the build hands it to the compiler
(``-DACSHIP_ABI_VERSION=<n>``), the library returns it from ``fused_abi_version()``, and the cache
key contains it.
"""

from __future__ import annotations

import ctypes

#: the one ABI version; raise it when the meaning of an argument changes without its name changing
ABI_VERSION = 5

#: integer parameters (int64): (name, meaning)
INT_TABLE = (
    ("B", "ships"),
    ("T", "control steps of the episode"),
    ("k0", "first control step of this call"),
    ("k1", "one past the last control step of this call"),
    ("Na", "actor hidden units"),
    ("Nc", "critic hidden units"),
    ("kind", "0 tdc, 1 actdc"),
    ("velocity", "D13: 0 difference, 1 measured"),
    ("tde", "D16: 0 own, 1 applied"),
    ("frame", "D5: index into episode.DISTURBANCE_FRAMES"),
    ("actor", "0 network, 1 fixed-pd"),
    ("critic_step", "D25: 0 nlms, 1 plain"),
    ("actor_step", "D25: 0 plain, 1 nlms"),
    ("actor_gradient", "D24: 0 exact, 1 eq47-literal"),
    ("learning", "0 frozen learner, 1 learning"),
    ("substeps", "RK4 steps per control step (D6)"),
    ("threads", "OpenMP threads, 0: OpenMP's default"),
    ("n_c", "critic inner-step cap (D26)"),
    ("n_a", "actor inner-step cap (D26)"),
    ("k_after", "first control step of the D31 'after' window"),
    ("n_weight_ships", "ships whose weights are recorded over time"),
    ("g_tilde_stride_k", "Gamma_tilde stride between steps, in elements"),
    ("g_tilde_stride_b", "Gamma_tilde stride between ships, in elements"),
    ("actuator", "0 ideal, 1 limits, 2 cybership2 (pinv allocation)"),
    ("n_act_rec", "recorded command values per ship and step: 0 ideal, 3 limits, 10 cybership2"),
    ("env_mode", "vector env: 0 residual, 1 direct"),
    ("env_action_frame", "vector env: 0 inertial, 1 body (the action rotated by R(psi))"),
)

#: float parameters (float64 whatever the run's dtype): (name, values, meaning)
FLOAT_TABLE = (
    ("h", 1, "control step sim.dt"),
    ("position_bound", 1, "sim.position_bound"),
    ("velocity_bound", 1, "sim.velocity_bound"),
    ("mbar", 3, "TDC Mbar diagonal (eq. 17, D12)"),
    ("kp", 3, "TDC Kp diagonal (eq. 17, D12)"),
    ("kd", 3, "TDC Kd diagonal (eq. 17, D12)"),
    ("gain", 3, "u_AC gain (eq. 23, D17)"),
    ("fixed_gain", 3, "K of the fixed-pd actor"),
    ("M", 9, "inertia matrix, row-major (D1)"),
    ("Minv", 9, "its inverse, row-major"),
    ("damping", 15, "rows d11, d22, d23, d32, d33 (D3)"),
    ("action_scale", 1, "u_AC = action_scale * a (D17)"),
    ("nlms_eps", 1, "eps of the nlms step (D25)"),
    ("tol_c", 1, "critic tolerance T_c (D26)"),
    ("tol_a", 1, "actor tolerance T_a (D26)"),
    ("zeta", 1, "discount factor (D23)"),
    ("reward_weight", 1, "P = reward_weight * I (D22)"),
    ("deterministic_scale", 1, "scale of Gamma_bar, eq. 53 (D7)"),
    ("eta0", 3, "initial position (D11)"),
    ("nu0", 3, "initial velocity"),
    ("act_max", 3, "limits: largest |tau| per axis (inf: none)"),
    ("act_rate_max", 3, "limits: largest |d tau / dt| per axis (inf: none)"),
    ("act_time_constant", 3, "limits: lag time constant per axis (0: no lag)"),
    ("cs2_thrust", 5, "cybership2: T_nn+, T_nu+, T_nn-, T_nu-, T_n3n3"),
    ("cs2_lift", 4, "cybership2: L_d+, L_dd+, L_d-, L_dd-"),
    ("cs2_slip", 2, "cybership2: k_u, 8 / (pi rho D_p^2)"),
    ("cs2_bounds", 5, "cybership2: n_max, n3_max, n_rate_max (inf: none), delta_max (rad), delta_rate (rad/s)"),
    ("cs2_Bc", 15, "cybership2: B_c (3, 5), row-major"),
    ("cs2_pinv", 15, "cybership2: (B_w^+)^T (3, 5), row-major: f = tau (B_w^+)^T"),
    ("cs2_tol", 2, "cybership2: rtol, atol of the saturated flag"),
    ("action_scale_direct", 1, "vector env, direct mode: U = action_scale_direct a (D4)"),
)

#: pointers: (name, what it points to; T is the run's scalar type)
POINTER_TABLE = (
    ("eta_d", "(T+1, 3) T: reference (D10)"),
    ("eta_d_dot", "(T+1, 3) T"),
    ("eta_d_ddot", "(T+1, 3) T"),
    ("g_tilde", "(T, B, 3) T: held stochastic Gamma_tilde_k (D8), strides g_tilde_stride_k, _b"),
    ("det_mask", "(T,) uint8: eq. 53 window at step k (D8)"),
    ("rho", "(T,) float64: learning rate at step k (D28)"),
    ("state_pos", "(T+1,) int64: output row of state k or -1 (record.every)"),
    ("step_pos", "(T,) int64: output row of step k or -1"),
    ("W_a1", "(B, 12, Na) T"),
    ("W_a2", "(B, Na, 3) T: initial in, final (or frozen) out"),
    ("W_c1", "(B, 15, Nc) T"),
    ("W_c2", "(B, Nc) T: initial in, final (or frozen) out"),
    ("wslot", "(B,) int64: slot among the recorded ships or -1"),
    ("W_a_t", "(Tu, S, Na, 3) T: output weights over time"),
    ("W_c_t", "(Tu, S, Nc) T"),
    ("eta", "(Ts, B, 3) T: states"),
    ("nu", "(Ts, B, 3) T"),
    ("U", "(Tu, B, 3) T"),
    ("gamma", "(Tu, B, 3) T"),
    ("gamma_tilde", "(Tu, B, 3) T"),
    ("u_tdc", "(Tu, B, 3) T"),
    ("u_ac", "(Tu, B, 3) T"),
    ("J", "(Tu, B) T"),
    ("e_c", "(Tu, B) T"),
    ("e_a", "(Tu, B) T"),
    ("n_critic_steps", "(Tu, B) T"),
    ("n_actor_steps", "(Tu, B) T"),
    ("rho_c", "(Tu, B) T"),
    ("rho_a", "(Tu, B) T"),
    ("metrics", "(B, 26) T: D31 sums, saturated steps and applied TV per window"),
    ("diverged_step", "(B,) int64"),
    ("reason", "(B,) int64: 1 not finite, 2 beyond a bound"),
    ("div_state", "(B, 6) T: [eta, nu] that crossed"),
    ("blob", "(n_blocks * block size) T: the carried state"),
    ("tau_demand", "(Tu, B, 3) T: R(psi)^T U, with an actuator (else unused)"),
    ("tau_applied", "(Tu, B, 3) T: the actuator's force, held in the body frame"),
    ("saturated", "(Tu, B) T: 1 where the actuator flagged the ship, else 0"),
    ("act_rec", "(Tu, B, n_act_rec) T: the actuator's recorded commands, or null"),
    ("U_applied", "(Tu, B, 3) T: R(psi) tau_applied, what the controller is told (D16 'applied')"),
)

#: pointers of ``fused_env_step`` / ``fused_env_step_f32``, one control step of the vector env's ships
#: (acship/rl/core.py); the integer and float parameters are the tables above.  T: the env's dtype
ENV_POINTER_TABLE = (
    ("eta_d", "(T+1, 3) T: reference (D10)"),
    ("eta_d_dot", "(T+1, 3) T"),
    ("eta_d_ddot", "(T+1, 3) T"),
    ("g_tilde", "(T, B, 3) T: each ship's Gamma_tilde (D8), strides g_tilde_stride_k, _b"),
    ("det_mask", "(T,) uint8: eq. 53 window at step k (D8)"),
    ("k", "(B,) int64: each ship's control step"),
    ("action", "(B, 3) T: the actions"),
    ("eta", "(B, 3) T"),
    ("nu", "(B, 3) T"),
    ("eta_1", "(B, 3) T: eta(t - h), TDC's history"),
    ("eta_2", "(B, 3) T: eta(t - 2h)"),
    ("u_prev", "(B, 3) T: TDC's u(t - h) (D16)"),
    ("u_tdc", "(B, 3) T: u_TDC at the current state"),
    ("eta_out", "(B, 3) T: the state after the step (kept where bad)"),
    ("nu_out", "(B, 3) T"),
    ("eta_1_out", "(B, 3) T"),
    ("eta_2_out", "(B, 3) T"),
    ("u_prev_out", "(B, 3) T"),
    ("U_out", "(B, 3) T: the input applied"),
    ("u_tdc_out", "(B, 3) T: u_TDC at the new state and step"),
    ("e_out", "(B, 3) T: e at the new state (eq. 5, D15)"),
    ("e_dot_out", "(B, 3) T: e_dot (eq. 6, D13)"),
    ("action_out", "(B, 3) T: the action, 0 where it was not finite"),
    ("bad_out", "(B,) bool: diverged, or the action was not finite"),
    ("act_state", "(B, 6) T: the actuator's state (limits r, x; cybership2 n, delta, 0), or null (ideal)"),
    ("act_state_out", "(B, 6) T: the actuator's state after the step, or null (ideal)"),
)

#: the names in order, as episode.py builds its arrays from them
INT_PARAMS = tuple(name for name, _ in INT_TABLE)
FLOAT_PARAMS = tuple((name, size) for name, size, _ in FLOAT_TABLE)
POINTERS = tuple(name for name, _ in POINTER_TABLE)
ENV_POINTERS = tuple(name for name, _ in ENV_POINTER_TABLE)
#: ``fused_abi_names(which)``: which list the kernel reports, and how its entries read
LISTS = {"integer parameters": (0, INT_PARAMS), "float parameters": (1, tuple(f"{n}:{s}" for n, s in FLOAT_PARAMS)),
         "pointers": (2, POINTERS), "env step pointers": (3, ENV_POINTERS)}


class AbiMismatch(OSError):
    """A kernel library whose entry points differ from this table (it is refused)."""


def float_offset(name: str) -> int:
    """Index of float parameter ``name``'s first value in the float array."""
    off = 0
    for n, size in FLOAT_PARAMS:
        if n == name:
            return off
        off += size
    raise KeyError(name)


def kernel_lists(lib) -> dict[str, tuple[str, ...]]:
    """The three name lists the loaded library reports (``fused_abi_names``)."""
    fn = lib.fused_abi_names
    fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_char_p
    return {what: tuple(x for x in fn(which).decode().split(",") if x) for what, (which, _) in LISTS.items()}


def check(lib, path="the kernel library", lists=None) -> None:
    """Raise :class:`AbiMismatch` unless ``lib`` reports :data:`ABI_VERSION` and this table's lists.

    ``lists`` (tests): the table to compare with, in :data:`LISTS`'s form; default this module's.
    """
    got_version = lib.fused_abi_version()
    if got_version != ABI_VERSION:
        raise AbiMismatch(f"{path}: ABI version {got_version}, acship/fused/abi.py has {ABI_VERSION}")
    want = {what: names for what, (_, names) in (lists or LISTS).items()}
    for what, names in kernel_lists(lib).items():
        expected = want[what]
        for i in range(max(len(names), len(expected))):
            k = names[i] if i < len(names) else "(none)"
            t = expected[i] if i < len(expected) else "(none)"
            if k != t:
                raise AbiMismatch(f"{path}: {what} entry {i} is {k!r} in the kernel (csrc/fused.cpp) and "
                                  f"{t!r} in acship/fused/abi.py; the two must list the same entries in the "
                                  "same order")
