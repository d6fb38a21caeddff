"""Writing a run's folder: trajectory.npz, metrics.json, config.toml.

Each file is written atomically (temporary file, then rename), so a run
killed at any moment leaves whole files or none.  TensorBoard events go to a
temporary folder that is moved to ``tensorboard/`` when the run ends;
``config.toml`` is written last, so a folder with it is a whole run.  A folder
with any output or leftover of a run is refused without ``--force``, which
clears it first; an error before a run starts leaves no empty folder behind.
"""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
from pathlib import Path

import torch

from .._version import __version__
from ..config.load import config_to_toml
from ..errors import ConfigError, OutputExists
from ..io.atomic import (
    atomic_write_json,
    atomic_write_npz,
    atomic_write_text,
    clear_run,
    holds_run,
    move_into_place,
    out_lock,
    removed_if_left_empty,
    sigint_deferred,
    swap_in,
    temp_dir,
)
from ..io.lean import FORMAT_VERSION, pack


def check_out(out: str | Path, flag: str = "--out") -> Path:
    """``out`` usable as an output folder (missing, or a folder); a ConfigError naming it otherwise."""
    if not str(out).strip():
        raise ConfigError(f"{flag} {str(out)!r}: expected a folder name (an empty one would write into the "
                          "current directory)")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{flag} {str(out)!r} is a file; expected a folder (created when missing)")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):   # before the run, not after it is computed
        raise ConfigError(f"{flag} {str(out)!r}: no permission to write into it")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{flag} {str(out)!r}: {str(parent)!r} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK) and not out.exists():
                raise ConfigError(f"{flag} {str(out)!r}: no permission to create it in {str(parent)!r}")
            break
    return out


def prepare_out(out: str | Path, force: bool = False) -> Path:
    """The run folder ``out``, made and empty of an old run (which needs ``force``)."""
    out = check_out(out)
    if holds_run(out):
        if not force:
            raise OutputExists(f"--out {str(out)!r} already holds a run; pass --force to overwrite it")
        clear_run(out)  # old files the new run would not rewrite must not stay beside it
    out.mkdir(parents=True, exist_ok=True)
    return out


@contextlib.contextmanager
def fresh_out(out: str | Path, force: bool = False, flag: str = "--out"):
    """The folder a new run writes into: ``out`` itself when it holds no run; with ``force``, a
    staging folder inside it whose whole run replaces the old one only when the block ends
    without error (:func:`swap_in`), so a run that fails (a full disk) leaves the old run whole;
    without ``force``, an OutputExists."""
    out = check_out(out, flag)
    if not holds_run(out):
        out.mkdir(parents=True, exist_ok=True)
        yield out
        return
    if not force:
        raise OutputExists(f"{flag} {str(out)!r} already holds a run; pass --force to overwrite it")
    stage = temp_dir(out, "new")
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    swap_in(stage, out)


def run_meta(cfg, extra: dict | None = None) -> dict:
    """The ``[meta]`` table of a run: acship, torch and Python versions, the seed, ``extra``."""
    from .._version import environment

    meta = {"acship_version": __version__, "seed": cfg.seed, "torch_version": torch.__version__,
            "python": platform.python_version(), "environment": environment()}
    meta.update(extra or {})
    return meta


def plugin_record(cfg, out: Path) -> tuple[list, dict]:
    """(plugins, hashes) as a run folder stores them: a file plugin relative to the folder (so a
    moved or shared pair of run and plugin still finds it) with the SHA-256 of its text, a module
    name as it is."""
    import hashlib

    from ..config.plugins import is_file_plugin

    if out.name.startswith(".new.") and out.name.endswith(".tmp"):   # fresh_out's stage: the run's home is above
        out = out.parent
    plugins, hashes = [], {}
    for p in cfg.plugins:
        if not is_file_plugin(p):
            plugins.append(p)
            continue
        try:
            rel = os.path.relpath(p, out.resolve())
        except ValueError:   # another drive (Windows): only the absolute path can name it
            rel = p
        plugins.append(rel)
        try:
            hashes[rel] = hashlib.sha256(Path(p).read_bytes()).hexdigest()
        except OSError:
            hashes[rel] = ""
    return plugins, hashes


def write_run(out: str | Path, result, extra_meta: dict | None = None) -> Path:
    """Write a run's result (config, metrics, arrays, weights) to the folder ``out``; the folder."""
    import dataclasses

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    if cfg.plugins:   # relative to the run folder, with their hashes (runs.saved resolves them back)
        plugins, hashes = plugin_record(cfg, out)
        extra_meta = {**(extra_meta or {}), "plugin_sha256": hashes}
        cfg = dataclasses.replace(cfg, plugins=plugins)
    if cfg.record.trajectories:
        # lean storage (eta_d once, u_tdc only where it differs from U, record.dtype): acship.io.lean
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
    from .backend import choose_backend
    from .build import resolve_device
    from .runner import validate_config

    cfg = validate_config(cfg)
    resolve_device(cfg.device)  # a bad --device fails before the output folder is made
    backend = choose_backend(cfg)   # before the folder is touched: a refused engine writes nothing
    with removed_if_left_empty(check_out(out)), out_lock(out), fresh_out(out, force) as out:
        if backend.fused:
            return _run_fused_to_folder(cfg, out, progress, backend.lib)
        return _run_into(cfg, out, progress)


def _run_into(cfg, out: Path, progress: bool):
    from .build import cpu_threads, torch_threads
    from .runner import Simulation

    sim = Simulation(cfg)
    log = tb_tmp = None
    try:
        if cfg.log.tensorboard:
            from ..logging.tblog import RunLogger

            tb_tmp = temp_dir(out, "tensorboard")  # moved into place when the run is whole
            log = RunLogger(tb_tmp, cfg, scalars=sim.controller.tensorboard_scalars)
        try:
            with torch_threads(cpu_threads(cfg)):
                result = sim.run(progress=progress, log=log)
        finally:
            if log is not None:
                log.close()
        if log is not None:
            log.final(result)
            move_into_place(tb_tmp, out / "tensorboard")
            tb_tmp = None
    finally:
        if tb_tmp is not None:  # interrupted or failed: no partial event file stays
            shutil.rmtree(tb_tmp, ignore_errors=True)
    write_run(out, result)  # config.toml last: a folder with it holds a whole run
    return result


def _run_fused_to_folder(cfg, out: Path, progress: bool, lib):
    """The run in the fused kernel, its TensorBoard events written afterwards from the recorded
    arrays (the same per-step tags, at the recorded steps)."""
    from .fused_backend import run_fused
    from .runner import warn_once

    warn_once(cfg)
    result = run_fused(cfg, lib=lib, progress=progress)
    if cfg.log.tensorboard:
        from ..control.base import CONTROLLERS
        from ..logging.tblog import RunLogger, log_recorded

        scalars = CONTROLLERS.get(cfg.controller.kind).tensorboard_scalars
        tb_tmp = temp_dir(out, "tensorboard")   # moved into place when whole, as the eager path does
        with sigint_deferred():   # a replay of the finished run: a Ctrl-C waits for it, no writer thread outlives it
            try:
                log = RunLogger(tb_tmp, cfg, scalars=scalars)   # the config text, then closed
                log.close()
                log_recorded(tb_tmp, cfg, result.arrays, scalars)
                log.final(result)
                move_into_place(tb_tmp, out / "tensorboard")
            except BaseException:
                shutil.rmtree(tb_tmp, ignore_errors=True)
                raise
    write_run(out, result)
    return result
