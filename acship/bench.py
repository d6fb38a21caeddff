"""``acship bench``: how fast acship simulates, against a per-ship NumPy port (issue 7).

What is timed (case 1, Table 2 budgets, the default `paper` rule):

- TDC and AC-TDC for B ships at once, for every B, dtype and device asked for;
  the AC-TDC learner on its fast exact path (``implementation = auto``) and,
  at one B, on the generic autograd path;
- the same AC-TDC written as a direct port of the paper's MATLAB would be
  (:func:`numpy_port_episode`): one ship at a time, per-ship NumPy arrays,
  the critic loop (D25 `nlms`) and the actor loop (D25 `plain`) iterated
  step by step (D26), the plant's RK4 in NumPy.

Every configuration runs in a fresh Python process, so that its peak memory
is its own: the peak resident set (``VmHWM`` of ``/proc/self/status``; the
process's ``ru_maxrss`` where there is no ``/proc``) and, on CUDA,
``torch.cuda.max_memory_allocated``; on :data:`THREADS` torch thread(s).  A
configuration that would run past the time budget (:data:`BUDGET_S` s) is
stopped there and its episode time extrapolated from the control steps it
took (the table marks it ``~``): on this 2-core CPU a full default set would
otherwise take hours.  The mean inner steps (D26) are those of the control
steps actually run.  ``args.budget`` (0: no limit) and ``args.threads``
(0: torch's default) override the two where the CLI supplies them.

The NumPy port is also a check: :func:`numpy_port_episode` gives the same
trajectory as acship for one ship (tests/test_fast.py), so the speed-up is
between two implementations of the same algorithm.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: seconds one configuration may run before it is stopped and extrapolated
BUDGET_S = 30.0
#: torch intra-op threads per configuration.  One: on this 2-core machine a second OpenMP thread
#: made a B = 1024 AC-TDC step 10 to 40 times slower when other processes shared the cores (the
#: tensors are small; the threads wait on each other), and acship's own tests run on one thread.
THREADS = 1
DEFAULT_BATCHES = (1, 64, 1024, 8192)
CUDA_EXTRA_BATCHES = (65536,)          # the GPU target of issue 7
GENERIC_BATCH = 1024                   # the generic-path target of issue 7
QUICK = dict(batches=(1, 8), duration=0.2, numpy_duration=0.2, numpy_ships=1, generic_batch=8, budget=20.0)
PRESETS = {"tdc": "case1_tdc.toml", "actdc": "case1_actdc.toml"}
DTYPE_NAMES = ("float64", "float32")

# the targets: (label, selector, limit on the episode wall time in s)
TARGETS = [
    ("AC-TDC, B = 1024, float64, cpu: episode <= 20 s", ("actdc", "fast", "cpu", "float64", 1024), 20.0),
    ("AC-TDC, B = 1, float64, cpu: episode <= 3 s", ("actdc", "fast", "cpu", "float64", 1), 3.0),
    ("TDC, B = 1024, float64, cpu: episode <= 2 s", ("tdc", "-", "cpu", "float64", 1024), 2.0),
    ("generic path, B = 1024, float64, cpu: episode <= 120 s", ("actdc", "generic", "cpu", "float64", 1024), 120.0),
    ("AC-TDC, B = 65536, float64, cuda: episode <= 30 s", ("actdc", "fast", "cuda", "float64", 65536), 30.0),
]
SPEEDUP_TARGET = (("actdc", "fast", "cpu", "float64", 1024), 300.0)


def configs_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "research" / "configs"


def bench_config(controller: str, batch: int, dtype: str = "float64", device: str = "cpu",
                 duration: float = 30.0, implementation: str = "auto", record_every: int | None = None,
                 seed: int = 0):
    """The case-1 preset (research/configs/case1_{tdc,actdc}.toml) with the benchmark's settings."""
    from .config import load_config

    if controller not in PRESETS:
        raise ValueError(f"bench controller {controller!r}; allowed: {', '.join(PRESETS)}")
    path = configs_dir() / PRESETS[controller]
    sets = [f"sim.duration={duration!r}", f'dtype="{dtype}"']
    if controller == "actdc":
        sets.append(f'controller.learner.implementation="{implementation}"')
    if record_every is not None:
        sets.append(f"record.every={int(record_every)}")
    return load_config(path, sets, batch=batch, seed=seed, device=device)


# ============================================================================
# Memory: what recording costs, from the array sizes (issue 7, requirement 4)
# ============================================================================

def memory_estimate(cfg) -> dict:
    """Bytes of the arrays a run of ``cfg`` holds at once, from their shapes (no run).

    The runner's recorder preallocates (T' + 1, B, 3) state and (T', B, ...)
    per-step buffers (T' = the samples kept by ``record.every``); the
    disturbance holds its (T, B, 3) held noise for the whole episode; at the
    end the runner adds eta_d repeated over ships.  The learner's own tensors
    and the weights over time (record.ships) are small and left out.
    """
    from .controllers import CONTROLLERS

    B, T, every = cfg.batch, cfg.steps, cfg.record.every
    item = 8 if cfg.dtype == "float64" else 4
    n_state = len(range(0, T + 1, every)) + (0 if T % every == 0 else 1)
    n_step = len(range(0, T, every))
    ctrl = CONTROLLERS[cfg.controller.kind]
    step_fields = {"U": (3,), "gamma": (3,), "gamma_tilde": (3,), **ctrl.record_fields}
    per_step = sum(math.prod(s) for s in step_fields.values())
    rec_state = n_state * B * 6 * item                       # eta, nu
    rec_step = n_step * B * per_step * item
    noise = T * B * 3 * item                                  # Disturbance.stochastic
    noise_setup = 2 * T * B * 3 * 8                           # float64 draws and one temporary, while it is built
    eta_d = n_state * B * 3 * item                            # arrays["eta_d"], at the end
    held = rec_state + rec_step + noise + eta_d
    return {"batch": B, "steps": T, "record_every": every, "dtype": cfg.dtype,
            "recorder_state_bytes": rec_state, "recorder_step_bytes": rec_step,
            "per_step_values": per_step, "noise_bytes": noise, "eta_d_bytes": eta_d,
            "held_bytes": held, "peak_bytes": max(held, noise + noise_setup)}


# ============================================================================
# The per-ship NumPy port (what acship is measured against)
# ============================================================================

def _np_sigma(z):
    """eq. 31 / D19, computed as tanh(z / 2) (the printed quotient overflows for z < -709)."""
    return np.tanh(0.5 * z)


def _np_wrap(x):
    """[-pi, pi) (D15)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


class NumpyPlant:
    """CyberShip II (eq. 1, D1-D5) for one ship, the matrices written out as in the paper."""

    def __init__(self, cfg):
        import torch

        from .plant import ShipParams

        params = ShipParams.from_config(cfg.plant, torch.float64, "cpu")
        self.M = params.M.numpy().copy()
        self.Minv = np.linalg.inv(self.M)
        self.d = params.damping.numpy().copy()            # rows d11, d22, d23, d32, d33 (D3)
        self.frame = cfg.disturbance.frame

    def derivative(self, eta, nu, U, gamma):
        psi = eta[2]
        c, s = math.cos(psi), math.sin(psi)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        M, d = self.M, self.d
        if self.frame == "paper-eq1":
            tau = R.T @ U + M @ (R.T @ gamma)             # D4, D5
        elif self.frame == "inertial-force":
            tau = R.T @ (U + gamma)
        else:
            tau = R.T @ U + gamma
        u, v, r = nu
        C = np.array([[0.0, 0.0, -M[1, 1] * v - M[1, 2] * r],            # D2
                      [0.0, 0.0, M[0, 0] * u],
                      [M[1, 1] * v + M[1, 2] * r, -M[0, 0] * u, 0.0]])
        d11 = d[0, 0] + d[0, 1] * abs(u) + d[0, 2] * u * u                # D3 / eq. 52
        d22, d23, d32, d33 = (d[i, 0] + d[i, 1] * abs(v) + d[i, 2] * abs(r) for i in range(1, 5))
        D = np.array([[d11, 0.0, 0.0], [0.0, d22, d23], [0.0, d32, d33]])
        nu_dot = self.Minv @ (tau - C @ nu - D @ nu)                      # eq. 1
        return R @ nu, nu_dot

    def rk4(self, eta, nu, U, gamma, h):
        """Classical RK4 over one control step, U and Gamma held (D6)."""
        k1e, k1n = self.derivative(eta, nu, U, gamma)
        k2e, k2n = self.derivative(eta + 0.5 * h * k1e, nu + 0.5 * h * k1n, U, gamma)
        k3e, k3n = self.derivative(eta + 0.5 * h * k2e, nu + 0.5 * h * k2n, U, gamma)
        k4e, k4n = self.derivative(eta + h * k3e, nu + h * k3n, U, gamma)
        return (eta + (h / 6.0) * (k1e + 2.0 * (k2e + k3e) + k4e),
                nu + (h / 6.0) * (k1n + 2.0 * (k2n + k3n) + k4n))


def _check_port_config(cfg) -> None:
    c, lc = cfg.controller, cfg.controller.learner
    need = {"controller.kind": (c.kind, "actdc"), "controller.velocity": (c.velocity, "difference"),
            "controller.tde_recursion": (c.tde_recursion, "own"), "controller.learner.rule": (lc.rule, "paper"),
            "controller.learner.critic_target": (lc.critic_target, "hdp"),
            "controller.learner.actor_step": (lc.actor_step, "plain"),
            "controller.learner.actor": (lc.actor, "network"), "controller.learner.bias": (lc.bias, False),
            "controller.learner.weight_renorm": (lc.weight_renorm, False), "sim.substeps": (cfg.sim.substeps, 1),
            "sensors.enabled": (cfg.sensors.enabled, False), "estimator.kind": (cfg.estimator.kind, "none")}
    for key, (have, want) in need.items():
        if have != want:
            raise ValueError(f"the NumPy port implements {key} = {want!r} only; the config has {have!r}")
    if len(lc.actor_hidden) != 1 or len(lc.critic_hidden) != 1:
        raise ValueError("the NumPy port implements one hidden layer per network (controller.learner.*_hidden)")


def numpy_port_inputs(cfg, ships: int, steps: int | None = None) -> dict:
    """What the port takes from acship as data: the reference path, the held noise and the
    initial weights of ``ships`` ships (each ship's own seeded streams, D8, D21)."""
    import torch

    from .disturbance import Disturbance
    from .learner import build_learner
    from .paths import build_path

    T = cfg.steps if steps is None else steps
    h = cfg.sim.dt
    t = torch.arange(T + 1, dtype=torch.float64) * h
    ref = [x.numpy().copy() for x in build_path(cfg.path).evaluate(t)]
    dist = Disturbance(cfg.disturbance, cfg.steps, h, ships, cfg.seed, torch.float64, "cpu")
    weights = build_learner(cfg.controller.learner, ships, cfg.seed, torch.float64, "cpu").export()
    return {"eta_d": ref[0], "eta_d_dot": ref[1], "eta_d_ddot": ref[2], "steps": T,
            "gamma_tilde": dist.stochastic.numpy()[:T].copy(), "weights": weights}


def numpy_port_episode(cfg, inputs: dict, ship: int = 0, stop_at: float | None = None) -> dict:
    """One ship's AC-TDC episode, written as a direct port of the paper's algorithm would be.

    Per control step (D27): TDC (eq. 17-18, D13 difference, D14, D15, D16 own);
    q = [omega(t-h), omega(t)] (D18); u_AC = actor(q) (eq. 41-44); r (eq. 24);
    the critic loop (eq. 29, D23 hdp: target held, J(c(t-h)) recomputed every
    step; D25 nlms or plain; D26); the actor loop (eq. 45-48, D24, D25 plain;
    D26); U = u_TDC + Mbar^-1 u_AC (eq. 23, D17); the plant by RK4 (D6).
    ``stop_at``: a perf_counter time after which the episode ends early (the
    benchmark's budget); the result says how many steps were run.
    """
    _check_port_config(cfg)
    c, lc = cfg.controller, cfg.controller.learner
    h, T = cfg.sim.dt, inputs["steps"]
    mbar, kp, kd = (np.asarray(x, dtype=np.float64) for x in (c.mbar, c.kp, c.kd))
    gain = 1.0 / mbar if lc.gain == "inverse" else mbar
    scale, exact, nlms_c = lc.action_scale, lc.actor_gradient == "exact", lc.critic_step == "nlms"
    plant = NumpyPlant(cfg)
    W = {k: v[ship].copy() for k, v in inputs["weights"].items()}
    Wa1, Wa2, Wc1, Wc2 = W["W_a1"], W["W_a2"], W["W_c1"], W["W_c2"]
    eta_d, eta_d_dot, eta_d_ddot = inputs["eta_d"], inputs["eta_d_dot"], inputs["eta_d_ddot"]
    g_tilde = inputs["gamma_tilde"][:, ship]
    dwin = [(int(round(t0 / h)), int(round(t1 / h))) for t0, t1 in cfg.disturbance.deterministic_windows]
    d_scale = cfg.disturbance.deterministic_scale

    eta = eta_d[0] + np.asarray(cfg.initial.offset, dtype=np.float64)
    nu = np.asarray(cfg.initial.nu0, dtype=np.float64).copy()
    eta_1 = eta_2 = None
    u_prev = np.zeros(3)                       # D14
    omega_prev, c_prev = None, None
    out = {n: [] for n in ("U", "u_ac", "u_tdc", "J", "e_c", "e_a", "n_c", "n_a")}
    etas = [eta.copy()]
    k_run = T
    for k in range(T):
        # ---- TDC, eq. 17-18
        if eta_1 is None:
            eta_1 = eta_2 = eta
        eta_dot = (eta - eta_1) / h                                      # D13
        e = eta_d[k] - eta
        e[2] = _np_wrap(e[2])                                            # D15
        e_dot = eta_d_dot[k] - eta_dot
        eta_ddot_prev = (eta - 2.0 * eta_1 + eta_2) / (h * h)            # eq. 18
        u_tdc = u_prev - mbar * eta_ddot_prev + mbar * (eta_d_ddot[k] + kd * e_dot + kp * e)   # eq. 17
        # ---- AC, D18, D27
        omega = np.array([e[0], e_dot[0], e[1], e_dot[1], e[2], e_dot[2]])
        if omega_prev is None:
            omega_prev = omega
        q = np.concatenate([omega_prev, omega])
        rho = max(lc.lr_floor, lc.lr_start - lc.lr_decrement * (k // lc.lr_every))   # D28
        h_a = _np_sigma(q @ Wa1)                                         # eq. 41-42
        u_ac = scale * _np_sigma(h_a @ Wa2)                              # eq. 43-44, D17
        r = lc.reward_weight * (q @ q + u_ac @ u_ac)                     # eq. 24, D22
        n_c, e_c = 0, 0.0
        if c_prev is not None and lc.n_c > 0:
            c_now = np.concatenate([q, u_ac])
            target = lc.zeta * (_np_sigma(c_now @ Wc1) @ Wc2)[0] + r     # eq. 29, held (D23 hdp)
            for i in range(lc.n_c):
                phi = _np_sigma(c_prev @ Wc1)                            # eq. 32-33 at c(t-h)
                err = target - (phi @ Wc2)[0]                            # e_c, eq. 29
                if i == 0:
                    e_c = err
                if 0.5 * err * err <= lc.tol_c:                          # D26
                    break
                grad = -phi[:, None]                                     # d e_c / d W_c2 (eq. 35)
                if nlms_c:
                    Wc2 -= rho * err * grad / (lc.nlms_eps + np.sum(grad * grad))   # D25 nlms
                else:
                    Wc2 -= rho * err * grad                              # D25 plain (eq. 39)
                n_c += 1
        n_a, e_a = 0, None
        if lc.n_a > 0:
            for i in range(lc.n_a):
                h_a = _np_sigma(q @ Wa1)
                a = _np_sigma(h_a @ Wa2)
                cc = np.concatenate([q, scale * a])
                th = _np_sigma(cc @ Wc1)
                J = th @ Wc2[:, 0]                                       # e_a = J - O_d, O_d = 0 (eq. 45)
                if i == 0:
                    e_a = J
                if 0.5 * J * J <= lc.tol_a:                              # D26
                    break
                alpha = 0.5 * (1.0 - th * th) * Wc1[12:, :]              # alpha_jk, eq. 48 (as (3, Nc))
                dJ_du = alpha @ Wc2[:, 0]
                dgam = dJ_du * scale * (0.5 * (1.0 - a * a) if exact else 1.0)   # D24
                grad = np.outer(h_a, dgam)                               # eq. 46-47
                Wa2 -= rho * J * grad                                    # D25 plain
                n_a += 1
        h_a = _np_sigma(q @ Wa1)
        u_ac = scale * _np_sigma(h_a @ Wa2)                              # with the updated actor (D27)
        c_prev = np.concatenate([q, u_ac])
        J = (_np_sigma(c_prev @ Wc1) @ Wc2)[0]
        if e_a is None:
            e_a = J
        U = u_tdc + gain * u_ac                                          # eq. 23
        u_prev = u_tdc                                                   # D16 own
        eta_2, eta_1 = eta_1, eta
        omega_prev = omega
        # ---- disturbance (D6-D8) and plant
        gamma = g_tilde[k].copy()
        if d_scale > 0 and any(a0 <= k < a1 for a0, a1 in dwin):
            uu, vv, rr = nu
            st = 0.01 * math.sin(k * h)
            gamma += d_scale * np.array([0.1 * vv ** 3 + 0.06 * uu + st, uu * rr + 0.1 * uu + st,
                                         0.4 * uu * rr + vv * vv + st])   # eq. 53
        eta, nu = plant.rk4(eta, nu, U, gamma, h)
        etas.append(eta.copy())
        for name, val in (("U", U), ("u_ac", u_ac), ("u_tdc", u_tdc), ("J", J), ("e_c", e_c), ("e_a", e_a),
                          ("n_c", n_c), ("n_a", n_a)):
            out[name].append(val)
        if stop_at is not None and time.perf_counter() > stop_at:
            k_run = k + 1
            break
    res = {n: np.asarray(v) for n, v in out.items()}
    res["eta"] = np.asarray(etas)
    res["steps_run"] = k_run
    res["weights"] = {"W_a1": Wa1, "W_a2": Wa2, "W_c1": Wc1, "W_c2": Wc2}
    return res


# ============================================================================
# One configuration, in a fresh process
# ============================================================================

def _proc_status_kib(field: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _peak_rss_mib() -> float:
    kib = _proc_status_kib("VmHWM")
    if kib is None:
        import resource

        r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        kib = r // 1024 if sys.platform == "darwin" else r
    return kib / 1024.0


def _rss_mib() -> float | None:
    kib = _proc_status_kib("VmRSS")
    return None if kib is None else kib / 1024.0


class _Budget(Exception):
    pass


class _Stopwatch:
    """The runner's per-step log hook (``simulate(cfg, log=...)``), used as a stopwatch.

    It notes the time of control step 0 and of the last step, sums the inner
    steps the learner reports (on the device, no sync), and stops the run
    once the budget is spent.
    """

    def __init__(self, budget, sync, t_start):
        self.budget, self.sync, self.t_start = budget, sync, t_start
        self.t_first = self.t_last = None
        self.k_last = -1
        self.nc = self.na = None

    def step(self, k, e, U, info):
        if k == 0:
            self.sync()
            self.t_first = time.perf_counter()
        if "n_critic_steps" in info:
            nc, na = info["n_critic_steps"].sum(), info["n_actor_steps"].sum()
            self.nc = nc if self.nc is None else self.nc + nc
            self.na = na if self.na is None else self.na + na
        self.k_last = k
        now = time.perf_counter()
        self.t_last = now
        if self.budget and k > 0 and now - self.t_start > self.budget:
            self.sync()
            self.t_last = time.perf_counter()
            raise _Budget


def _timed_run(cfg, budget, sync) -> dict:
    """One simulate(cfg), timed by the stopwatch; stopped once ``budget`` s are spent."""
    from .runner import simulate

    T = cfg.steps
    t0 = time.perf_counter()
    sw = _Stopwatch(budget, sync, t0)
    complete, impl = True, "-"
    try:
        res = simulate(cfg, log=sw)
        impl = res.extra.get("learner_implementation", "-")
    except _Budget:
        complete = False
    sync()
    t_end = time.perf_counter()
    k_done = sw.k_last if not complete else T - 1    # steps between the first and the last stopwatch call
    step_s = (sw.t_last - sw.t_first) / max(k_done, 1)
    if complete:
        episode_s, steps_run = t_end - t0, T
    else:
        setup_s = max(sw.t_first - t0 - step_s, 0.0)   # set-up, less control step 0 itself
        episode_s, steps_run = setup_s + T * step_s, sw.k_last
    n_rec = max(sw.k_last + 1, 1) * cfg.batch
    return {"complete": complete, "implementation": impl, "wall_s": t_end - t0, "episode_s": episode_s,
            "steps_run": steps_run, "step_s": step_s,
            "mean_critic_steps": None if sw.nc is None else float(sw.nc) / n_rec,
            "mean_actor_steps": None if sw.na is None else float(sw.na) / n_rec}


def run_one(spec: dict) -> dict:
    """Time one configuration in this process; ``spec`` as built by :func:`_specs`."""
    if spec["controller"] == "numpy":
        return _run_numpy(spec)
    import torch

    from .metrics import t_quantile
    from .runner import simulate

    if spec.get("threads"):
        torch.set_num_threads(int(spec["threads"]))
    args = (spec["controller"], spec["batch"], spec["dtype"], spec["device"])
    extra = (spec.get("implementation", "auto"), spec.get("record_every"))
    cfg = bench_config(*args, spec["duration"], *extra)
    cuda = spec["device"] == "cuda"
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    # one-off costs a Monte Carlo study pays once per process stay off the clock: lazy imports
    # (scipy.stats for the t interval) and first-call kernel set-up (a two-step warm-up run)
    t_quantile(0.975, 3)
    simulate(bench_config(*args, 2 * cfg.sim.dt, *extra))
    sync()
    if spec.get("recording_share"):
        return _recording_share(spec, cfg, sync)
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    rss0 = _rss_mib()
    r = _timed_run(cfg, spec.get("budget"), sync)
    impl = r["implementation"]
    if impl == "-" and spec["controller"] == "actdc":
        from .learner.fast import fast_path_supported

        lc = cfg.controller.learner
        impl = "fast" if lc.implementation == "fast" or (lc.implementation == "auto"
                                                        and fast_path_supported(lc)[0]) else "generic"
    T, B = cfg.steps, cfg.batch
    row = {"kind": "run", "controller": spec["controller"], "implementation": impl, "device": spec["device"],
           "dtype": spec["dtype"], "batch": B, "duration_s": cfg.sim.duration, "steps": T,
           "steps_run": r["steps_run"], "complete": r["complete"], "wall_s": r["wall_s"],
           "episode_s": r["episode_s"], "step_ms": 1e3 * r["step_s"], "ship_steps_per_s": B * T / r["episode_s"],
           "peak_rss_mib": _peak_rss_mib(), "rss_before_mib": rss0,
           "mean_critic_steps": r["mean_critic_steps"], "mean_actor_steps": r["mean_actor_steps"],
           "threads": torch.get_num_threads(), "record_every": cfg.record.every, "label": spec.get("label", "")}
    if cuda:
        row["cuda_peak_mib"] = torch.cuda.max_memory_allocated() / 2 ** 20
        row["cuda_device"] = torch.cuda.get_device_name()
    return row


def _recording_share(spec, cfg, sync) -> dict:
    """What default recording costs: record.every = 1 against keeping only the first and last
    samples, alternated in one process (on, off, on, off; the faster of each), so that the load
    of a shared machine falls on both alike."""
    import dataclasses

    off_cfg = dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, every=cfg.steps))
    budget = spec.get("budget")
    each = None if not budget else budget / 4
    best = {"on": None, "off": None}
    for which in ("on", "off", "on", "off"):
        r = _timed_run(cfg if which == "on" else off_cfg, each, sync)
        if best[which] is None or r["episode_s"] < best[which]["episode_s"]:
            best[which] = r
    on, off = best["on"], best["off"]
    return {"kind": "recording_share", "controller": spec["controller"], "device": spec["device"],
            "dtype": spec["dtype"], "batch": cfg.batch, "steps": cfg.steps, "with_s": on["episode_s"],
            "without_s": off["episode_s"], "share": 1.0 - off["episode_s"] / on["episode_s"],
            "complete": on["complete"] and off["complete"], "steps_run": min(on["steps_run"], off["steps_run"])}


def _run_numpy(spec: dict) -> dict:
    from .config import load_config

    cfg = load_config(configs_dir() / PRESETS["actdc"], [f"sim.duration={spec['duration']!r}"])
    ships, T = spec["batch"], cfg.steps
    inputs = numpy_port_inputs(cfg, ships)
    budget = spec.get("budget")
    t0 = time.perf_counter()
    steps, nc, na = 0, 0, 0
    for s in range(ships):
        stop = None if not budget else t0 + budget
        r = numpy_port_episode(cfg, inputs, s, stop_at=stop)
        steps += r["steps_run"]
        nc += int(r["n_c"].sum())
        na += int(r["n_a"].sum())
        if budget and time.perf_counter() - t0 > budget:
            break
    wall = time.perf_counter() - t0
    step_s = wall / steps                      # per ship-step
    return {"kind": "run", "controller": "numpy", "implementation": "numpy-port", "device": "cpu",
            "dtype": "float64", "batch": 1, "ships_run": s + 1, "duration_s": cfg.sim.duration, "steps": T,
            "steps_run": steps, "complete": steps == ships * T, "wall_s": wall, "episode_s": step_s * T,
            "step_ms": 1e3 * step_s, "ship_steps_per_s": 1.0 / step_s, "peak_rss_mib": _peak_rss_mib(),
            "rss_before_mib": None, "mean_critic_steps": nc / steps, "mean_actor_steps": na / steps,
            "threads": spec.get("threads") or 1, "record_every": None, "label": "per-ship NumPy port"}


def _worker_main(argv: list[str]) -> int:
    spec = json.loads(argv[0])
    row = run_one(spec)
    print("ACSHIP_BENCH_ROW " + json.dumps(row), flush=True)
    return 0


def _run_subprocess(spec: dict) -> dict:
    root = str(Path(__file__).resolve().parent.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    if spec.get("threads"):
        env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = str(spec["threads"])
    budget = spec.get("budget")
    timeout = None if not budget else 4 * budget + 300
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    try:
        p = subprocess.run([sys.executable, "-m", "acship.bench", json.dumps(spec)], cwd=root, env=env,
                           capture_output=True, text=True, timeout=timeout)
        out, err, rc = p.stdout, p.stderr, p.returncode
    except subprocess.TimeoutExpired:
        out, err, rc = "", f"timed out after {timeout} s", -1
    rows = [line[len("ACSHIP_BENCH_ROW "):] for line in out.splitlines() if line.startswith("ACSHIP_BENCH_ROW ")]
    if rc != 0 or not rows:
        tail = (err.strip().splitlines() or ["no output"])[-1]
        row = {"kind": "recording_share" if spec.get("recording_share") else "run",
               **{k: spec.get(k) for k in ("controller", "device", "dtype", "batch")},
               "implementation": spec.get("implementation", "-"), "error": tail}
    else:
        row = json.loads(rows[-1])
    row["load_avg_1min_before"] = load0
    row["load_avg_1min_after"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return row


# ============================================================================
# The command
# ============================================================================

def _parse_list(text, name, conv, allowed=None):
    try:
        vals = [conv(x.strip()) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--{name}: {text!r} is not a comma-separated list"
                         + (f" of {', '.join(allowed)}" if allowed else " of integers")) from None
    if not vals:
        raise ValueError(f"--{name}: empty list")
    if allowed:
        bad = [v for v in vals if v not in allowed]
        if bad:
            raise ValueError(f"--{name}: {bad[0]!r} is not allowed; allowed values: {', '.join(allowed)}")
    return vals


def _specs(args) -> list[dict]:
    import torch

    quick = bool(getattr(args, "quick", False))
    budget = getattr(args, "budget", None)
    if budget is None:
        budget = QUICK["budget"] if quick else BUDGET_S
    budget = None if budget <= 0 else float(budget)
    threads = getattr(args, "threads", None)
    threads = THREADS if threads is None else int(threads)
    if threads < 0:
        raise ValueError(f"--threads: must be >= 0 (0 = torch's default), got {threads}")
    duration = QUICK["duration"] if quick else float(args.duration)
    if duration <= 0:
        raise ValueError(f"--duration: must be > 0, got {duration}")
    devices = _parse_list(args.devices or ("cpu,cuda" if torch.cuda.is_available() else "cpu"), "devices", str,
                          ("cpu", "cuda"))
    if "cuda" in devices and not torch.cuda.is_available():
        raise ValueError("--devices: 'cuda' was asked for but torch sees no CUDA device; allowed here: cpu")
    dtypes = _parse_list(args.dtypes, "dtypes", str, DTYPE_NAMES)
    given = args.batches is not None
    if given:
        batches = _parse_list(args.batches, "batches", int)
        if any(b < 1 for b in batches):
            raise ValueError(f"--batches: every B must be >= 1, got {args.batches!r}")
    else:
        batches = list(QUICK["batches"] if quick else DEFAULT_BATCHES)
    generic_b = max(batches) if given else (QUICK["generic_batch"] if quick else GENERIC_BATCH)
    ships = QUICK["numpy_ships"] if quick and args.numpy_ships == 2 else int(args.numpy_ships)
    specs = []
    for dev in devices:
        dev_batches = list(batches) + ([b for b in CUDA_EXTRA_BATCHES if b not in batches]
                                       if dev == "cuda" and not given and not quick else [])
        for dt in dtypes:
            for ctrl in ("tdc", "actdc"):
                for b in dev_batches:
                    specs.append(dict(controller=ctrl, batch=b, dtype=dt, device=dev, duration=duration,
                                      budget=budget))
        specs.append(dict(controller="actdc", implementation="generic", batch=generic_b, dtype="float64",
                          device=dev, duration=duration, budget=budget, label="generic autograd path"))
        if not quick:  # what recording costs: with and without, alternated in one process
            for ctrl in ("tdc", "actdc"):
                specs.append(dict(controller=ctrl, batch=generic_b, dtype="float64", device=dev,
                                  duration=duration, budget=budget, recording_share=True))
    if ships > 0:
        np_dur = QUICK["numpy_duration"] if quick else duration
        specs.append(dict(controller="numpy", batch=ships, dtype="float64", device="cpu", duration=np_dur,
                          budget=budget))
    for s in specs:
        s["threads"] = threads
    return specs


def machine_info() -> dict:
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {"kind": "meta", "cpu": cpu, "cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "platform": platform.platform(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "load_avg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
            "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None}
    return info


HEADER = (f"{'controller':<10} {'path':<8} {'device':<6} {'dtype':<8} {'B':>6} {'rec':>4} {'episode s':>10} "
          f"{'ship-steps/s':>13} {'x NumPy':>8} {'peak MiB':>9} {'critic':>7} {'actor':>6} {'load':>5}")


def _fmt(row: dict, numpy_rate: float | None) -> str:
    if "error" in row:
        return (f"{row.get('controller', '?'):<10} {row.get('implementation', '-'):<8} {row.get('device', '?'):<6} "
                f"{row.get('dtype', '?'):<8} {row.get('batch', 0):>6}  error: {row['error']}")
    mark = " " if row["complete"] else "~"
    speed = row["ship_steps_per_s"]
    ratio = "" if not numpy_rate or row["controller"] != "actdc" else f"{speed / numpy_rate:.3g}x"
    mem = row.get("cuda_peak_mib", row["peak_rss_mib"])

    def steps(v):
        return "-" if v is None else f"{v:.1f}"
    load = row.get("load_avg_1min_after")
    b = row["batch"] if row["controller"] != "numpy" else f"{row['ships_run']}x1"
    rec = row.get("record_every")
    rec = "-" if rec is None else ("off" if rec >= row["steps"] else str(rec))
    return (f"{row['controller']:<10} {row['implementation'][:8]:<8} {row['device']:<6} {row['dtype']:<8} "
            f"{b:>6} {rec:>4} {mark}{row['episode_s']:>9.2f} {speed:>13.4g} {ratio:>8} {mem:>9.0f} "
            f"{steps(row['mean_critic_steps']):>7} {steps(row['mean_actor_steps']):>6} "
            f"{'' if load is None else f'{load:.1f}':>5}")


def _select(rows, key, record_every=1):
    ctrl, impl, dev, dt, b = key
    for r in rows:
        if "error" in r or r.get("record_every") != record_every:
            continue
        if (r["controller"], r["device"], r["dtype"], r["batch"]) == (ctrl, dev, dt, b) and \
                (impl == "-" or r["implementation"] == impl):
            return r
    return None


def targets_report(rows: list[dict]) -> list[dict]:
    """The issue's targets, each met, missed (by what factor) or not measured."""
    out = []
    np_row = next((r for r in rows if r.get("controller") == "numpy" and "error" not in r), None)
    for label, key, limit in TARGETS:
        r = _select(rows, key)
        if r is None:
            out.append({"target": label, "status": "not measured"})
            continue
        v = r["episode_s"]
        out.append({"target": label, "measured_s": v, "status": "met" if v <= limit else "missed",
                    "factor": v / limit, "extrapolated": not r["complete"]})
    key, need = SPEEDUP_TARGET
    r = _select(rows, key)
    label = f"AC-TDC, B = 1024, float64, cpu: >= {need:.0f}x the NumPy port's ship-steps/s"
    if r is None or np_row is None:
        out.append({"target": label, "status": "not measured"})
    else:
        ratio = r["ship_steps_per_s"] / np_row["ship_steps_per_s"]
        out.append({"target": label, "measured_ratio": ratio, "status": "met" if ratio >= need else "missed",
                    "factor": need / ratio, "extrapolated": not (r["complete"] and np_row["complete"])})
    return out


def cmd_bench(args) -> int:
    specs = _specs(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = machine_info()
    meta["args"] = {k: getattr(args, k, None) for k in ("batches", "dtypes", "devices", "duration", "quick",
                                                        "numpy_ships", "budget", "threads")}
    budget = specs[0].get("budget") if specs else None
    meta["budget_s"] = budget
    threads = specs[0]["threads"] if specs else 0
    print(f"acship bench: {meta['cpu']}, {meta['cpus']} CPUs, torch {meta['torch']}, "
          f"{threads or meta['torch_threads']} torch thread(s) per run"
          + (f", CUDA {meta['cuda']}" if meta["cuda"] else ""))
    if meta["load_avg"] is not None:
        la = meta["load_avg"]
        print(f"  load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}"
              + ("  (the machine is busy: timings are noisy)" if la[0] > 0.5 * (meta["cpus"] or 1) else ""))
    print(f"  {len(specs)} configurations, case 1, {specs[0]['duration'] if specs else 0:g} s episodes; each in its "
          f"own process" + (f"; stopped after {budget:g} s and extrapolated (~)" if budget else ""))
    rows = []
    with open(out, "w") as f:
        f.write(json.dumps(meta) + "\n")
        est = memory_estimate(bench_config("actdc", 8192, "float64", "cpu", 30.0))
        est["kind"] = "memory_estimate"
        f.write(json.dumps(est) + "\n")
        f.flush()
        # the NumPy port first, so every later row can show its ratio
        order = [s for s in specs if s["controller"] == "numpy"] + [s for s in specs if s["controller"] != "numpy"]
        np_rate = None
        print(HEADER)
        shares = []
        for spec in order:
            row = _run_subprocess(spec)
            if row.get("kind") == "recording_share":
                shares.append(row)
                f.write(json.dumps(row) + "\n")
                continue
            rows.append(row)
            if row.get("controller") == "numpy" and "error" not in row:
                np_rate = row["ship_steps_per_s"]
            if np_rate and row.get("controller") == "actdc" and "error" not in row:
                row["speedup_vs_numpy"] = row["ship_steps_per_s"] / np_rate
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(_fmt(row, np_rate), flush=True)
        tg = targets_report(rows)
        for t in tg:
            f.write(json.dumps({"kind": "target", **t}) + "\n")
    print("  episode s: wall time of one episode of B ships (~: extrapolated from the steps run in the budget); "
          "critic/actor: mean inner steps per control step (D26); x NumPy: ship-steps/s over the per-ship "
          "NumPy port's")
    print(f"  recording at B = 8192, float64, record.every = 1: about {est['held_bytes'] / 2 ** 30:.2f} GiB "
          "of arrays (estimate from their sizes)")
    for sh in shares:
        if "error" in sh:
            print(f"  recording share, {sh.get('controller')}: error: {sh['error']}")
            continue
        print(f"  recording share, {sh['controller']}, B = {sh['batch']}, {sh['device']}: "
              f"{100 * sh['share']:.1f}% of the episode ({sh['with_s']:.2f} s with record.every = 1, "
              f"{sh['without_s']:.2f} s keeping only the first and last samples"
              + ("" if sh["complete"] else "; extrapolated") + ")")
    for t in tg:
        if t["status"] == "not measured":
            print(f"  target {t['target']}: not measured")
        else:
            val = f"{t['measured_s']:.2f} s" if "measured_s" in t else f"{t['measured_ratio']:.0f}x"
            how = "met" if t["status"] == "met" else f"missed by {t['factor']:.1f}x"
            print(f"  target {t['target']}: {val}{' (extrapolated)' if t['extrapolated'] else ''}: {how}")
    print(f"acship bench: {len(rows)} rows -> {out}")
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":  # a worker: python -m acship.bench SPEC_JSON
    sys.exit(_worker_main(sys.argv[1:]))
