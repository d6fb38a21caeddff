"""PPO training speed on the vector env, per backend of the engine.

``python -m acship.bench.ppo [--envs 64] [--timesteps 16384]``: stable-baselines3's PPO (MLP policy,
``n_steps`` 128 per ship, 4 epochs of batches of 1024, CPU, one torch thread) on
``acship/CyberShip2-v0`` (case 1, residual mode over TDC) through :class:`acship.rl.sb3.ShipsVecEnv`,
once with the env on the eager engine and once on the kernel's per-step entry point, the same seed;
each row gives the training's process CPU time (and wall time) and env-steps per CPU second of
training (rollouts and updates) and of the env steps alone (``env.step`` inside ``learn``).
"""

from __future__ import annotations

import argparse
import os
import time


def ppo_row(engine: str, envs: int, timesteps: int, seed: int = 0) -> dict:
    """One PPO run of ``timesteps`` env-steps with the env on ``engine``."""
    import torch
    from stable_baselines3 import PPO

    from ..rl.sb3 import ShipsVecEnv

    torch.set_num_threads(1)
    venv = ShipsVecEnv.make(envs, case="case1", config={"engine": engine}, mode="residual")
    assert venv.venv.core.backend == engine, venv.venv.core.backend
    step_time, step_cpu = [0.0], [0.0]
    inner = venv.step_wait

    def timed():
        t0, c0 = time.perf_counter(), time.process_time()
        out = inner()
        step_time[0] += time.perf_counter() - t0
        step_cpu[0] += time.process_time() - c0
        return out

    venv.step_wait = timed
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=1024, n_epochs=4, seed=seed, device="cpu", verbose=0)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=timesteps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    done = model.num_timesteps
    return {"kind": "ppo", "engine": engine, "envs": envs, "timesteps": done, "wall_s": wall, "cpu_s": cpu,
            "env_steps_per_s": done / wall, "env_steps_per_cpu_s": done / cpu, "env_step_s": step_time[0],
            "env_step_cpu_s": step_cpu[0], "rollout_env_steps_per_cpu_s": done / step_cpu[0],
            "load": os.getloadavg()[0]}


def main(argv=None) -> int:
    """``python -m acship.bench.ppo``: the eager and the kernel row, one after the other."""
    ap = argparse.ArgumentParser(prog="python -m acship.bench.ppo", description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--timesteps", type=int, default=16384)
    a = ap.parse_args(argv)
    print("| env engine | ships | env-steps | CPU s (wall s) | training env-steps per CPU s | env.step CPU s | "
          "env-steps per CPU s in env.step |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    loads = []
    for engine in ("eager", "fused"):
        r = ppo_row(engine, a.envs, a.timesteps)
        loads.append(r["load"])
        print(f"| {engine} | {r['envs']} | {r['timesteps']} | {r['cpu_s']:.1f} ({r['wall_s']:.1f}) | "
              f"{r['env_steps_per_cpu_s']:.4g} | {r['env_step_cpu_s']:.2f} | {r['rollout_env_steps_per_cpu_s']:.4g} |",
              flush=True)
    print(f"(load average {min(loads):.1f}-{max(loads):.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
