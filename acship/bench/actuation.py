"""The kernel's speed with the actuators on beside them off, and the eager cost of the sea models.

``python -m acship.bench.actuation [--batch 1024] [--duration 30] [--sea-batch 256] [--sea-duration 10]``

- kernel rows: one episode of case 1 (TDC and AC-TDC) in the fused kernel (``run_fused``, one
  thread) with ``actuators.kind`` ``ideal``, ``limits`` and ``cybership2`` (``pinv``), one after the
  other in one process, the best of ``--repeat`` runs each;
- eager rows: one TDC episode on the eager engine with ``sea.kind`` ``paper``, ``current``,
  ``wind``, ``waves`` and ``composite`` (the kernel models the paper's sea only), on one torch thread.

Each row gives the process CPU time (one thread: what the episode costs, robust to a shared machine's
time-slicing), the wall time, ship-steps per CPU second and the CPU-time ratio to the row's baseline
(actuators off; the paper's sea); compare rows within one run only (the load average is printed).
``--json FILE`` writes the rows as JSON lines.
"""

from __future__ import annotations

import argparse
import json
import os
import time

ACTUATORS = {
    "ideal": [],
    "limits": ['actuators.kind="limits"', "actuators.params={max=[30.0, 30.0, 8.0], rate_max=[300.0, 300.0, 60.0], "
               "time_constant=[0.1, 0.1, 0.2]}"],
    "cybership2": ['actuators.kind="cybership2"'],
}
#: the Froude-scaled sea state of the sea-state scenario (docs/SEA.md), each part alone and together
_CURRENT = "{kind='current', params={speed=0.0643, direction_deg=180.0}}"
_WIND = "{kind='wind', params={speed=1.285, direction_deg=180.0, length_scale=29.7}}"
_WAVES = ("{kind='waves', params={Hs=0.0413, Tp=1.028, spectrum='jonswap', gain=[32.3, 3.2, 1.0], "
          "drift_mean=[-0.1, 0.0, 0.0], drift_sigma=[0.01, 0.0, 0.0], drift_time=30.0}}")
SEAS = {
    "paper": [],
    "current": ['sea.kind="current"', "sea.params={speed=0.0643, direction_deg=180.0}"],
    "wind": ['sea.kind="wind"', "sea.params={speed=1.285, direction_deg=180.0, length_scale=29.7}"],
    "waves": ['sea.kind="waves"', "sea.params=" + _WAVES[len("{kind='waves', params="):-1]],
    "composite": ['sea.kind="composite"', f"sea.params={{parts=[{_CURRENT}, {_WIND}, {_WAVES}]}}"],
}


def _config(case: str, sets: list, batch: int, duration: float, engine: str):
    from ..config import load_config

    return load_config(f"research/configs/{case}.toml", sets + [f"sim.duration={duration}", f'engine="{engine}"',
                                                                "threads=1"], batch=batch, seed=1)


def kernel_rows(batch: int, duration: float, repeat: int) -> list[dict]:
    """The kernel's episode time per (controller, actuator)."""
    from ..engine.fused_backend import run_fused
    from ..fused.build import build

    lib = build()
    run_fused(_config("case1_actdc", ACTUATORS["cybership2"], 8, 0.1, "fused"), lib=lib, threads=1)   # warm-up
    rows = []
    for case, ctrl in (("case1_tdc", "tdc"), ("case1_actdc", "actdc")):
        base = None
        for kind, sets in ACTUATORS.items():
            cfg = _config(case, sets, batch, duration, "fused")
            best, wall = float("inf"), float("inf")
            for _ in range(repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                res = run_fused(cfg, lib=lib, threads=1)
                best = min(best, time.process_time() - c0)
                wall = min(wall, time.perf_counter() - t0)
            base = best if base is None else base
            row = {"kind": "actuation", "engine": "fused", "controller": ctrl, "actuator": kind, "batch": batch,
                   "steps": cfg.steps, "cpu_s": best, "wall_s": wall, "ship_steps_per_s": batch * cfg.steps / best,
                   "x_ideal": best / base, "saturation_all": float(res.per_ship.get("saturation_all", [0.0]).mean())
                   if "saturation_all" in res.per_ship else 0.0, "load": os.getloadavg()[0]}
            rows.append(row)
    return rows


def sea_rows(batch: int, duration: float) -> list[dict]:
    """The eager engine's TDC episode time per sea model."""
    import torch

    from ..engine.runner import simulate

    torch.set_num_threads(1)
    rows, base = [], None
    for kind, sets in SEAS.items():
        cfg = _config("case1_tdc", sets, batch, duration, "eager")
        t0, c0 = time.perf_counter(), time.process_time()
        simulate(cfg)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        base = cpu if base is None else base
        rows.append({"kind": "sea", "engine": "eager", "controller": "tdc", "sea": kind, "batch": batch,
                     "steps": cfg.steps, "cpu_s": cpu, "wall_s": wall, "ship_steps_per_s": batch * cfg.steps / cpu,
                     "x_paper": cpu / base, "load": os.getloadavg()[0]})
    return rows


def lines(rows: list[dict]) -> list[str]:
    """The tables a user reads."""
    out = []
    k = [r for r in rows if r["kind"] == "actuation"]
    if k:
        out += [f"fused kernel, case 1, B = {k[0]['batch']}, {k[0]['steps']} steps, 1 thread:",
                "| controller | actuators | CPU s | wall s | ship-steps per CPU s | x ideal | saturated share |",
                "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
        out += [f"| {r['controller']} | {r['actuator']} | {r['cpu_s']:.3f} | {r['wall_s']:.3f} | "
                f"{r['ship_steps_per_s']:.4g} | {r['x_ideal']:.2f}x | {r['saturation_all']:.2f} |" for r in k]
    s = [r for r in rows if r["kind"] == "sea"]
    if s:
        out += ["", f"eager engine, TDC, case 1, B = {s[0]['batch']}, {s[0]['steps']} steps, 1 torch thread:",
                "| sea | CPU s | wall s | ship-steps per CPU s | x paper |", "| --- | ---: | ---: | ---: | ---: |"]
        out += [f"| {r['sea']} | {r['cpu_s']:.3f} | {r['wall_s']:.3f} | {r['ship_steps_per_s']:.4g} | "
                f"{r['x_paper']:.2f}x |" for r in s]
    loads = [r["load"] for r in rows]
    if loads:
        out.append(f"(load average {min(loads):.1f}-{max(loads):.1f})")
    return out


def main(argv=None) -> int:
    """``python -m acship.bench.actuation``: the tables above."""
    ap = argparse.ArgumentParser(prog="python -m acship.bench.actuation", description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--sea-batch", type=int, default=256)
    ap.add_argument("--sea-duration", type=float, default=10.0)
    ap.add_argument("--no-sea", action="store_true")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = kernel_rows(a.batch, a.duration, a.repeat)
    if not a.no_sea:
        rows += sea_rows(a.sea_batch, a.sea_duration)
    print("\n".join(lines(rows)))
    if a.json:
        with open(a.json, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
