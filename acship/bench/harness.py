"""``acship bench``: how fast acship simulates, against a per-ship NumPy port.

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
import subprocess
import sys
import time
from pathlib import Path

from .numpy_port import numpy_port_episode, numpy_port_inputs  # noqa: F401  (re-exported)

#: seconds one configuration may run before it is stopped and extrapolated
BUDGET_S = 30.0
#: torch intra-op threads per configuration.  One: on this 2-core machine a second OpenMP thread
#: made a B = 1024 AC-TDC step 10 to 40 times slower when other processes shared the cores (the
#: tensors are small; the threads wait on each other), and acship's own tests run on one thread.
THREADS = 1
DEFAULT_BATCHES = (1, 64, 1024, 8192)
CUDA_EXTRA_BATCHES = (65536,)          # the GPU target (docs/PERFORMANCE.md)
GENERIC_BATCH = 1024                   # the generic-path target (docs/PERFORMANCE.md)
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
# the fused kernel (whole control steps compiled), ratios to the NumPy port in the same run
TARGETS += [("TDC, B = 1024, float64, cpu, fused: episode <= 1 s", ("tdc", "fused", "cpu", "float64", 1024), 1.0)]
FUSED_SPEEDUP_TARGETS = [(("actdc", "fused", "cpu", "float64", b), need) for b, need in ((1, 5.0), (64, 200.0),
                                                                                       (1024, 1000.0))]


def configs_dir() -> Path:
    """The packaged presets (package data: found from any directory, editable install or not)."""
    from ..config import preset_path

    return preset_path("case1_tdc").parent


def bench_config(controller: str, batch: int, dtype: str = "float64", device: str = "cpu",
                 duration: float = 30.0, implementation: str = "auto", record_every: int | None = None,
                 seed: int = 0):
    """The case-1 preset (research/configs/case1_{tdc,actdc}.toml) with the benchmark's settings."""
    from ..config import load_config

    if controller not in PRESETS:
        raise ValueError(f"bench controller {controller!r}; allowed: {', '.join(PRESETS)}")
    path = configs_dir() / PRESETS[controller]
    sets = [f"sim.duration={duration!r}", f'dtype="{dtype}"']
    if implementation == "fused":   # the kernel is the engine's backend; its learner is the fast closed forms
        sets.append('engine="fused"')
        implementation = "fast"
    if controller == "actdc":
        sets.append(f'controller.learner.implementation="{implementation}"')
    if record_every is not None:
        sets.append(f"record.every={int(record_every)}")
    return load_config(path, sets, batch=batch, seed=seed, device=device)


# ============================================================================
# Memory: what recording costs, from the array sizes
# ============================================================================

def memory_estimate(cfg) -> dict:
    """Bytes of the arrays a run of ``cfg`` holds at once, from their shapes (no run).

    The runner's recorder preallocates (T' + 1, B, 3) state and (T', B, ...)
    per-step buffers (T' = the samples kept by ``record.every``); the
    disturbance holds its (T, B, 3) held noise for the whole episode; at the
    end the runner adds the path eta_d, once (a view over ships).  The learner's own tensors
    and the weights over time (record.ships) are small and left out.
    """
    from ..control import CONTROLLERS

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
    eta_d = n_state * 3 * item                                # arrays["eta_d"]: one (S, 3) path, broadcast
    held = rec_state + rec_step + noise + eta_d
    return {"batch": B, "steps": T, "record_every": every, "dtype": cfg.dtype,
            "recorder_state_bytes": rec_state, "recorder_step_bytes": rec_step,
            "per_step_values": per_step, "noise_bytes": noise, "eta_d_bytes": eta_d,
            "held_bytes": held, "peak_bytes": max(held, noise + noise_setup)}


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
    from ..engine.runner import simulate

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


def _run_fused(spec: dict) -> dict:
    """One episode in the fused kernel, its build timed apart: compile (or cache load)
    first, a short warm-up run, then the timed episode on ``fused_threads`` OpenMP threads."""
    import numpy as np

    from ..engine.backend import choose_backend
    from ..engine.fused_backend import run_fused
    from ..fused.build import build_summary

    dtype = spec.get("dtype", "float64")
    cfg = bench_config(spec["controller"], spec["batch"], dtype, "cpu", spec["duration"], "fused",
                       spec.get("record_every"))
    t0 = time.perf_counter()
    lib = choose_backend(cfg).lib   # engine = "fused": the kernel, or a ConfigError naming why not
    build_s = time.perf_counter() - t0
    threads = int(spec.get("fused_threads") or spec.get("threads") or 1)
    run_fused(bench_config(spec["controller"], spec["batch"], dtype, "cpu", 2 * cfg.sim.dt, "fused"), lib=lib,
              threads=threads)
    rss0 = _rss_mib()
    t1 = time.perf_counter()
    res = run_fused(cfg, lib=lib, threads=threads)
    wall = time.perf_counter() - t1
    T, B = cfg.steps, cfg.batch
    a = res.arrays
    nc = float(np.nanmean(a["n_critic_steps"])) if "n_critic_steps" in a else None
    na = float(np.nanmean(a["n_actor_steps"])) if "n_actor_steps" in a else None
    return {"kind": "run", "controller": spec["controller"], "implementation": "fused", "device": "cpu",
            "dtype": dtype, "batch": B, "duration_s": cfg.sim.duration, "steps": T, "steps_run": T,
            "complete": True, "wall_s": wall, "episode_s": wall, "step_ms": 1e3 * wall / T,
            "ship_steps_per_s": B * T / wall, "peak_rss_mib": _peak_rss_mib(), "rss_before_mib": rss0,
            "mean_critic_steps": nc, "mean_actor_steps": na, "threads": threads,
            "record_every": cfg.record.every, "label": spec.get("label", ""), "build_s": build_s,
            "compiled_now": bool(getattr(lib, "acship_build_info", {}).get("compiled_now", False)),
            "kernel": build_summary(lib)}


def run_one(spec: dict) -> dict:
    """Time one configuration in this process; ``spec`` as built by :func:`_specs`."""
    if spec["controller"] == "numpy":
        return _run_numpy(spec)
    if spec.get("implementation") == "fused":
        return _run_fused(spec)
    import torch

    from ..engine.metrics import t_quantile
    from ..engine.runner import simulate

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
        from ..learning.fast import fast_path_supported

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
    from ..config import load_config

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
    root = str(Path(__file__).resolve().parents[2])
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
