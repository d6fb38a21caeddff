"""``acship bench``: every configuration in its own process, printed beside the NumPy port."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..bench.harness import _run_subprocess, bench_config, memory_estimate
from ..bench.report import HEADER, _fmt, targets_report
from ..bench.specs import _specs, machine_info

#: what a --quick run says in place of a target's verdict
QUICK_STATUS = "not judged: --quick is a smoke test, its timings are not results"


def spec_name(spec: dict) -> str:
    """'actdc fast cpu float64 B=1024' for the progress bar."""
    if spec["controller"] == "numpy":
        return f"numpy port, {spec['batch']} ship(s)"
    what = "recording share" if spec.get("recording_share") else spec.get("implementation", "auto")
    return f"{spec['controller']} {what} {spec['device']} {spec['dtype']} B={spec['batch']}"


def cmd_bench(args) -> int:
    """``acship bench``: time the configured specs and write the report; exit status."""
    specs = _specs(args)
    quick = bool(getattr(args, "quick", False))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = machine_info()
    meta["args"] = {k: getattr(args, k, None) for k in ("batches", "dtypes", "devices", "duration", "quick",
                                                        "numpy_ships", "budget", "threads")}
    budget = specs[0].get("budget") if specs else None
    meta["budget_s"] = budget
    threads = specs[0]["threads"] if specs else 0
    print(f"acship bench{' (--quick: a smoke test; its timings are not results)' if quick else ''}: "
          f"{meta['cpu']}, {meta['cpus']} CPUs, torch {meta['torch']}, "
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
        print(HEADER, flush=True)
        shares = []
        from tqdm import tqdm

        bar = tqdm(total=len(order), desc="acship bench", unit="config", file=sys.stderr,
                   disable=True if getattr(args, "no_progress", False) else None)
        for spec in order:
            bar.set_postfix_str(spec_name(spec))  # which configuration runs (each one up to its budget)
            row = _run_subprocess(spec)
            row.setdefault("cpu", meta["cpu"])        # every row names the machine it ran on
            bar.update(1)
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
            if bar.disable:
                print(_fmt(row, np_rate), flush=True)
            else:
                bar.write(_fmt(row, np_rate), file=sys.stdout)  # keeps the bar on stderr whole
        bar.close()
        tg = targets_report(rows)
        if quick:  # tiny sizes: a timing is a smoke test's, never a target met or missed
            tg = [{**t, "status": QUICK_STATUS} if t["status"] != "not measured" else t for t in tg]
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
    _fused_lines(rows, quick=bool(getattr(args, "quick", False)))
    env_steps = int(getattr(args, "env_steps", 50) or 0)
    if env_steps > 0:   # the Gymnasium vector env per backend of the engine, side by side
        from ..bench.envsteps import ENV_BATCHES, env_steps_lines, env_steps_rows

        env_rows = env_steps_rows((1, 8) if quick else ENV_BATCHES, 5 if quick else env_steps)
        with open(out, "a") as f:
            for row in env_rows:
                f.write(json.dumps(row) + "\n")
        print("\n".join(env_steps_lines(env_rows)))
    for t in tg:
        if t["status"] == "not measured":
            print(f"  target {t['target']}: not measured")
        else:
            val = f"{t['measured_s']:.2f} s" if "measured_s" in t else f"{t['measured_ratio']:.0f}x"
            how = ("met" if t["status"] == "met" else QUICK_STATUS if t["status"] == QUICK_STATUS
                   else f"missed by {t['factor']:.1f}x")
            print(f"  target {t['target']}: {val}{' (extrapolated)' if t['extrapolated'] else ''}: {how}")
    print(f"acship bench: {len(rows)} rows -> {out}")
    return 1 if any("error" in r for r in rows) else 0


def _fused_lines(rows: list[dict], quick: bool) -> None:
    """The fused kernel's build time, its 1 -> 2 thread scaling and its ratio to the physical
    estimate: the tanh count of an AC-TDC ship-step times this machine's
    measured tanh rate bounds an episode from below."""
    fused = [r for r in rows if r.get("implementation") == "fused" and "error" not in r]
    if not fused:
        return
    b = max(fused, key=lambda r: r.get("build_s") or 0.0)
    if b.get("build_s") is not None:
        print(f"  fused kernel: {'compiled' if b.get('compiled_now') else 'loaded from the cache'} in "
              f"{b['build_s']:.2f} s (outside every episode time above)")
    ac = {(r["batch"], r.get("threads", 1)): r for r in fused if r["controller"] == "actdc"}
    big = max((k[0] for k in ac), default=None)
    if big is not None and (big, 1) in ac and (big, 2) in ac:
        t1, t2 = ac[(big, 1)]["episode_s"], ac[(big, 2)]["episode_s"]
        print(f"  fused, AC-TDC B = {big}: 1 thread {t1:.2f} s, 2 threads {t2:.2f} s ({t1 / t2:.2f}x)")
    from ..bench.fused import physical_estimate, tanh_per_ship_step
    from ..fused.build import build, build_summary

    lib = build()
    if lib is None:
        return
    phys = physical_estimate(lib)
    n_tanh = tanh_per_ship_step(bench_config("actdc", 1))
    print(f"  physical estimate: {n_tanh} tanh per AC-TDC ship-step (Table 2 budgets, csrc/fused.cpp); this "
          f"machine, one thread: the kernel's vector tanh ({build_summary(lib)}) "
          f"{phys['kernel_tanh_ns_per_element']:.2f} ns per element, torch.tanh on the same values "
          f"{phys['torch_tanh_cache_ns_per_element']:.2f} ns (on 1e7: {phys['torch_tanh_ns_per_element']:.2f} ns), "
          f"FMA {phys['fma_gflops']:.1f} GFLOP/s")
    if quick:   # the tanh rates above are measured as in a full run; --quick's episodes floor nothing
        return
    for (B, thr), r in sorted(ac.items()):
        if thr != 1:
            continue
        if not r.get("steps"):
            continue
        floor = B * r["steps"] * n_tanh * phys["kernel_tanh_ns_per_element"] * 1e-9
        print(f"    AC-TDC B = {B}: tanh-bound floor {floor:.3g} s, fused {r['episode_s']:.3g} s "
              f"({r['episode_s'] / floor:.2f}x the floor)")
