"""``acship train`` and ``acship evaluate``: thin commands over :mod:`acship.training.episodes`.

``train --resume`` continues an interrupted run from its last whole checkpoint
(:mod:`acship.training.checkpoints`) and ends with the files an uninterrupted run
writes; TensorBoard events go to a temporary folder moved into place at the end
(the resumed run logs the kept episodes' curves again from episodes.json).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from ..config import config_to_toml, load_config
from ..control.base import build_controller
from ..engine.build import cpu_threads, torch_threads
from ..engine.folders import check_out, fresh_out, run_meta, write_run
from ..errors import ConfigError
from ..io.atomic import (
    atomic_write_bytes,
    atomic_write_json,
    holds_run,
    leftovers,
    move_into_place,
    out_lock,
    removed_if_left_empty,
    require_kind,
    temp_dir,
)
from ..training.checkpoints import read_checkpoint, train_resume_point
from ..training.episodes import (
    EVAL_EPISODE_OFFSET,
    controller_from_checkpoint,
    episode_summary,
    load_checkpoint,
    require_learning_controller,
    run_episode,
    save_checkpoint,
)
from .summary import short_rmse

__all__ = ["EVAL_EPISODE_OFFSET", "cmd_evaluate", "cmd_train", "controller_from_checkpoint", "load_checkpoint"]


def _cfg(args):
    cfg = load_config(args.config, args.set, plugins=args.plugin, batch=args.batch, seed=args.seed,
                      device=args.device)
    require_learning_controller(cfg, args.command)
    return cfg


def episode_bar(total: int, desc: str, quiet: bool):
    """Progress over episodes on stderr (only on a terminal, none with --quiet); the runner's
    step bar shows inside it."""
    from ..logs import progress_bar

    return progress_bar(total=total, desc=desc, unit="episode", enabled=not quiet)


def say(bar, line: str) -> None:
    """A line on stderr that does not break the progress bars."""
    from tqdm import tqdm

    if bar.disable:
        print(line, file=sys.stderr)
    else:
        tqdm.write(line, file=sys.stderr)


def _on_threads(args, body) -> int:
    """``body(args, cfg)`` on the config's torch threads (restored after), as simulate runs."""
    cfg = _cfg(args)
    with torch_threads(cpu_threads(cfg)):
        return body(args, cfg)


def cmd_train(args) -> int:
    """``acship train``: episodes of a learning controller with checkpoints; exit status."""
    return _on_threads(args, _train)


def _train(args, cfg) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
    with removed_if_left_empty(check_out(args.out)), out_lock(args.out):
        if getattr(args, "resume", False) and holds_run(args.out):
            if args.force:
                raise ConfigError("--resume and --force: pass one (--resume continues the run in --out, "
                                  "--force replaces it)")
            require_kind(args.out, "train")
            return _train_into(args, cfg, Path(args.out), resume=True)
        with fresh_out(args.out, args.force) as out:   # --force: the old run goes when the new one is whole
            return _train_into(args, cfg, out, resume=False)


def _train_into(args, cfg, out: Path, resume: bool) -> int:
    start, history, controller = 0, [], None
    if resume:
        point = train_resume_point(out, cfg, args.episodes)
        if point.complete:
            print(f"acship train: {str(out)!r} already holds all {args.episodes} episode(s); nothing to do")
            return 0
        for p in leftovers(out, below=True):  # a killed run's temporary files and folders
            shutil.rmtree(p) if p.is_dir() else p.unlink()
        start, history = point.start, point.history
        if point.state is not None:
            controller = controller_from_checkpoint(cfg, point.state, frozen=False)
        print(f"acship train: resuming at episode {start} ({start} kept)", file=sys.stderr)
    if controller is None:
        controller = build_controller(cfg, seed=cfg.seed)
    ep_log = tb_tmp = None
    if cfg.log.tensorboard:
        from ..logging.tblog import EpisodeLogger

        tb_tmp = temp_dir(out, "tensorboard")  # moved into place when training ends
        ep_log = EpisodeLogger(tb_tmp)
        for h in history:  # the kept episodes' curves, as the uninterrupted run wrote them
            ep_log.episode(h["episode"], {k: float("nan") if v is None else v  # JSON null: NaN
                                          for k, v in h.items() if k != "episode"})
    bar = episode_bar(args.episodes, "acship train", args.no_progress)
    try:
        for ep in range(start, args.episodes):
            result = run_episode(cfg, controller, ep, learning=True, progress=not args.no_progress)
            summary = episode_summary(result)
            history.append({"episode": ep, **summary})
            save_checkpoint(out / "checkpoints" / f"episode_{ep:04d}.pt", cfg, controller, ep, summary)
            if ep_log is not None:
                ep_log.episode(ep, summary)
            say(bar, f"episode {ep}: {short_rmse(summary)}")
            bar.update(1)
            atomic_write_json(out / "episodes.json", history)
        if ep_log is not None:
            ep_log.close()
            move_into_place(tb_tmp, out / "tensorboard")
            tb_tmp = None
    finally:
        if ep_log is not None:
            ep_log.close()
        bar.close()
        if tb_tmp is not None:  # interrupted: no partial event file stays (resume logs them again)
            shutil.rmtree(tb_tmp, ignore_errors=True)
    write_run(out / "last_episode", result, {"episode": args.episodes - 1})
    last = out / "checkpoints" / f"episode_{args.episodes - 1:04d}"
    atomic_write_bytes(out / "checkpoints" / "final.pt", last.with_suffix(".pt").read_bytes())
    atomic_write_bytes(out / "checkpoints" / "final.npz", last.with_suffix(".npz").read_bytes())  # the .npz twin
    atomic_write_bytes(out / "config.toml", config_to_toml(cfg, run_meta(cfg)).encode())
    shown = Path(args.out)
    print(f"acship train: {args.episodes} episode(s) of {cfg.batch} ship(s) -> {shown}; last episode "
          f"{short_rmse(history[-1])}")
    print(f"  figures of the last episode: acship plot {shown / 'last_episode'}")
    return 0


def cmd_evaluate(args) -> int:
    """``acship evaluate``: episodes of a trained controller from its weights; exit status."""
    return _on_threads(args, _evaluate)


def _evaluate(args, cfg) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
    state = read_checkpoint(args.weights)
    _checkpoint_fits(cfg, state, args.weights)  # before any output exists
    with removed_if_left_empty(check_out(args.out)), out_lock(args.out), fresh_out(args.out, args.force) as out:
        return _evaluate_into(args, cfg, state, out)


#: learner keys that change what a checkpoint's weights mean without changing their shapes (other
#: hidden sizes are caught by the shapes themselves): a checkpoint fits only the same values
SHAPING_KEYS = ("actor", "bias")


def _checkpoint_fits(cfg, state, path) -> None:
    import tomllib

    text = state.get("config_toml")
    if isinstance(text, str):   # the checkpoint's own config: its network must be this config's
        saved = tomllib.loads(text).get("controller", {}).get("learner", {})
        lc = cfg.controller.learner
        for key in SHAPING_KEYS:
            if key in saved and saved[key] != getattr(lc, key):
                raise ConfigError(f"--weights {str(path)!r} does not fit this config: it was trained with "
                                  f"controller.learner.{key} = {saved[key]!r}, this config has {getattr(lc, key)!r}")
    elif cfg.controller.learner.actor == "fixed-pd" and any(str(k).startswith("W_a") for k in state["weights"]):
        raise ConfigError(f"--weights {str(path)!r}: controller.learner.actor = 'fixed-pd' has no actor network, so "
                          "the checkpoint's actor weights would be ignored; evaluate with actor = 'network'")
    try:
        controller_from_checkpoint(cfg, state, True)
    except (ConfigError, ValueError, KeyError, TypeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"--weights {str(path)!r} does not fit this config: {msg}") from None


def _evaluate_into(args, cfg, state, out: Path) -> int:
    summaries = []
    bar = episode_bar(args.episodes, "acship evaluate", args.no_progress)
    for i in range(args.episodes):
        controller = controller_from_checkpoint(cfg, state, args.frozen)
        ep = EVAL_EPISODE_OFFSET + i
        result = run_episode(cfg, controller, ep, learning=not args.frozen, progress=not args.no_progress)
        folder = out if args.episodes == 1 else out / f"episode_{i:04d}"
        write_run(folder, result, {"episode": ep, "weights": str(args.weights), "frozen": bool(args.frozen)})
        summaries.append({"episode": ep, **episode_summary(result)})
        bar.update(1)
    bar.close()
    atomic_write_json(out / "episodes.json", summaries)
    print(f"acship evaluate: {'frozen' if args.frozen else 'learning'}, {short_rmse(summaries[-1])} -> {args.out}")
    return 0
