"""Checked reading of weight files, and where an interrupted ``train`` resumes.

:func:`read_checkpoint` wraps :func:`acship.training.episodes.load_checkpoint` so that a
file that is not a checkpoint, an npz without weight arrays, or weights with NaN
or inf are one-line errors naming the file and the array, never a traceback (torch's
own message would even suggest ``weights_only=False``).

:func:`train_resume_point` reads a ``train`` output folder back: the episodes whose
checkpoint is whole and was written by this same config, so that ``train --resume``
continues from the last of them and ends where an uninterrupted run ends (the
checkpoint holds every ship's weights and the D28 counter exactly).
"""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config.load import config_to_toml, load_config
from ..errors import ConfigError
from .episodes import load_checkpoint

CHECKPOINT_RE = re.compile(r"episode_(\d{4,})\.pt$")


def read_checkpoint(path: str | Path, flag: str = "--weights") -> dict:
    """A checkpoint (.pt) or its .npz twin, checked: readable, weight arrays present, finite."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{flag} {str(p)!r} is a folder; expected a checkpoint (.pt) or its .npz twin "
                          "written by acship train")
    if not p.exists():
        raise ConfigError(f"{flag} {str(p)!r} does not exist")
    if not p.is_file():
        raise ConfigError(f"{flag} {str(p)!r} is not a regular file (a device, FIFO or socket); expected a "
                          "checkpoint (.pt) or its .npz twin written by acship train")
    try:
        state = load_checkpoint(p)
    except ConfigError:
        raise
    except Exception as exc:  # pickle, zip, torch or numpy errors: the file is not what we wrote
        kind = "an .npz of weight arrays" if p.suffix == ".npz" else "a checkpoint (.pt)"
        raise ConfigError(f"{flag} {str(p)!r} is not {kind} written by acship train "
                          f"({type(exc).__name__} while reading it)") from None
    weights = state.get("weights") if isinstance(state, dict) else None
    if not isinstance(weights, dict) or not any(str(k).startswith("W_") for k in weights):
        have = sorted(weights) if isinstance(weights, dict) else []
        raise ConfigError(f"{flag} {str(p)!r} holds no weight arrays (W_a1, W_a2, W_c1, W_c2, ...); "
                          f"it has {have or 'none'}")
    for name, arr in weights.items():
        a = np.asarray(arr)
        if a.dtype.kind not in "fiu":
            raise ConfigError(f"{flag} {str(p)!r}: array {name!r} is not numeric ({a.dtype})")
        if not np.isfinite(a).all():
            raise ConfigError(f"{flag} {str(p)!r}: array {name!r} has non-finite values (NaN or inf); "
                              "weights must be finite")
    k = state.get("k_global", 0)
    try:
        k_arr = np.asarray(k)
    except Exception:   # a foreign object: not a counter
        k_arr = np.asarray("")
    if isinstance(k, bool) or k_arr.ndim != 0 or k_arr.dtype.kind not in "iu":
        raise ConfigError(f"{flag} {str(p)!r}: k_global is {k!r}; expected an integer (the D28 step counter)")
    if int(k) < 0:
        raise ConfigError(f"{flag} {str(p)!r}: k_global is {int(k)}; expected an integer >= 0")
    text = state.get("config_toml")
    if text is not None:
        try:
            if not isinstance(text, str):
                raise TypeError(f"a {type(text).__name__}")
            tomllib.loads(text)
        except (TypeError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"{flag} {str(p)!r}: its config_toml is not a TOML config ({exc})") from None
    return state


def _resolved(toml_text: str) -> dict:
    """A saved config as the current schema resolves it (every key, defaults included; ``[meta]`` dropped).

    A checkpoint written before the schema gained a key (with its default) resolves to the same config as
    today's run of the same file, so ``--resume`` compares meanings, not texts.  Text that no longer loads
    (a key the schema dropped, a plugin gone) is compared as written, so it differs and is refused."""
    data = tomllib.loads(toml_text)
    data.pop("meta", None)
    try:
        return tomllib.loads(config_to_toml(load_config(data)))
    except ConfigError:
        return data


@dataclass
class ResumePoint:
    """Where ``train --resume`` starts: ``start`` (the first episode to run), the checkpoint
    state to start from (None: from scratch), and the history of the episodes kept."""

    start: int
    state: dict | None
    history: list = field(default_factory=list)
    complete: bool = False


def train_resume_point(out: str | Path, cfg, episodes: int) -> ResumePoint:
    """The resume point of a ``train`` folder for ``cfg`` and ``--episodes``; a ConfigError when
    the folder was trained with another config or holds more episodes than asked for."""
    out = Path(out)
    ck_dir = out / "checkpoints"
    found = sorted((int(m.group(1)), p) for p in ck_dir.glob("episode_*.pt") if (m := CHECKPOINT_RE.search(p.name)))
    try:
        history = json.loads((out / "episodes.json").read_text()) if (out / "episodes.json").is_file() else []
    except (OSError, json.JSONDecodeError):
        history = []
    want = _resolved(config_to_toml(cfg))
    last, state = -1, None
    for ep, p in found:
        if ep != last + 1 or not any(h.get("episode") == ep for h in history):
            break  # a gap, or killed between the checkpoint and episodes.json: rerun from here
        try:
            st = read_checkpoint(p, "--resume")
        except ConfigError:
            break
        if _resolved(st.get("config_toml", "")) != want:
            raise ConfigError(f"--resume: {str(out)!r} was trained with another config (see {p.name}); "
                              "pass the same config and --set values, or --force to start over")
        last, state = ep, st
    if last + 1 > episodes:
        raise ConfigError(f"--episodes: {str(out)!r} already holds {last + 1} episode(s); allowed: "
                          f"--episodes >= {last + 1} with --resume")
    history = [h for h in history if h.get("episode", -1) <= last]
    complete = (last + 1 == episodes and (ck_dir / "final.pt").is_file()
                and (out / "last_episode" / "config.toml").is_file() and (out / "config.toml").is_file())
    if complete:
        return ResumePoint(episodes, state, history, True)
    start = min(last + 1, episodes - 1)  # the last episode's run is rerun when its folder is missing
    if start == last:  # start from the checkpoint before it (or from scratch)
        prev = start - 1
        state = read_checkpoint(ck_dir / f"episode_{prev:04d}.pt", "--resume") if prev >= 0 else None
        history = [h for h in history if h.get("episode", -1) < start]
    return ResumePoint(start, state, history)
