"""A whole episode in the fused kernel: the runner's outputs, from one C++ call.

:func:`run_fused` prepares in torch exactly what :class:`acship.runner.Simulation`
prepares (the reference path, the held stochastic Gamma_tilde of every step
from each ship's own stream (D8), the initial weights from each ship's own
streams (D21)), hands them to ``fused_run`` (csrc/fused.cpp), which runs the
control steps for every ship (TDC eq. 17-18, the AC-TDC learner of
acship/learning/fast.py, eq. 53 and the RK4 plant), and assembles a
:class:`acship.runner.RunResult` with the same arrays, per-ship metrics (D31),
aggregate, diverged list and extras as ``simulate(cfg)``.

Divergence is handled as the runner handles it: a diverged ship is frozen
from its divergence step on, its learner too (nothing of it learns on), so its
``weights_final`` are the weights it had when it diverged and its rows of
``W_a2_t`` / ``W_c2_t`` are NaN from that step on, like every other per-step
array.  ``extra["k_global"]`` is the D28 counter after the episode (T more
when learning), to hand to the next episode (``acship train``).

float64 or float32 (``cfg.dtype``: the kernel's double or float instantiation, ``fused_run`` or
``fused_run_f32``), on the CPU only; :func:`fused_supported` says what else it needs.  A float32
run takes its arrays in float32 and gives the eager float32 runner's dtypes back (float32 arrays
and weights, float64 per-ship metrics computed from float32 sums, ``t`` in float64).  In float64
it equals the eager runner to 1e-10; in float32 it follows the eager float32 run (and the float64
one) only to the tolerances of tests/test_fused_f32.py: both round every operation to float32,
but in different orders and with different tanh, sin and cos, and 1500 steps of a closed loop
amplify those last-bit differences (docs/PERFORMANCE.md).
"""

from __future__ import annotations

import ctypes
import math
import sys
import time

import numpy as np
import torch

from ..fused.abi import FLOAT_PARAMS, INT_PARAMS, POINTERS, AbiMismatch  # the kernel's argument lists, described once
from ..fused.abi import check as check_abi
from ..fused.actuation import actuator_values, kernel_actuator, split_records
from ..fused.build import FusedUnavailableWarning, build
from ..learning.fast import fast_path_supported
from ..learning.hdp import initial_networks
from ..learning.rules import learning_rate
from ..logs import get_logger
from ..plant.cybership2 import ShipParams
from ..plant.disturbance import Disturbance
from ..plant.frames import FRAMES
from ..plant.paths import build_path
from .divergence import diverged_ships, divergence_lines
from .metrics import aggregate, per_ship_metrics
from .result import RunResult

#: the D5 frames the kernel knows, in the order of its frame codes (csrc/fused.cpp)
DISTURBANCE_FRAMES = ("paper-eq1", "inertial-force", "body-force")


def kernel_frame(cfg) -> tuple[int | None, str]:
    """(the kernel's code of the run's D5 frame, '') where the kernel has the frame's maths, else (None, why):
    a frame the kernel does not know, or a plugin's frame registered under a built-in name."""
    name = cfg.disturbance.frame
    if name not in DISTURBANCE_FRAMES:
        return None, f"disturbance.frame {name!r} is not one of {DISTURBANCE_FRAMES}"
    cls = FRAMES.get(name)
    if cls.__module__ != "acship.plant.frames":
        return None, f"disturbance.frame {name!r} is a plugin's frame ({cls.__module__}.{cls.__qualname__})"
    return DISTURBANCE_FRAMES.index(name), ""
LOG = get_logger("acship.fused")

METRIC_NAMES = ("rmse", "iae", "max_abs")   # the order of MetricsAccumulator.result
PER_WINDOW = 13      # csrc: M_SQ 0..2, M_IAE 3..5, M_MAX 6..8, M_EFFORT 9, M_TV 10, M_SAT 11, M_TV_APPLIED 12
KINDS = {"tdc": 0, "actdc": 1}
AC_FIELDS = ("u_ac", "J", "e_c", "e_a", "n_critic_steps", "n_actor_steps", "rho_c", "rho_a")
#: per run dtype: its torch and numpy dtypes and the kernel's entry points (run, ships per block,
#: blob values per block).  The parameter arrays (INT_PARAMS, FLOAT_PARAMS, rho) are int64 / float64
#: for both.
KERNELS = {"float64": (torch.float64, np.float64, "fused_run", "fused_block_width", "fused_block_doubles"),
           "float32": (torch.float32, np.float32, "fused_run_f32", "fused_block_width_f32", "fused_block_floats")}


class FusedUnavailable(RuntimeError):
    """run_fused was asked for but the kernel could not be built or loaded."""


def fused_supported(cfg) -> tuple[bool, str]:
    """(True, "") when :func:`run_fused` computes what ``simulate(cfg)`` computes; else (False, why)."""
    if cfg.device != "cpu":
        return False, f"device must be 'cpu', got {cfg.device!r}"
    if cfg.dtype not in KERNELS:
        return False, f"dtype must be one of {tuple(KERNELS)}, got {cfg.dtype!r}"
    if cfg.controller.kind not in KINDS:
        return False, f"controller.kind must be 'tdc' or 'actdc', got {cfg.controller.kind!r}"
    if cfg.sensors.enabled or cfg.estimator.kind != "none":
        return False, "the controller must see the truth (sensors.enabled = false, estimator.kind = 'none')"
    code, why = kernel_frame(cfg)
    if code is None:
        return False, why
    if cfg.controller.kind == "actdc":
        ok, why = fast_path_supported(cfg.controller.learner)
        if not ok:
            return False, why
    a = getattr(cfg, "actuators", None)
    if a is not None and getattr(a, "kind", "ideal") != "ideal":
        ok, why = kernel_actuator(a.kind, actuator_of(cfg)[1])
        if not ok:
            return False, why
    return True, ""


def actuator_of(cfg) -> tuple[str, object]:
    """(kind, parsed Params or None) of the config's actuator (``actuators.kind``, default ``ideal``)."""
    a = getattr(cfg, "actuators", None)
    kind = getattr(a, "kind", "ideal") if a is not None else "ideal"
    if kind == "ideal":
        return kind, None
    from ..plant.actuators import ACTUATORS

    cls = ACTUATORS.get(kind)
    return kind, cls.parse(getattr(a, "params", None) or {})


def _check_abi(lib) -> None:
    """The library's argument lists are abi.py's (build() checks its own; a caller's ``lib`` here)."""
    try:
        check_abi(lib, getattr(lib, "acship_build_info", {}).get("path", "the kernel library"))
    except AbiMismatch as exc:
        raise FusedUnavailable(f"run_fused: {exc}") from None


def actuation_metrics(sat, tv_applied, n_steps, diverged: np.ndarray) -> dict:
    """Per ship, from the kernel's sums per window (``all``, ``after``): the share of control steps in
    saturation and the total variation of the applied input U_app (LOOP step 4); NaN for a diverged ship."""
    out = {}
    for w, tag in ((0, "all"), (1, "after")):
        share = np.asarray(sat[w], dtype=np.float64) / max(n_steps[w], 1)
        tv = np.asarray(tv_applied[w], dtype=np.float64).copy()
        if n_steps[w] == 0:
            share = np.full_like(share, np.nan)
        share[diverged] = np.nan
        tv[diverged] = np.nan
        out[f"saturation_{tag}"], out[f"tv_applied_{tag}"] = share, tv
    return out


def _positions(T: int, every: int):
    """The runner's Recorder rows: states at 0, every, ... and T; inputs at 0, every, ... < T."""
    state_idx = list(range(0, T + 1, every))
    if state_idx[-1] != T:
        state_idx.append(T)
    step_idx = list(range(0, T, every))
    state_pos = np.full(T + 1, -1, dtype=np.int64)
    state_pos[state_idx] = np.arange(len(state_idx))
    step_pos = np.full(T, -1, dtype=np.int64)
    step_pos[step_idx] = np.arange(len(step_idx))
    return state_idx, step_idx, state_pos, step_pos


def _ptr(a) -> int | None:
    return None if a is None else a.ctypes.data


def run_fused(cfg, *, episode: int = 0, weights: dict | None = None, k_global: int = 0, learning: bool = True,
              threads: int | None = None, chunk_steps: int | None = None, progress: bool = False,
              lib=None) -> RunResult:
    """One episode of ``cfg`` in the fused kernel: the RunResult ``simulate(cfg)`` gives (see the module).

    ``episode`` seeds the noise streams (D8) as the runner's; ``weights`` (an export() dict,
    (B, in, out) arrays) and ``k_global`` (D28) continue a learner, as ``acship train`` carries
    them; ``learning=False`` freezes it (``acship evaluate --frozen``); ``threads`` (None: the
    config's, 0: OpenMP's default) only changes the speed; ``chunk_steps`` runs the episode in
    calls of that many control steps (``progress`` shows a bar), with results identical to one call.
    """
    ok, why = fused_supported(cfg)
    if not ok:
        raise ValueError(f"run_fused: {why}")
    lib = lib if lib is not None else build()
    if lib is None:
        raise FusedUnavailable("run_fused: the fused kernel could not be built (see the warning)")
    _check_abi(lib)
    t_start = time.perf_counter()
    B, T, h = cfg.batch, cfg.steps, cfg.sim.dt
    dt, npdt, run_name, width_name, size_name = KERNELS[cfg.dtype]   # the run's dtype: the kernel's scalar type
    item = np.dtype(npdt).itemsize
    c = cfg.controller
    actdc = c.kind == "actdc"

    # ---- what the runner builds in torch: path (D10), noise (D8), plant parameters (D1-D3)
    t = torch.arange(T + 1, dtype=torch.float64) * h
    eta_d, eta_d_dot, eta_d_ddot = (np.ascontiguousarray(x.to(dt).numpy()) for x in build_path(cfg.path).evaluate(t))
    dist = Disturbance(cfg.disturbance, T, h, B, cfg.seed, dt, "cpu", episode)
    g_tilde = dist.stochastic.numpy()              # (T, B, 3), read in place: the kernel takes its strides
    if g_tilde.strides[2] != item:
        g_tilde = np.ascontiguousarray(g_tilde)
    det_mask = np.asarray(dist.det_mask, dtype=np.uint8)
    # parameters in the run's dtype, as the eager runner holds them, handed over in float64 (exactly)
    params = ShipParams.from_config(cfg.plant, dt, "cpu")
    eta0 = (torch.from_numpy(eta_d[0]) + torch.tensor(cfg.initial.offset, dtype=dt)).numpy()   # D11

    # ---- the learner's initial weights, from each ship's own streams (D21), or the caller's
    if actdc:
        lc = c.learner
        actor, critic = initial_networks(lc, B, cfg.seed, dt, "cpu")   # D21, no optimizer built
        if weights is not None:
            actor.load_export("a", weights)
            critic.load_export("c", weights)
        w_init = {**actor.export("a"), **critic.export("c")}
        Wa1 = np.ascontiguousarray(w_init["W_a1"])
        Wc1 = np.ascontiguousarray(w_init["W_c1"])
        Wa2 = np.array(w_init["W_a2"], order="C")                   # in: initial, out: final
        Wc2 = np.array(w_init["W_c2"][:, :, 0], order="C")
        Na, Nc = Wa1.shape[2], Wc1.shape[2]
        mbar = torch.tensor(c.mbar, dtype=dt)
        gain = (1.0 / mbar if lc.gain == "inverse" else mbar).numpy()  # eq. 23, D17
        # D28: rho at control step k; the counter advances once per step while learning
        rho = np.array([learning_rate(k_global + (k if learning else 0), lc.lr_start, lc.lr_decrement,
                                      lc.lr_every, lc.lr_floor) for k in range(T)], dtype=np.float64)
    else:
        lc = None
        Wa1 = Wa2 = Wc1 = Wc2 = None
        Na = Nc = 1
        gain = np.ones(3)
        rho = np.zeros(T)

    # ---- recorded rows (record.every) and the recorded ships' weights
    every = cfg.record.every
    state_idx, step_idx, state_pos, step_pos = _positions(T, every)
    Ts, Tu = len(state_idx), len(step_idx)
    rec_ships = [s for s in cfg.record.ships if s < B] if actdc else []
    uniq = sorted(set(rec_ships))
    wslot = np.full(B, -1, dtype=np.int64)
    for i, s in enumerate(uniq):
        wslot[s] = i
    out = {"eta": np.empty((Ts, B, 3), npdt), "nu": np.empty((Ts, B, 3), npdt)}
    for name in ("U", "gamma", "gamma_tilde", "u_tdc"):
        out[name] = np.empty((Tu, B, 3), npdt)
    if actdc:
        out["u_ac"] = np.empty((Tu, B, 3), npdt)
        for name in AC_FIELDS[1:]:
            out[name] = np.empty((Tu, B), npdt)
    Wa_t = np.empty((Tu, len(uniq), Na, 3), npdt) if actdc else None
    Wc_t = np.empty((Tu, len(uniq), Nc), npdt) if actdc else None
    act_kind, act_params = actuator_of(cfg)
    act_ints, act_floats = actuator_values(act_kind, act_params)
    actuated = act_kind != "ideal"
    if actuated:                                           # LOOP step 4: demand, applied force, flag, commands
        for name in ("tau_demand", "tau_applied", "U_applied"):
            out[name] = np.empty((Tu, B, 3), npdt)
        sat_rows = np.empty((Tu, B), npdt)
        act_rec = np.empty((Tu, B, act_ints["n_act_rec"]), npdt)
    else:
        sat_rows = act_rec = None
    metrics = np.empty((B, 2 * PER_WINDOW), npdt)          # D31 sums in the run's dtype, as MetricsAccumulator
    div_step = np.empty(B, dtype=np.int64)
    reason = np.empty(B, dtype=np.int64)
    div_state = np.zeros((B, 6), npdt)
    k_after = int(math.ceil(cfg.metrics.t_after / h - 1e-9))   # as MetricsAccumulator
    width = getattr(lib, width_name)()
    blob = np.zeros(((B + width - 1) // width) * getattr(lib, size_name)(Na, Nc), npdt)

    # ---- the parameter arrays
    codes = {
        "B": B, "T": T, "k0": 0, "k1": T, "Na": Na, "Nc": Nc, "kind": KINDS[c.kind],
        "velocity": {"difference": 0, "measured": 1}[c.velocity], "tde": {"own": 0, "applied": 1}[c.tde_recursion],
        "frame": kernel_frame(cfg)[0],
        "actor": {"network": 0, "fixed-pd": 1}[lc.actor] if actdc else 0,
        "critic_step": {"nlms": 0, "plain": 1}[lc.critic_step] if actdc else 0,
        "actor_step": {"plain": 0, "nlms": 1}[lc.actor_step] if actdc else 0,
        "actor_gradient": {"exact": 0, "eq47-literal": 1}[lc.actor_gradient] if actdc else 0,
        "learning": int(bool(learning)), "substeps": cfg.sim.substeps,
        "threads": cfg.threads if threads is None else int(threads),
        "n_c": lc.n_c if actdc else 0, "n_a": lc.n_a if actdc else 0, "k_after": k_after,
        "n_weight_ships": len(uniq),
        "g_tilde_stride_k": g_tilde.strides[0] // item, "g_tilde_stride_b": g_tilde.strides[1] // item,
        **act_ints, "env_mode": 0, "env_action_frame": 0,      # the vector env's step only
    }
    ip = np.array([codes[n] for n in INT_PARAMS], dtype=np.int64)
    fvals = {
        "h": h, "position_bound": cfg.sim.position_bound, "velocity_bound": cfg.sim.velocity_bound,
        "mbar": c.mbar, "kp": c.kp, "kd": c.kd, "gain": gain,
        "fixed_gain": lc.fixed_gain if actdc else [0.0] * 3,
        "M": params.M.numpy().ravel(), "Minv": params.Minv.numpy().ravel(), "damping": params.damping.numpy().ravel(),
        "action_scale": lc.action_scale if actdc else 0.0, "nlms_eps": lc.nlms_eps if actdc else 0.0,
        "tol_c": lc.tol_c if actdc else 0.0, "tol_a": lc.tol_a if actdc else 0.0, "zeta": lc.zeta if actdc else 0.0,
        "reward_weight": lc.reward_weight if actdc else 0.0, "deterministic_scale": dist.det_scale,
        "eta0": eta0, "nu0": cfg.initial.nu0, **act_floats, "action_scale_direct": 0.0,
    }
    dp = np.concatenate([np.asarray(fvals[n], dtype=np.float64).reshape(size) for n, size in FLOAT_PARAMS])
    arrays_in = {"eta_d": eta_d, "eta_d_dot": eta_d_dot, "eta_d_ddot": eta_d_ddot, "g_tilde": g_tilde,
                 "det_mask": det_mask, "rho": rho, "state_pos": state_pos, "step_pos": step_pos,
                 "W_a1": Wa1, "W_a2": Wa2, "W_c1": Wc1, "W_c2": Wc2, "wslot": wslot, "W_a_t": Wa_t, "W_c_t": Wc_t,
                 **{n: out.get(n) for n in ("eta", "nu", "U", "gamma", "gamma_tilde", "u_tdc", *AC_FIELDS)},
                 "metrics": metrics, "diverged_step": div_step, "reason": reason,
                 "div_state": div_state, "blob": blob, "tau_demand": out.get("tau_demand"),
                 "tau_applied": out.get("tau_applied"), "saturated": sat_rows, "act_rec": act_rec,
                 "U_applied": out.get("U_applied")}
    ptrs = (ctypes.c_void_p * len(POINTERS))(*[_ptr(arrays_in[n]) for n in POINTERS])

    # ---- run: one call, or chunks of control steps (the kernel carries the state in `blob`)
    kernel = getattr(lib, run_name)
    K = T if not chunk_steps else max(1, int(chunk_steps))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=T, desc=cfg.name, unit="step", delay=2.0, leave=False, file=sys.stderr)
    for k0 in range(0, T, K):
        ip[INT_PARAMS.index("k0")], ip[INT_PARAMS.index("k1")] = k0, min(T, k0 + K)
        rc = kernel(ip.ctypes.data, dp.ctypes.data, ptrs)
        if rc != 0:
            raise RuntimeError(f"{run_name} returned {rc} ({'bad sizes' if rc == -1 else 'out of memory'})")
        if bar is not None:
            bar.update(min(T, k0 + K) - k0)
    if bar is not None:
        bar.close()

    # ---- divergence and the D31 metrics from the kernel's sums, as the eager engine reports them
    diverged_mask, diverged = diverged_ships(div_step, div_state, T, h, cfg.sim.position_bound,
                                             cfg.sim.velocity_bound)
    for line in divergence_lines(diverged):
        LOG.warning(line)
    win = [metrics[:, w * PER_WINDOW:(w + 1) * PER_WINDOW] for w in (0, 1)]
    sums = [np.stack([m[:, lo:hi] for m in win]) for lo, hi in ((0, 3), (3, 6), (6, 9))]
    n_win = [T + 1, max(0, T - k_after + 1)]
    per_ship = per_ship_metrics(*sums, np.stack([m[:, 9] for m in win]), np.stack([m[:, 10] for m in win]),
                                n_win, diverged_mask)
    if actuated:
        per_ship.update(actuation_metrics([m[:, 11] for m in win], [m[:, 12] for m in win],
                                          [T, max(0, T - k_after)], diverged_mask))

    # ---- arrays, in the runner's order
    arrays = dict(out)
    arrays["step_index"] = np.array(state_idx)
    arrays["input_step_index"] = np.array(step_idx)
    arrays["t"] = arrays["step_index"] * h
    arrays["eta_d"] = np.empty((Ts, B, 3), npdt)       # eta_d over ships (a broadcast copy beats repeat)
    arrays["eta_d"][:] = eta_d[arrays["step_index"]][:, None, :]
    arrays["diverged_step"] = np.where(diverged_mask, div_step, -1)
    if actuated:
        arrays["saturated"] = sat_rows                      # 1.0 where cut, 0.0, NaN once diverged (as recorded)
        arrays.update(split_records(act_kind, act_rec))
    extra = {}
    if actdc:
        inv = [uniq.index(s) for s in rec_ships]
        extra_arrays = {"W_a2_t": Wa_t[:, inv], "W_c2_t": Wc_t[:, inv][..., None],
                        "weights_ships": np.asarray(rec_ships, dtype=np.int64)}
        final = {"W_a1": Wa1.copy(), "W_a2": Wa2, "W_c1": Wc1.copy(), "W_c2": Wc2[:, :, None].copy()}
        extra = {"weights_files": {"weights_init.npz": w_init, "weights_final.npz": final},
                 "arrays": extra_arrays, "learner_implementation": "fused",
                 "k_global": int(k_global + (T if learning else 0))}
        arrays.update(extra_arrays)
    wall = time.perf_counter() - t_start
    return RunResult(cfg, arrays, per_ship, aggregate(per_ship), diverged, wall, extra)


__all__ = ["FusedUnavailable", "FusedUnavailableWarning", "fused_supported", "run_fused"]
