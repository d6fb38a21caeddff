"""``acship rl train``: SB3 PPO or SAC on the batched ships, written to a run folder (issue 14).

OUT/
  config.toml           the resolved run config, the resolved `[rl]` table, [meta] (seed, versions)
  checkpoints/          rl_model_<steps>_steps.zip every rl.checkpoint_every steps (CheckpointCallback)
  model_final.zip       the model at the end
  tensorboard/<ALGO>_1  SB3's tags (rollout/, train/, time/) and acship's tracking/* per finished episode
  episodes.csv          one row per finished episode (timesteps, ship, rmse_x ... diverged)
  policy.toml           a run config with controller.kind = "policy" on model_final.zip:
                        ``acship simulate OUT/policy.toml --out EVAL`` evaluates the policy

Everything is checked, and the environment and model built, before OUT is touched, so bad
input writes nothing.
"""

from __future__ import annotations

import copy
import csv
import io
import os
import time
from pathlib import Path

import gymnasium
import stable_baselines3
import tomli_w
import torch
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import VecMonitor

from ..config import ConfigError, config_to_dict, config_to_toml
from ..runs.atomic import atomic_write_text
from ..runs.folders import prepare_out, run_meta
from .configs import load_learning_config
from .options import parse_rl
from .sb3 import TRACKING_TAGS, ShipsVecEnv, TqdmCallback, TrackingCallback, build_model, load_model

CSV_FIELDS = ("timesteps", "ship", *TRACKING_TAGS)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


def saved_config_text(cfg, rl, meta: dict) -> str:
    return tomli_w.dumps({"meta": meta, **config_to_dict(cfg), "rl": rl.to_dict()})


def train(config, out, algo: str | None = None, mode: str | None = None, steps: int | None = None,
          envs: int | None = None, seed: int | None = None, resume: str | None = None,
          overrides=(), force: bool = False, progress: bool = True) -> dict:
    """Train and write OUT (module docstring); returns a summary dict."""
    cfg, rl_raw = load_learning_config(config, list(overrides), seed=seed)
    rl = parse_rl(rl_raw, algo, mode, steps, envs)
    if resume is not None and not Path(resume).is_file():
        raise ConfigError(f"--resume: {str(resume)!r} does not exist")
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    n_envs, total = rl.hyper["n_envs"], rl.hyper["n_timesteps"]
    env = VecMonitor(ShipsVecEnv.make(n_envs, config=cfg, **rl.env.to_dict()))
    out = Path(out)
    tb = str(out / "tensorboard")
    if resume is None:
        try:
            model = build_model(rl.algo, rl.hyper, env, cfg.seed, rl.device, tb)
        except (AssertionError, ValueError, TypeError) as exc:   # SB3's own checks of the hyperparameters
            raise ConfigError(f"rl.{rl.algo}: {_one_line(exc)}") from None
    else:  # hyperparameters, weights, optimiser state and step count come from the checkpoint
        try:
            model = load_model(rl.algo, str(resume), env, rl.device, tb)
        except Exception as exc:  # another algorithm's zip, a foreign file, other spaces: one line
            raise ConfigError(f"--resume: cannot load {str(resume)!r} as {rl.algo}: {_one_line(exc)}") from None
        model.set_random_seed(cfg.seed)

    out = prepare_out(out, force)
    meta = run_meta(cfg, {"algo": rl.algo, "mode": rl.env.mode, "n_envs": n_envs, "steps": total,
                          "resume": str(resume or ""), "stable_baselines3_version": stable_baselines3.__version__,
                          "gymnasium_version": gymnasium.__version__})
    text = saved_config_text(cfg, rl, meta)
    atomic_write_text(out / "config.toml", text)
    tracking = TrackingCallback(text)
    callbacks = CallbackList([
        CheckpointCallback(save_freq=max(1, rl.checkpoint_every // n_envs), save_path=str(out / "checkpoints"),
                           name_prefix="rl_model", save_replay_buffer=rl.save_replay_buffer and rl.algo == "sac"),
        tracking, TqdmCallback(progress, desc=f"{cfg.name} {rl.algo}")])
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=total, callback=callbacks, tb_log_name=rl.algo.upper(),
                    reset_num_timesteps=resume is None)
    finally:
        model.logger.close()          # flushes the TensorBoard events
    wall = time.perf_counter() - t0
    tmp = out / ".model_final.tmp.zip"
    model.save(str(tmp))
    os.replace(tmp, out / "model_final.zip")
    _write_episodes(out / "episodes.csv", tracking.rows)
    _write_policy_config(out, cfg, meta)
    last = tracking.rows[-n_envs:] if tracking.rows else []
    return {"algo": rl.algo, "mode": rl.env.mode, "n_envs": n_envs, "timesteps": int(model.num_timesteps),
            "episodes": len(tracking.rows), "wall_time_s": wall, "out": str(out),
            "last_rmse_pos": (sum(r["rmse_pos"] for r in last) / len(last)) if last else float("nan")}


def _write_episodes(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _write_policy_config(out: Path, cfg, meta: dict) -> None:
    pcfg = copy.deepcopy(cfg)
    pcfg.name = f"{cfg.name}_policy"
    pcfg.controller.kind = "policy"
    pcfg.controller.params = {"checkpoint": str((out / "model_final.zip").resolve())}
    atomic_write_text(out / "policy.toml", "# acship simulate this file to run the trained policy "
                      "(docs/RL.md); the [rl] options come from config.toml beside the checkpoint\n"
                      + config_to_toml(pcfg, meta))
