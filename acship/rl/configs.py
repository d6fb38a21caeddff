"""Finding and loading the configs of the RL parts (issue 14): case presets, learning configs
(a run config plus an `[rl]` table), and the saved config of a training run folder.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

from ..config import ConfigError, RunConfig, apply_overrides, config_from_dict, load_raw, merge
from .options import split_rl_table

CASES = {"case1": "case1_tdc.toml", "case2": "case2_tdc.toml"}


def presets_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "research" / "configs"


def learning_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "research" / "learning"


def resolve_config(case: str | None = None, config=None) -> tuple[RunConfig, dict]:
    """(run config, raw `[rl]` table) from the environments' ``case`` / ``config`` arguments.

    config None: the case's preset (research/configs/case1_tdc.toml or case2_tdc.toml); a dict:
    raw entries merged over the case's preset as ``base =`` merges; a path: that TOML file
    (which names its case through ``base = ...``; giving ``case`` too is an error); a RunConfig:
    used as it is.  An `[rl]` table in the file or dict is split off and returned.
    """
    if isinstance(config, RunConfig):
        if case is not None:
            raise ConfigError("case: give case or a RunConfig, not both")
        cfg, rl = config, {}
    else:
        if config is None or isinstance(config, dict):
            name = case or "case1"
            if name not in CASES:
                raise ConfigError(f"case: {name!r} is not allowed; allowed values: "
                                  + ", ".join(repr(c) for c in CASES))
            raw = load_raw(presets_dir() / CASES[name])
            if config:
                raw = merge(raw, config)
        elif isinstance(config, (str, os.PathLike)):
            if case is not None:
                raise ConfigError("case: give case or a config file, not both (a file names its case "
                                  "through base = ...)")
            raw = load_raw(config)
        else:
            raise ConfigError(f"config: expected a path, a table or None, got {type(config).__name__}")
        raw, rl = split_rl_table(raw)
        cfg = config_from_dict(raw)
    check_env_config(cfg)
    return cfg, rl


def check_env_config(cfg: RunConfig) -> None:
    if cfg.sensors.enabled or cfg.estimator.kind != "none":
        raise ConfigError("sensors.enabled / estimator.kind: the RL environment observes the true state; "
                          "evaluate a trained policy under sensors with acship simulate instead")


def load_learning_config(path, overrides: list[str] | None = None, **top) -> tuple[RunConfig, dict]:
    """(run config, raw `[rl]` table) of a research/learning/rl_*.toml file; ``--set`` overrides
    may name run-config keys and `rl.*` keys alike; ``top`` sets top-level keys (seed) when not None."""
    raw = apply_overrides(load_raw(path), overrides or [])
    raw, rl = split_rl_table(raw)
    raw.update({k: v for k, v in top.items() if v is not None})
    cfg = config_from_dict(raw)
    check_env_config(cfg)
    return cfg, rl


def saved_rl_table(checkpoint: Path, run_config: str | None = None) -> dict:
    """The `[rl]` table of the training run that wrote ``checkpoint``: ``run_config`` if given,
    else config.toml beside the checkpoint or one folder up (checkpoints/ sits in the run
    folder); {} when there is none."""
    if run_config is not None:
        candidates = [Path(run_config)]
        if not candidates[0].is_file():
            raise ConfigError(f"controller.params.run_config: {run_config!r} does not exist")
    else:
        candidates = [checkpoint.parent / "config.toml", checkpoint.parent.parent / "config.toml"]
    for c in candidates:
        if c.is_file():
            try:
                data = tomllib.loads(c.read_text())
            except tomllib.TOMLDecodeError as exc:
                raise ConfigError(f"{c}: not valid TOML ({exc})") from None
            if isinstance(data.get("rl"), dict):
                return data["rl"]
    return {}
