"""What a benchmark run measures: the configurations asked for on the command line, and the machine."""

from __future__ import annotations

import math
import os
import platform
import time

import numpy as np

from .harness import (
    BUDGET_S,
    CUDA_EXTRA_BATCHES,
    DEFAULT_BATCHES,
    DTYPE_NAMES,
    GENERIC_BATCH,
    QUICK,
    THREADS,
)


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
    if budget is not None and not (math.isfinite(budget) and budget >= 0):
        raise ValueError(f"--budget: must be a number >= 0 (seconds; 0 = no limit), got {budget}")
    given_duration = float(getattr(args, "duration", 30.0))
    if not (math.isfinite(given_duration) and given_duration > 0):
        raise ValueError(f"--duration: must be a finite number > 0 (s), got {given_duration}")
    if quick and given_duration != 30.0:
        raise ValueError(f"--duration {given_duration:g}: --quick sets its own episode length "
                         f"({QUICK['duration']:g} s); pass one of them")
    if int(getattr(args, "numpy_ships", 2)) < 0:
        raise ValueError(f"--numpy-ships: must be >= 0 (0 = no NumPy-port row), got {args.numpy_ships}")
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
        if dev == "cpu":  # the fused kernel beside the eager paths, in each dtype asked for
            for dt in dtypes:
                for ctrl in ("tdc", "actdc"):
                    for b in dev_batches:
                        specs.append(dict(controller=ctrl, implementation="fused", batch=b, dtype=dt,
                                          device=dev, duration=duration, budget=budget, label="fused kernel"))
                if not quick:  # 1 -> 2 threads at the biggest batch (OpenMP over ships)
                    specs.append(dict(controller="actdc", implementation="fused", batch=max(dev_batches),
                                      dtype=dt, device=dev, duration=duration, budget=budget,
                                      label="fused kernel, 2 threads", fused_threads=2))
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
    """The machine a benchmark ran on: CPU, cores, Python, torch and acship versions."""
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
