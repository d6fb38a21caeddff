"""Finding and loading the configs of the RL parts: case presets, learning configs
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
    """The repository's research/configs folder."""
    return Path(__file__).resolve().parents[2] / "research" / "configs"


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
    """Refuse a run config the RL environment cannot run (sensors or an estimator: it observes the truth)."""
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
            rl = data.get("rl")
            if isinstance(rl, dict) and is_mixed(rl):      # a mixed run: the parts share one [rl] table
                first = c.parent / rl["mix"][0] if rl["mix"] else None
                if first is not None and first.is_file():
                    part = tomllib.loads(first.read_text()).get("rl")
                    if isinstance(part, dict):
                        return part
            elif isinstance(rl, dict):
                return rl
    return {}


# --------------------------------------------------------------------------- mixed-case training
MIX_TOP_KEYS = ("name", "description", "seed", "rl")


def is_mixed(raw_rl: dict) -> bool:
    """True for an ``[rl]`` table that mixes several configs (``rl.mix``)."""
    return isinstance(raw_rl, dict) and "mix" in raw_rl


def load_mixed_config(path, overrides: list[str] | None = None,
                      seed: int | None = None) -> tuple[dict, list[tuple[Path, RunConfig, dict]]]:
    """A mixed learning config: ``[rl] mix = ["a.toml", "b.toml", ...]`` (docs/RL.md, "Mixed cases").

    Returns (the mixed file's own table: name, seed, mix as absolute paths; [(part file, run config,
    raw `[rl]` table)] in the order of ``mix``).  Each part is a learning config of its own (a
    run config plus an `[rl]` table), loaded as :func:`load_learning_config` loads one, with the
    same ``--set`` overrides and seed (``seed``, else the mixed file's, else the part's own).
    The mixed file itself holds only name, description, seed and ``[rl] mix``; checking that the
    parts agree on their `[rl]` tables is the caller's (:func:`acship.rl.train.train`), once the
    CLI's --algo / --mode / --steps / --envs are applied.
    """
    path = Path(path)
    raw = load_raw(path)
    for key in raw:
        if key not in MIX_TOP_KEYS:
            raise ConfigError(f"{path}: a mixed learning config ([rl] mix) holds only "
                              f"{', '.join(MIX_TOP_KEYS)}; found '{key}' (put run-config keys in the parts)")
    rl = raw.get("rl", {})
    extra = [k for k in rl if k != "mix"]
    if extra:
        raise ConfigError(f"unknown key 'rl.{extra[0]}' in a mixed learning config: its [rl] table holds only "
                          "mix (every other rl key comes from the parts, which must agree)")
    mix = rl["mix"]
    if not isinstance(mix, list) or len(mix) < 2 or not all(isinstance(m, str) and m for m in mix):
        raise ConfigError(f"rl.mix: expected a list of two or more learning-config files, got {mix!r}")
    if seed is None and raw.get("seed") is not None:
        seed = raw["seed"]
    parts = []
    for i, entry in enumerate(mix):
        file = (path.parent / entry).resolve()
        if not file.is_file():
            raise ConfigError(f"rl.mix[{i}]: {entry!r} is not a file (paths are relative to {path.name})")
        part_raw = load_raw(file)
        if is_mixed(part_raw.get("rl", {})):
            raise ConfigError(f"rl.mix[{i}]: {entry!r} is itself a mixed config; mixes do not nest")
        cfg, part_rl = load_learning_config(file, overrides, seed=seed)
        parts.append((file, cfg, part_rl))
    own = {"name": raw.get("name", path.stem), "seed": seed if seed is not None else parts[0][1].seed,
           "mix": [str(p[0]) for p in parts]}
    if "description" in raw:
        own["description"] = raw["description"]
    return own, parts


def first_difference(a, b, prefix: str = "") -> str | None:
    """The first dotted key at which two nested tables differ, with both values; None if equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{prefix}{k}: set in one part only"
            d = first_difference(a[k], b[k], f"{prefix}{k}.")
            if d is not None:
                return d
        return None
    return None if a == b else f"{prefix.rstrip('.')}: {a!r} against {b!r}"
