"""``acship rl train``: SB3 PPO or SAC on the batched ships, written to a run folder.

OUT/
  config.toml           the resolved run config, the resolved `[rl]` table, [meta] (seed, versions)
  checkpoints/          rl_model_<steps>_steps.zip every rl.checkpoint_every steps (CheckpointCallback)
  model_final.zip       the model at the end
  tensorboard/<ALGO>_1  SB3's tags (rollout/, train/, time/) and acship's tracking/* per finished episode
  episodes.csv          one row per finished episode (timesteps, ship, rmse_x ... diverged)
  policy.toml           a run config with controller.kind = "policy" on model_final.zip:
                        ``acship simulate OUT/policy.toml --out EVAL`` evaluates the policy

A mixed run (CONFIG with ``[rl] mix = [...]``, docs/RL.md) writes config.toml as a mixed learning
config naming config_part<i>.toml (each part's resolved learning config) and one
policy_part<i>.toml per part (the policy under that part's case and TDC gains) instead of policy.toml.

Everything is checked, and the environment and model built, before OUT is touched, so bad
input writes nothing.  With ``--force`` into a folder that holds a run, the new run is written
into a staging folder inside OUT and replaces the old run only once it is complete
(acship.engine.folders.fresh_out), so a run that fails or is interrupted leaves the old one whole.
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

from ..config import ConfigError, config_to_dict, config_to_toml, load_raw
from ..engine.folders import fresh_out, run_meta
from ..io.atomic import atomic_write_text
from .configs import first_difference, is_mixed, load_learning_config, load_mixed_config, saved_rl_table
from .options import parse_rl, split_rl_table
from .sb3 import TRACKING_TAGS, MixedShipsVecEnv, ShipsVecEnv, TqdmCallback, TrackingCallback, build_model, load_model

CSV_FIELDS = ("timesteps", "ship", *TRACKING_TAGS)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


def saved_config_text(cfg, rl, meta: dict) -> str:
    """The run folder's config.toml of an RL run: ``[meta]``, the run config and the resolved ``[rl]`` table."""
    return tomli_w.dumps({"meta": meta, **config_to_dict(cfg), "rl": rl.to_dict()})


def _load(config, overrides, seed, algo, mode, steps, envs):
    """(name, [(label, run config)], checked RLSettings, mixed-file table or None) of CONFIG."""
    try:
        raw_rl = split_rl_table(load_raw(config))[1]
    except ConfigError:
        raw_rl = {}          # load_learning_config below reports the problem with its own words
    if not is_mixed(raw_rl):
        cfg, rl_raw = load_learning_config(config, list(overrides), seed=seed)
        return cfg.name, [("", cfg)], parse_rl(rl_raw, algo, mode, steps, envs), None
    own, parts = load_mixed_config(config, list(overrides), seed=seed)
    settings = [parse_rl(rl_raw, algo, mode, steps, envs) for _, _, rl_raw in parts]
    for (file, _, _), rl in zip(parts[1:], settings[1:]):
        diff = first_difference(settings[0].to_dict(), rl.to_dict(), "rl.")
        if diff is not None:
            raise ConfigError(f"rl.mix: the parts' [rl] tables differ ({Path(own['mix'][0]).name} against "
                              f"{file.name}: {diff}); one policy needs one observation, action and algorithm")
    rl = settings[0]
    n, k = rl.hyper["n_envs"], len(parts)
    if n % k:
        raise ConfigError(f"rl.{rl.algo}.n_envs: {n} ships do not split evenly over the {k} parts of rl.mix "
                          f"(give a multiple of {k}, e.g. --envs {k * max(1, n // k)})")
    return own["name"], [(f"part{i + 1}", cfg) for i, (_, cfg, _) in enumerate(parts)], rl, own


def train(config, out, algo: str | None = None, mode: str | None = None, steps: int | None = None,
          envs: int | None = None, seed: int | None = None, resume: str | None = None,
          overrides=(), force: bool = False, progress: bool = True) -> dict:
    """Train and write OUT (module docstring); returns a summary dict; OUT is locked for the run
    (:func:`acship.io.atomic.out_lock`)."""
    from ..engine.folders import check_out
    from ..io.atomic import out_lock

    with out_lock(check_out(out)):
        return _train_locked(config, out, algo, mode, steps, envs, seed, resume, overrides, force, progress)


def _train_locked(config, out, algo, mode, steps, envs, seed, resume, overrides, force, progress) -> dict:
    """The body of :func:`train`, with OUT locked.

    CONFIG is a learning config, or a mixed one (``[rl] mix = [...]``, docs/RL.md): then the
    ships are split evenly over its parts, each part its own run config (case, TDC gains), and
    one policy is trained on all of them through one :class:`MixedShipsVecEnv`."""
    try:
        has_rl = "rl" in load_raw(config) or any(str(o).strip().startswith("rl.") for o in overrides)
    except ConfigError:
        has_rl = True   # _load reports the file's problem in its own words
    if not has_rl and (algo is None or steps is None):
        raise ConfigError(f"{config}: no [rl] table; rl train needs one (algorithm, steps, environment: "
                          "docs/RL.md, e.g. research/learning/rl_case1.toml) or --algo and --steps")
    name, parts, rl, mixed = _load(config, overrides, seed, algo, mode, steps, envs)
    if resume is not None:
        rp = Path(resume)
        if rp.is_dir():
            raise ConfigError(f"--resume {str(resume)!r} is a folder; expected an SB3 checkpoint (.zip), e.g. "
                              f"{str(rp / 'model_final.zip')!r}")
        if not rp.exists():
            raise ConfigError(f"--resume: {str(resume)!r} does not exist")
        if not rp.is_file():
            raise ConfigError(f"--resume {str(resume)!r} is not a regular file; expected an SB3 checkpoint (.zip)")
        saved = saved_rl_table(rp)
        was = saved.get("env", {}).get("mode") if isinstance(saved.get("env"), dict) else None
        if was is not None and was != rl.env.mode:
            raise ConfigError(f"--mode {rl.env.mode!r}: the checkpoint {str(resume)!r} was trained in mode "
                              f"{was!r} (its config.toml); resume in the same mode")
        was_algo = saved.get("algo")
        if was_algo is not None and was_algo != rl.algo:
            raise ConfigError(f"--algo {rl.algo!r}: the checkpoint {str(resume)!r} was trained with {was_algo!r}")
    cfg = parts[0][1]                    # the model's seed and threads: the first part's
    torch.set_num_threads(cfg.threads if cfg.threads > 0 else 1)   # 0 (auto): one thread, as the eager runner
    n_envs, total = rl.hyper["n_envs"], rl.hyper["n_timesteps"]
    if mixed is None:
        vec = ShipsVecEnv.make(n_envs, config=cfg, **rl.env.to_dict())
    else:
        vec = MixedShipsVecEnv([ShipsVecEnv.make(n_envs // len(parts), config=c, **rl.env.to_dict())
                                for _, c in parts])
    env = VecMonitor(vec)
    dest = Path(out)
    tb = str(dest / "tensorboard")   # set to the folder the run writes into below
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

    # with --force into a folder that holds a run: the new run is written into a staging folder
    # inside it and replaces the old run only when it is complete (fresh_out), so a run that fails
    # (a full disk, an interrupt) leaves the old run whole
    with fresh_out(dest, force) as w:
        model.tensorboard_log = str(w / "tensorboard")   # SB3 opens its event writer in learn()
        meta = run_meta(cfg, {"algo": rl.algo, "mode": rl.env.mode, "n_envs": n_envs, "steps": total,
                              "resume": str(resume or ""), "stable_baselines3_version": stable_baselines3.__version__,
                              "gymnasium_version": gymnasium.__version__})
        if mixed is None:
            text = saved_config_text(cfg, rl, meta)
        else:   # config.toml names the parts; each part's resolved learning config sits beside it
            meta["mix"] = [f"{label}: {Path(f).name}, ships {i * (n_envs // len(parts))}.."
                           f"{(i + 1) * (n_envs // len(parts)) - 1}" for i, ((label, _), f) in
                           enumerate(zip(parts, mixed["mix"]))]
            for label, c in parts:
                atomic_write_text(w / f"config_{label}.toml", saved_config_text(c, rl, meta))
            head = {k: mixed[k] for k in ("name", "description") if k in mixed}
            text = tomli_w.dumps({"meta": meta, **head, "seed": cfg.seed,
                                  "rl": {"mix": [f"config_{label}.toml" for label, _ in parts]}})
        atomic_write_text(w / "config.toml", text)
        tracking = TrackingCallback(text)
        callbacks = CallbackList([
            CheckpointCallback(save_freq=max(1, rl.checkpoint_every // n_envs), save_path=str(w / "checkpoints"),
                               name_prefix="rl_model", save_replay_buffer=rl.save_replay_buffer and rl.algo == "sac"),
            tracking, TqdmCallback(progress, desc=f"{name} {rl.algo}")])
        t0 = time.perf_counter()
        try:
            model.learn(total_timesteps=total, callback=callbacks, tb_log_name=rl.algo.upper(),
                        reset_num_timesteps=resume is None)
        finally:
            model.logger.close()          # flushes the TensorBoard events
        wall = time.perf_counter() - t0
        tmp = w / ".model_final.tmp.zip"
        model.save(str(tmp))
        os.replace(tmp, w / "model_final.zip")
        _write_episodes(w / "episodes.csv", tracking.rows)
        policies = []
        for label, c in parts:
            fname = "policy.toml" if mixed is None else f"policy_{label}.toml"
            _write_policy_config(w, c, meta, fname, checkpoint=dest / "model_final.zip")
            policies.append(str(dest / fname))
    last = tracking.rows[-n_envs:] if tracking.rows else []
    return {"algo": rl.algo, "mode": rl.env.mode, "n_envs": n_envs, "timesteps": int(model.num_timesteps),
            "episodes": len(tracking.rows), "wall_time_s": wall, "out": str(dest), "policies": policies,
            "last_rmse_pos": (sum(r["rmse_pos"] for r in last) / len(last)) if last else float("nan")}


def _write_episodes(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _write_policy_config(out: Path, cfg, meta: dict, fname: str = "policy.toml",
                         checkpoint: Path | None = None) -> None:
    """``out/fname``: a run config of the trained policy; ``checkpoint``: the model's final path
    (default ``out/model_final.zip``; the run folder's, when ``out`` is a staging folder)."""
    pcfg = copy.deepcopy(cfg)
    pcfg.name = f"{cfg.name}_policy"
    pcfg.controller.kind = "policy"
    pcfg.controller.params = {"checkpoint": str(Path(checkpoint or out / "model_final.zip").resolve())}
    atomic_write_text(out / fname, "# acship simulate this file to run the trained policy "
                      "(docs/RL.md); the [rl] options come from config.toml beside the checkpoint\n"
                      + config_to_toml(pcfg, meta))
