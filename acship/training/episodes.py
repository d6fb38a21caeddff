"""Episodes of one controller: ``train`` (weights carried) and ``evaluate`` (held-out noise).

train: N episodes of the same B ships, each with fresh disturbance noise
(episode index e seeds the noise streams), every ship's trainable state
(the actor and critic weights, the D28 learning-rate state) carried from one
episode to the next, as Si and Wang carry them across trials.  Documented
choice: the learning-rate counter of D28 is carried too, so the schedule
continues (after the first 100 control steps it sits at the floor); each
episode starts with no stored c(t - h) (no critic step at its first control
step, D23).

evaluate: held-out episodes (noise streams 10000 + e, never used by train),
starting from a checkpoint's state, learning on or frozen.

Both run each episode through :func:`run_episode`, on the backend the ``engine`` key picks
(:func:`acship.engine.backend.choose_backend`): in the fused kernel the controller's state
(weights, the D28 counter) goes in and, when learning, comes back; on the eager engine the
controller itself is stepped.  The two are equal to 1e-10 (tests/test_train.py).

Nothing here names a controller: any registered controller whose class says
``learns = True`` and implements ``state_dict`` / ``load_state_dict`` trains.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from ..config.load import config_to_toml
from ..control.base import CONTROLLERS, build_controller
from ..engine.backend import choose_backend
from ..engine.build import DTYPES
from ..engine.folders import run_meta
from ..engine.fused_backend import run_fused
from ..engine.runner import Simulation, warn_once
from ..errors import ConfigError
from ..io.atomic import atomic_write_bytes, atomic_write_npz

EVAL_EPISODE_OFFSET = 10_000
SUMMARY_METRICS = ("rmse_x_all", "rmse_y_all", "rmse_psi_all", "rmse_x_after", "rmse_y_after",
                   "rmse_psi_after", "effort_all", "tv_all")


def require_learning_controller(cfg, command: str) -> None:
    """Refuse a controller that does not learn for ``command`` (naming the ones that do)."""
    cls = CONTROLLERS.get(cfg.controller.kind)
    if not cls.learns:
        learning = [n for n, c in CONTROLLERS.items() if c.learns]
        raise ConfigError(f"controller.kind: {command} needs a learning controller "
                          f"({', '.join(repr(n) for n in learning)}), got {cfg.controller.kind!r}")


def episode_summary(result) -> dict:
    """One episode's summary: the mean of each summary metric and the count of diverged ships."""
    return {k: result.aggregate[k]["mean"] for k in SUMMARY_METRICS} | {"n_diverged": len(result.diverged)}


def save_checkpoint(path: Path, cfg, controller, episode: int, metrics: dict) -> None:
    """A checkpoint loadable with torch.load(weights_only=True), and an .npz twin of its arrays."""
    state = controller.state_dict()
    ck = {**state, "episode": int(episode), "config_toml": config_to_toml(cfg, run_meta(cfg)),
          "metrics": {k: float(v) for k, v in metrics.items()}}
    buf = io.BytesIO()
    torch.save(ck, buf)
    atomic_write_bytes(path, buf.getvalue())
    npz = {k: v.numpy() for k, v in state.get("weights", {}).items()}
    atomic_write_npz(path.with_suffix(".npz"), k_global=np.int64(state.get("k_global", 0)),
                     episode=np.int64(episode), **npz)


def load_checkpoint(path: str | Path) -> dict:
    """{'weights': arrays, 'k_global', 'episode'} of a weights file (``.npz``) or a checkpoint (``.pt``)."""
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


def run_episode(cfg, controller, episode: int, learning: bool = True, progress: bool = False):
    """One episode of ``controller`` (a built, reset controller of ``cfg`` holding its state),
    learning on or off, the state it ends with kept in ``controller`` (what ``train`` saves).

    On the backend :func:`acship.engine.backend.choose_backend` picks for ``cfg`` (the controller is
    the config's own, so the kernel may run it).  In the kernel the controller's ``state_dict()``
    weights and D28 counter go in, the final weights and counter come back through
    ``load_state_dict``; a diverged ship's weights are those it had when it diverged, as the eager
    engine freezes it.  On the eager engine the controller is stepped itself.
    """
    controller.set_learning(learning)
    backend = choose_backend(cfg)
    if not backend.fused:
        return Simulation(cfg, controller=controller, episode=episode).run(progress=progress)
    warn_once(cfg)
    controller.reset(cfg.batch, DTYPES[cfg.dtype], torch.device(cfg.device), episode)  # as the runner starts
    state = controller.state_dict()
    weights = {k: np.asarray(v) for k, v in state.get("weights", {}).items()} or None
    result = run_fused(cfg, episode=episode, weights=weights, k_global=int(state.get("k_global", 0)),
                       learning=learning, progress=progress, lib=backend.lib)
    if learning and weights is not None:
        final = result.extra["weights_files"]["weights_final.npz"]
        controller.load_state_dict({"weights": final, "k_global": result.extra["k_global"]})
    return result


def controller_from_checkpoint(cfg, state: dict, frozen: bool):
    """A controller for ``cfg`` holding a checkpoint's state, learning on or ``frozen``."""
    controller = build_controller(cfg, seed=cfg.seed)
    controller.reset(cfg.batch, DTYPES[cfg.dtype], torch.device(cfg.device))
    controller.load_state_dict(state)
    controller.set_learning(not frozen)
    return controller
