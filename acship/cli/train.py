"""``acship train`` and ``acship evaluate``: thin commands over :mod:`acship.runs.episodes`."""

from __future__ import annotations

import sys

from ..config import config_to_toml, load_config
from ..control.base import build_controller
from ..errors import ConfigError
from ..runs.atomic import atomic_write_bytes, atomic_write_json
from ..runs.build import torch_threads
from ..runs.episodes import (
    EVAL_EPISODE_OFFSET,
    controller_from_checkpoint,
    episode_summary,
    load_checkpoint,
    require_learning_controller,
    save_checkpoint,
)
from ..runs.folders import prepare_out, run_meta, write_run
from ..runs.runner import Simulation

__all__ = ["EVAL_EPISODE_OFFSET", "cmd_evaluate", "cmd_train", "controller_from_checkpoint", "load_checkpoint"]


def _cfg(args):
    cfg = load_config(args.config, args.set, plugins=args.plugin, batch=args.batch, seed=args.seed,
                      device=args.device)
    require_learning_controller(cfg, args.command)
    return cfg


def cmd_train(args) -> int:
    cfg = _cfg(args)
    with torch_threads(cfg.threads if cfg.device == "cpu" else 0):
        return _train(args, cfg)


def _train(args, cfg) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
    out = prepare_out(args.out, args.force)
    controller = build_controller(cfg, seed=cfg.seed)
    ep_log = None
    if cfg.log.tensorboard:
        from ..runs.tblog import EpisodeLogger

        ep_log = EpisodeLogger(out / "tensorboard")
    history = []
    try:
        for ep in range(args.episodes):
            result = Simulation(cfg, controller=controller, episode=ep).run(progress=not args.no_progress)
            summary = episode_summary(result)
            history.append({"episode": ep, **summary})
            save_checkpoint(out / "checkpoints" / f"episode_{ep:04d}.pt", cfg, controller, ep, summary)
            if ep_log is not None:
                ep_log.episode(ep, summary)
            print(f"episode {ep}: RMSE x {summary['rmse_x_all']:.4g} y {summary['rmse_y_all']:.4g} "
                  f"psi {summary['rmse_psi_all']:.4g}", file=sys.stderr)
            atomic_write_json(out / "episodes.json", history)
    finally:
        if ep_log is not None:
            ep_log.close()
    write_run(out / "last_episode", result, {"episode": args.episodes - 1})
    atomic_write_bytes(out / "checkpoints" / "final.pt",
                       (out / "checkpoints" / f"episode_{args.episodes - 1:04d}.pt").read_bytes())
    atomic_write_bytes(out / "config.toml", config_to_toml(cfg, run_meta(cfg)).encode())
    print(f"acship train: {args.episodes} episode(s) of {cfg.batch} ship(s) -> {out}")
    return 0


def cmd_evaluate(args) -> int:
    cfg = _cfg(args)
    with torch_threads(cfg.threads if cfg.device == "cpu" else 0):
        return _evaluate(args, cfg)


def _evaluate(args, cfg) -> int:
    state = load_checkpoint(args.weights)
    out = prepare_out(args.out, args.force)
    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
    summaries = []
    for i in range(args.episodes):
        controller = controller_from_checkpoint(cfg, state, args.frozen)
        ep = EVAL_EPISODE_OFFSET + i
        result = Simulation(cfg, controller=controller, episode=ep).run(progress=not args.no_progress)
        folder = out if args.episodes == 1 else out / f"episode_{i:04d}"
        write_run(folder, result, {"episode": ep, "weights": str(args.weights), "frozen": bool(args.frozen)})
        summaries.append({"episode": ep, **episode_summary(result)})
    atomic_write_json(out / "episodes.json", summaries)
    s = summaries[-1]
    print(f"acship evaluate: {'frozen' if args.frozen else 'learning'}, RMSE x {s['rmse_x_all']:.4g} "
          f"y {s['rmse_y_all']:.4g} psi {s['rmse_psi_all']:.4g} -> {out}")
    return 0
