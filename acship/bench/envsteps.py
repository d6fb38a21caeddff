"""Env-steps per second of the Gymnasium vector env, per backend of the engine.

One row per (B, engine): ``acship/CyberShip2-v0`` with B ships stepped together (residual mode
over TDC, case 1), the wall time of ``steps`` calls of ``env.step`` after a short warm-up, one
torch thread.  An env-step is one control step of one ship, so B * steps / wall is the rate (and
B * steps / CPU time the rate per CPU second, which a shared machine's time-slicing does not distort).  The
``eager`` rows step the engine's torch ClosedLoop, the ``fused`` rows the kernel's per-step entry
point (``fused_env_step``, acship.engine.fused_env.FusedEnvStep); a row that cannot run says why.
"""

from __future__ import annotations

import time

ENV_BATCHES = (1, 64, 1024, 4096)
ENGINES = ("eager", "fused")


def env_steps_row(batch: int, steps: int = 50, warmup: int = 3, mode: str = "residual",
                  engine: str = "eager") -> dict:
    """The row of ``engine`` ('eager' or 'fused') at ``batch`` ships: env_steps_per_s and step_ms (one
    ``env.step``)."""
    import numpy as np
    import torch

    from ..rl.env import CyberShip2VectorEnv

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = CyberShip2VectorEnv(num_envs=batch, case="case1", config={"engine": engine}, mode=mode)
        if env.core.backend != engine:
            raise RuntimeError(f"the env runs on {env.core.backend!r}, not {engine!r}")
        env.reset(seed=0)
        a = np.random.default_rng(0).uniform(-1, 1, (batch, 3)).astype(np.float32)
        for _ in range(warmup):
            env.step(a)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            env.step(a)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        torch.set_num_threads(prev)
    return {"kind": "env_steps", "engine": engine, "batch": batch, "mode": mode, "steps": steps,
            "wall_s": wall, "step_ms": 1e3 * wall / steps, "env_steps_per_s": batch * steps / wall,
            "cpu_s": cpu, "env_steps_per_cpu_s": batch * steps / max(cpu, 1e-9)}


def env_steps_rows(batches=ENV_BATCHES, steps: int = 50) -> list[dict]:
    """The eager row and the kernel's row for each B, side by side, measured one after the other."""
    from ..errors import ConfigError

    rows = []
    for B in batches:
        for engine in ENGINES:
            try:
                rows.append(env_steps_row(B, steps, engine=engine))
            except ImportError as exc:   # gymnasium is the optional [rl] extra
                rows.append({"kind": "env_steps", "engine": engine, "batch": B, "status": f"n/a: {exc}"})
            except (ConfigError, RuntimeError) as exc:   # no kernel here (no compiler, a failed build)
                rows.append({"kind": "env_steps", "engine": engine, "batch": B, "status": f"n/a: {exc}"})
    return rows


def env_steps_lines(rows: list[dict]) -> list[str]:
    """The table a user reads: B, each backend's env-steps/s and ms per env.step, and their ratio."""
    by = {(r["batch"], r["engine"]): r for r in rows}
    lines = ["  vector env (acship/CyberShip2-v0, case 1, residual mode), env-steps per second:",
             f"  {'B':>6}  {'eager env-steps/s':>18}  {'ms/step':>8}  {'fused env-steps/s':>18}  {'ms/step':>8}"
             f"  {'fused / eager':>13}"]

    def cell(r):
        return f"{r['env_steps_per_s']:18.4g}  {r['step_ms']:8.3f}" if "env_steps_per_s" in r \
            else f"{r.get('status', '-')[:28]:>28}"

    for B in sorted({r["batch"] for r in rows}):
        e, f = by.get((B, "eager"), {}), by.get((B, "fused"), {})
        ratio = f"{f['env_steps_per_s'] / e['env_steps_per_s']:12.1f}x" \
            if "env_steps_per_s" in e and "env_steps_per_s" in f else f"{'-':>13}"
        lines.append(f"  {B:>6}  {cell(e)}  {cell(f)}  {ratio}")
    return lines
