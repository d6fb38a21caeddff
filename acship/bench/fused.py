"""Fused kernel against the eager fast path and the per-ship NumPy port, in one process.

    python -m acship.bench.fused [--budget 20] [--quick] [--out bench_fused.json]

Case 1 (research/configs/case1_{actdc,tdc}.toml), 30 s episodes (1500 control steps), float64:
AC-TDC at B = 1, 8, 64, 1024 and TDC at B = 1024; B = 1024 on 1 and 2 threads; and AC-TDC at
B = 1024 in float32 (the kernel's float instantiation, against the eager float32 fast path), on 1
and 2 threads.  In one process,
so that every row sees the same machine: a warm-up run first (library load, lazy imports), then
each configuration: the fused run three times (the fastest is shown), the others once.  The
eager fast path (``simulate``, implementation ``fast``) and the NumPy port
(:func:`acship.bench.numpy_port_episode`, one ship at a time) are stopped after ``budget``
seconds and their episode time extrapolated from the control steps run (marked ``~``); the
port's time for B ships is B times its time per ship.  Every row names the kernel that ran (its
vector path, compiler and version, OpenMP or std::thread; docs/KERNEL.md), its thread count and
the CPU model.

The physical estimate: torch.tanh on 1e7 float64 numbers (per element, one thread), the kernel's
own vector tanh (in cache; each the best of several trials), the machine's multiply-add rate
(the kernel's FMA loop), and the tanh count of an AC-TDC control step, which bound the fused
episode from below.  And the build: one
compile of csrc/fused.cpp into a temporary folder, and a load from the cache.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ..engine.fused_backend import run_fused
from ..engine.metrics import t_quantile
from ..engine.runner import Simulation
from ..fused.build import build, build_summary, compile_library, compiler

# acship modules: every import of the package's other modules (the `..` lines) is in this one block
from .harness import _timed_run, bench_config, numpy_port_episode, numpy_port_inputs
from .specs import machine_info

BATCHES = (1, 8, 64, 1024)
DURATION = 30.0


def _fused_time(cfg, threads: int, lib, repeats: int = 3) -> dict:
    """The fastest of ``repeats`` whole runs (wall time of run_fused: set-up, kernel, assembly):
    the least disturbed by other processes on a shared machine; the slowest is kept too."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_fused(cfg, threads=threads, lib=lib)
        walls.append(time.perf_counter() - t0)
    return {"episode_s": min(walls), "slowest_s": max(walls), "complete": True}


def _eager_time(cfg, threads: int, budget: float | None) -> dict:
    torch.set_num_threads(threads)
    r = _timed_run(cfg, budget, lambda: None)
    return {"episode_s": r["episode_s"], "complete": r["complete"], "steps_run": r["steps_run"]}


def _numpy_port_time(budget: float | None, duration: float) -> dict:
    """Seconds per ship-episode of the NumPy port (one ship; stopped at the budget, extrapolated)."""
    cfg = bench_config("actdc", 1, duration=duration)
    inputs = numpy_port_inputs(cfg, 1)
    t0 = time.perf_counter()
    r = numpy_port_episode(cfg, inputs, 0, stop_at=None if not budget else t0 + budget)
    wall = time.perf_counter() - t0
    steps = r["steps_run"]
    return {"episode_s": wall * cfg.steps / steps, "complete": steps == cfg.steps, "steps_run": steps}


def physical_estimate(lib) -> dict:
    """tanh and multiply-add rates of this machine, one thread.  Each tanh rate is the best of
    several timed trials (torch.tanh: 5 passes over 1e7 float64; the kernel's ``fused_tanh``: 40
    trials of 50 calls over 8192 values in cache), so that a trial another process interrupted
    on a shared machine does not count."""
    torch.set_num_threads(1)
    x = torch.rand(10 ** 7, dtype=torch.float64) * 4.0 - 2.0
    y = torch.empty_like(x)
    torch.tanh(x, out=y)                                   # first touch of y
    passes = []
    for _ in range(5):
        t0 = time.perf_counter()
        torch.tanh(x, out=y)
        passes.append(time.perf_counter() - t0)
    torch_tanh_ns = min(passes) / x.numel() * 1e9
    kernel_ns = {}
    for label, lo in (("mixed", 2.0), ("small", 0.6)):   # |x| < 2 (both branches), |x| < 0.6 (one)
        xs = np.random.default_rng(0).uniform(-lo, lo, 8192)
        ys = np.empty_like(xs)
        trials = []
        for _ in range(40):
            t0 = time.perf_counter()
            for _ in range(50):
                lib.fused_tanh(xs.size, xs.ctypes.data, ys.ctypes.data)
            trials.append(time.perf_counter() - t0)
        kernel_ns[label] = min(trials) / 50 / xs.size * 1e9
        if label == "mixed":                                # torch.tanh on the same values, the same way
            xt, yt = torch.from_numpy(xs), torch.empty(xs.size, dtype=torch.float64)
            trials = []
            for _ in range(40):
                t0 = time.perf_counter()
                for _ in range(50):
                    torch.tanh(xt, out=yt)
                trials.append(time.perf_counter() - t0)
            torch_cache_ns = min(trials) / 50 / xs.size * 1e9
    kernel_tanh_ns = kernel_ns["mixed"]
    iters = 2 * 10 ** 7
    t0 = time.perf_counter()
    lib.fused_fma_loop(iters)
    fma_gflops = 64 * 2 * iters / (time.perf_counter() - t0) / 1e9
    t0 = time.perf_counter()
    lib.fused_muladd_loop(iters)
    muladd_gflops = 8 * lib.fused_block_width() * 2 * iters / (time.perf_counter() - t0) / 1e9   # 8 chains
    return {"torch_tanh_ns_per_element": torch_tanh_ns, "torch_tanh_cache_ns_per_element": torch_cache_ns,
            "kernel_tanh_ns_per_element": kernel_tanh_ns,
            "kernel_tanh_small_ns_per_element": kernel_ns["small"],
            "fma_gflops": fma_gflops, "muladd_gflops": muladd_gflops}


def tanh_per_ship_step(cfg) -> int:
    """tanh evaluations of one AC-TDC control step at the Table 2 budgets (csrc/fused.cpp):
    actor hidden, policy, critic at c(t) and c(t-h), n_a actor-loop steps of 3 + Nc, the final
    policy and critic."""
    lc = cfg.controller.learner
    Na, Nc = lc.actor_hidden[0], lc.critic_hidden[0]
    return Na + 3 + Nc + Nc + lc.n_a * (3 + Nc) + 3 + Nc


def build_time(lib) -> dict:
    """One compile of the kernel with the flags ``lib`` was built with, and a load from the cache."""
    cxx = compiler()
    if cxx is None:
        return {"compile_s": None}
    with tempfile.TemporaryDirectory() as d:
        path, msg, seconds = compile_library(Path(d), cxx, tuple(lib.acship_build_info["flags"]))
    t0 = time.perf_counter()
    build()
    return {"compile_s": seconds, "compile_ok": path is not None, "load_from_cache_s": time.perf_counter() - t0,
            "compile_error": msg or None}


def run(budget: float | None = 20.0, batches=BATCHES, duration: float = DURATION, out: str | None = None) -> dict:
    """Time the fused kernel against the eager engine (and the NumPy port) at each batch; the figures as a dict (and
    JSON in ``out``)."""
    lib = build()
    if lib is None:
        raise SystemExit("bench_fused: the fused kernel cannot be built here (see the warning)")
    meta = machine_info()
    meta["kernel"] = build_summary(lib)
    meta["build_flags"] = lib.acship_build_info["flags"]
    meta["load_avg_before"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    t_quantile(0.975, 3)                                           # lazy imports off the clock
    run_fused(bench_config("actdc", 2, duration=0.1), lib=lib)    # warm-up
    run_fused(bench_config("actdc", 2, "float32", duration=0.1), lib=lib)
    torch.set_num_threads(1)
    Simulation(bench_config("actdc", 2, duration=0.04, implementation="fast")).run()

    numpy_row = _numpy_port_time(budget, duration)
    rows = []
    print(HEADER, flush=True)
    f64 = "float64"
    plan = [("actdc", B, 1, f64) for B in batches]
    big = max(batches)
    plan += [("actdc", big, 2, f64), ("tdc", big, 1, f64), ("tdc", big, 2, f64),
             ("actdc", big, 1, "float32"), ("actdc", big, 2, "float32")]
    for kind, B, threads, dtype in plan:
        cfg = bench_config(kind, B, dtype, duration=duration, implementation="fast")
        f = _fused_time(cfg, threads, lib)
        e = _eager_time(cfg, threads, budget)
        row = {"controller": kind, "batch": B, "threads": threads, "dtype": dtype, "fused_s": f["episode_s"],
               "fused_slowest_s": f["slowest_s"],
               "eager_fast_s": e["episode_s"], "eager_complete": e["complete"],
               "numpy_port_s": B * numpy_row["episode_s"] if kind == "actdc" else None,   # float64
               "numpy_complete": numpy_row["complete"]}
        row["kernel"], row["cpu"] = meta["kernel"], meta["cpu"]   # the fused column's path, compiler, CPU
        row["fused_vs_eager"] = row["eager_fast_s"] / row["fused_s"]
        row["fused_vs_numpy"] = None if row["numpy_port_s"] is None else row["numpy_port_s"] / row["fused_s"]
        rows.append(row)
        print(_fmt(row), flush=True)
    phys = physical_estimate(lib)
    cfg = bench_config("actdc", 1024, duration=duration)
    n_tanh = tanh_per_ship_step(cfg) * cfg.steps * 1024
    phys["tanh_per_ship_step"] = tanh_per_ship_step(cfg)
    phys["steps"] = cfg.steps
    phys["actdc_b1024_tanh_bound_s"] = n_tanh * phys["kernel_tanh_ns_per_element"] * 1e-9
    phys["actdc_b1024_tanh_bound_torch_s"] = n_tanh * phys["torch_tanh_ns_per_element"] * 1e-9
    bt = build_time(lib)
    meta["load_avg_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    report = {"meta": meta, "numpy_port_per_ship": numpy_row, "rows": rows, "physical": phys, "build": bt,
              "budget_s": budget, "duration_s": duration}
    print(_summary(report))
    if out:
        Path(out).write_text(json.dumps(report, indent=2) + "\n")
    return report


HEADER = (f"{'controller':<10} {'B':>5} {'thr':>3} {'dtype':>7} {'fused s':>9} {'(slowest)':>9} {'eager fast s':>13} "
          f"{'NumPy port s':>13} {'x eager':>8} {'x NumPy':>8}  {'kernel (path, compiler, threads)':<32} cpu")


def _fmt(r: dict) -> str:
    e = ("" if r["eager_complete"] else "~") + f"{r['eager_fast_s']:.2f}"
    n = "-" if r["numpy_port_s"] is None else ("" if r["numpy_complete"] else "~") + f"{r['numpy_port_s']:.1f}"
    xn = "-" if r["fused_vs_numpy"] is None else f"{r['fused_vs_numpy']:.0f}"
    dt = r.get("dtype", "float64")   # reports written before the float32 rows have none
    return (f"{r['controller']:<10} {r['batch']:>5} {r['threads']:>3} {dt:>7} {r['fused_s']:>9.3f} "
            f"{r['fused_slowest_s']:>9.3f} {e:>13} {n:>13} {r['fused_vs_eager']:>8.0f} {xn:>8}  "
            f"{r.get('kernel', '-'):<32} {r.get('cpu', '-')}")


def _summary(rep: dict) -> str:
    p, b, m = rep["physical"], rep["build"], rep["meta"]
    lines = ["", "summary:", HEADER] + [_fmt(r) for r in rep["rows"]]
    lines.append(f"  case 1, {rep['duration_s']:g} s episodes; fused: fastest and slowest of 3 runs; "
                 f"~: stopped after {rep['budget_s']} s and extrapolated; NumPy port (float64): B x its time for "
                 "one ship")
    torch_cache = p.get("torch_tanh_cache_ns_per_element", float("nan"))
    lines.append(f"  tanh, 1 thread, ns/element: the kernel's vector tanh ({m.get('kernel', '-')}, 8192 float64 in "
                 f"cache) {p['kernel_tanh_ns_per_element']:.2f} on |x| < 2, "
                 f"{p['kernel_tanh_small_ns_per_element']:.2f} on |x| < 0.6; torch.tanh on the same values "
                 f"{torch_cache:.2f}, on 1e7 float64 {p['torch_tanh_ns_per_element']:.2f}")
    lines.append(f"  FMA loop: {p['fma_gflops']:.1f} GFLOP/s; multiply-add without fusion: "
                 f"{p['muladd_gflops']:.1f} GFLOP/s (one thread)")
    lines.append(f"  AC-TDC: {p['tanh_per_ship_step']} tanh per ship-step; B = 1024, {p['steps']} steps: "
                 f"{p['actdc_b1024_tanh_bound_s']:.2f} s of kernel tanh alone "
                 f"({p['actdc_b1024_tanh_bound_torch_s']:.2f} s at torch.tanh's rate), one thread")
    if b.get("compile_s") is not None:
        lines.append(f"  build: {b['compile_s']:.2f} s to compile ({' '.join(m.get('build_flags') or [])}), "
                     f"{1e3 * b['load_from_cache_s']:.1f} ms to load from the cache")
    la, lb = m.get("load_avg_before"), m.get("load_avg_after")
    if la and lb:
        lines.append(f"  load average (1 min) {la[0]:.2f} before, {lb[0]:.2f} after, on {m['cpus']} CPUs ({m['cpu']})")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m acship.bench.fused``: parse the flags and print the timings; exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=20.0, help="seconds per eager or NumPy run before extrapolating "
                    "(0: no limit)")
    ap.add_argument("--quick", action="store_true", help="B = 1, 8 and 3 s episodes (a smoke test)")
    ap.add_argument("--out", default=None, help="write the figures as JSON here")
    a = ap.parse_args(argv)
    if a.quick:
        run(budget=a.budget or None, batches=(1, 8), duration=3.0, out=a.out)
    else:
        run(budget=a.budget or None, out=a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
