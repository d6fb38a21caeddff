"""Writing a run's folder: trajectory.npz, metrics.json, config.toml (issue 2, 3).

Each file is written atomically (temporary file, then rename), so a run
killed at any moment leaves whole files or none.
"""

from __future__ import annotations

import platform
from pathlib import Path

import torch

from .._version import __version__
from ..config.load import config_to_toml
from ..errors import OutputExists
from .atomic import atomic_write_json, atomic_write_npz, atomic_write_text, holds_run
from .lean import FORMAT_VERSION, pack


def prepare_out(out: str | Path, force: bool = False) -> Path:
    out = Path(out)
    if holds_run(out) and not force:
        raise OutputExists(f"--out {str(out)!r} already holds a run; pass --force to overwrite it")
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_meta(cfg, extra: dict | None = None) -> dict:
    meta = {"acship_version": __version__, "seed": cfg.seed, "torch_version": torch.__version__,
            "python": platform.python_version()}
    meta.update(extra or {})
    return meta


def write_run(out: str | Path, result, extra_meta: dict | None = None) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    if cfg.record.trajectories:
        # lean storage (eta_d once, u_tdc only where it differs from U, record.dtype): acship.runs.lean
        atomic_write_npz(out / "trajectory.npz", **pack(result.arrays, cfg.record.dtype))
    for name, arrays in result.extra.get("weights_files", {}).items():
        atomic_write_npz(out / name, **arrays)
    metrics = {"format_version": FORMAT_VERSION, **result.metrics_json()}
    metrics["meta"] = run_meta(cfg, extra_meta)
    atomic_write_json(out / "metrics.json", metrics)
    atomic_write_text(out / "config.toml", config_to_toml(cfg, run_meta(cfg, extra_meta)))
    return out


def run_to_folder(cfg, out, force: bool = False, progress: bool = True):
    """Run a config and write its folder (trajectory, metrics, config, weights, TensorBoard)."""
    from .runner import Simulation, validate_config
    from .build import resolve_device, torch_threads

    cfg = validate_config(cfg)
    resolve_device(cfg.device)  # a bad --device fails before the output folder is made
    out = prepare_out(out, force)
    fast = _run_fused_to_folder(cfg, out, progress)
    if fast is not None:
        return fast
    sim = Simulation(cfg)
    log = None
    if cfg.log.tensorboard:
        from .tblog import RunLogger

        log = RunLogger(out / "tensorboard", cfg, scalars=sim.controller.tensorboard_scalars)
    try:
        with torch_threads(cfg.threads if cfg.device == "cpu" else 0):
            result = sim.run(progress=progress, log=log)
    finally:
        if log is not None:
            log.close()
    if log is not None:
        log.final(result)
    write_run(out, result)
    return result


def _run_fused_to_folder(cfg, out: Path, progress: bool):
    """The run in the fused kernel (issue 13) where it applies, its TensorBoard events written
    afterwards from the recorded arrays (the same per-step tags, at the recorded steps); None
    where the eager runner must run it."""
    import dataclasses

    from ..fused.episode import fused_engine, run_fused

    quiet = dataclasses.replace(cfg, log=dataclasses.replace(cfg.log, tensorboard=False))
    lib = fused_engine(quiet)
    if lib is None:
        return None
    result = run_fused(quiet, lib=lib, progress=progress)
    result.config = cfg
    if cfg.log.tensorboard:
        from ..control.base import CONTROLLERS
        from .tblog import RunLogger, log_recorded

        scalars = CONTROLLERS.get(cfg.controller.kind).tensorboard_scalars
        log = RunLogger(out / "tensorboard", cfg, scalars=scalars)   # the config text, then closed
        log.close()
        log_recorded(out / "tensorboard", cfg, result.arrays, scalars)
        log.final(result)
    write_run(out, result)
    return result
