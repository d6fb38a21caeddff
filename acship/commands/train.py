"""``acship train`` and ``acship evaluate`` (issue 3, item 7).

train: N episodes of the same B ships, each with fresh disturbance noise
(episode index e seeds the noise streams), every ship's actor and critic
weights carried from one episode to the next, as Si and Wang carry them
across trials.  Documented choice: the learning-rate counter of D28 is
carried too, so the schedule continues (after the first 100 control steps
it sits at the floor); each episode starts with no stored c(t - h) (no
critic step at its first control step, D23).

evaluate: held-out episodes (noise streams 10000 + e, never used by train),
starting from a checkpoint's weights, learning on or ``--frozen``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from ..config import ConfigError, config_to_toml, load_config
from ..controllers import build_controller
from ..io import atomic_write_bytes, atomic_write_json, atomic_write_npz
from ..outputs import prepare_out, run_meta, write_run
from ..runner import Simulation

EVAL_EPISODE_OFFSET = 10_000
SUMMARY_METRICS = ("rmse_x_all", "rmse_y_all", "rmse_psi_all", "rmse_x_after", "rmse_y_after",
                   "rmse_psi_after", "effort_all", "tv_all")


def _cfg(args):
    cfg = load_config(args.config, args.set, batch=args.batch, seed=args.seed, device=args.device)
    if cfg.controller.kind != "actdc":
        raise ConfigError(f"controller.kind: {args.command} needs 'actdc' (a learning controller), "
                          f"got {cfg.controller.kind!r}")
    return cfg


def save_checkpoint(path: Path, cfg, controller, episode: int, metrics: dict) -> None:
    """A checkpoint loadable with torch.load(weights_only=True) (and an .npz twin)."""
    ln = controller.learner
    weights = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in ln.export().items()}
    state = {"weights": weights, "k_global": int(ln.k_global), "episode": int(episode),
             "config_toml": config_to_toml(cfg, run_meta(cfg)), "metrics": {k: float(v) for k, v in metrics.items()}}
    import io

    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(path, buf.getvalue())
    atomic_write_npz(path.with_suffix(".npz"), k_global=np.int64(ln.k_global), episode=np.int64(episode),
                     **{k: v.numpy() for k, v in weights.items()})


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--weights {str(path)!r} does not exist")
    if path.suffix == ".npz":
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        return {"weights": {k: v for k, v in arrays.items() if k.startswith(("W_", "b_"))},
                "k_global": int(arrays.get("k_global", 0)), "episode": int(arrays.get("episode", -1))}
    state = torch.load(path, weights_only=True, map_location="cpu")
    state["weights"] = {k: v.numpy() for k, v in state["weights"].items()}
    return state


def _episode_summary(result) -> dict:
    return {k: result.aggregate[k]["mean"] for k in SUMMARY_METRICS} | {"n_diverged": len(result.diverged)}


def cmd_train(args) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
    cfg = _cfg(args)
    out = prepare_out(args.out, args.force)
    controller = build_controller(cfg, seed=cfg.seed)
    ep_log = None
    if cfg.log.tensorboard:
        from ..tblog import EpisodeLogger

        ep_log = EpisodeLogger(out / "tensorboard")
    history = []
    try:
        for ep in range(args.episodes):
            result = Simulation(cfg, controller=controller, episode=ep).run(progress=not args.no_progress)
            summary = _episode_summary(result)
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


def controller_from_checkpoint(cfg, state: dict, frozen: bool):
    controller = build_controller(cfg, seed=cfg.seed)
    dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
    controller.reset(cfg.batch, dtype, torch.device(cfg.device))
    weights = dict(state["weights"])
    B_ck = next(iter(weights.values())).shape[0]
    if B_ck != cfg.batch:
        if B_ck != 1:
            raise ConfigError(f"batch: the checkpoint holds {B_ck} ships; evaluate with --batch {B_ck} "
                              "(or train one ship to broadcast it)")
        weights = {k: np.repeat(v, cfg.batch, axis=0) for k, v in weights.items()}
    controller.learner.load(weights)
    controller.learner.k_global = int(state.get("k_global", 0))
    controller.frozen = frozen
    controller.learner.learning = not frozen
    return controller


def cmd_evaluate(args) -> int:
    cfg = _cfg(args)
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
        summaries.append({"episode": ep, **_episode_summary(result)})
    atomic_write_json(out / "episodes.json", summaries)
    s = summaries[-1]
    print(f"acship evaluate: {'frozen' if args.frozen else 'learning'}, RMSE x {s['rmse_x_all']:.4g} "
          f"y {s['rmse_y_all']:.4g} psi {s['rmse_psi_all']:.4g} -> {out}")
    return 0
