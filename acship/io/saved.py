"""Reading a saved run folder back: config, arrays, per-ship metrics, weights (``acship.load_run``).

:func:`load_run` reads every format the project has written (:mod:`acship.io.lean`: version 1,
the first format, and version 2) and returns the arrays in one shape, the in-memory one of a
:class:`~acship.engine.runner.RunResult`:

- state arrays (``eta``, ``nu``, ``eta_d``, an observer's ``z``, ``eta_hat``, ``P_eta`` ...):
  (S_state, B, ...) at the times ``t`` (s);
- input arrays (``U``, ``gamma``, ``gamma_tilde``, a controller's ``u_tdc``, ``u_ac``, ``J`` ...):
  (S_input, B, ...) at the times ``input_step_index * sim.dt``;
- ``eta_d`` (S_state, B, 3): a read-only broadcast view of the one path (version 2 stores it
  once); ``RunData.eta_d_path`` is that path, (S_state, 3);
- ``u_tdc`` of a TDC run: the ``U`` array itself where the file left it out as equal;
- floats as stored (float64, or float32 with ``record.dtype = "float32"``).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import RunConfig, config_from_dict
from ..errors import ConfigError
from .lean import FORMAT_VERSION, unpack


@dataclass
class RunData:
    """One saved run: its config, recorded arrays and per-ship metrics."""

    folder: Path
    cfg: RunConfig
    arrays: dict
    per_ship: dict
    diverged: list
    wall_time: float
    weights: dict = field(default_factory=dict)   # "init"/"final" -> {W_a1, ...} when present
    format_version: int = 1                       # of trajectory.npz (acship.io.lean)
    meta: dict = field(default_factory=dict)      # metrics.json's [meta]: seed, episode, versions

    @property
    def h(self) -> float:
        """The control sample time h = sim.dt (s)."""
        return self.cfg.sim.dt

    @property
    def t_state(self) -> np.ndarray:
        """Times of the kept state samples, (S,) in s."""
        return np.asarray(self.arrays["t"], dtype=np.float64)

    @property
    def t_step(self) -> np.ndarray:
        """Times of the kept input samples, (S_u,) in s."""
        return np.asarray(self.arrays["input_step_index"], dtype=np.float64) * self.h

    @property
    def eta_d_path(self) -> np.ndarray:
        """The reference path eta_d(t_k), (S_state, 3) (the same for every ship)."""
        return np.asarray(self.arrays["eta_d"])[:, 0]

    @property
    def batch(self) -> int:
        """Ships in the run (B)."""
        return int(self.cfg.batch)

    def tracking_error(self) -> np.ndarray:
        """e = eta_d - eta (eq. 5), yaw wrapped to [-pi, pi) (D15): (S_state, B, 3), a new array."""
        e = np.asarray(self.arrays["eta_d"], dtype=np.float64) - np.asarray(self.arrays["eta"], dtype=np.float64)
        e[..., 2] = np.remainder(e[..., 2] + math.pi, 2 * math.pi) - math.pi
        return e

    def has(self, *names) -> bool:
        """Whether the run recorded every one of the arrays ``names``."""
        return all(n in self.arrays for n in names)


def load_config_toml(path: Path) -> RunConfig:
    """A run folder's config.toml as a config; a ConfigError naming the file when it is not one."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{str(path)!r}: not a readable config ({type(exc).__name__}: {exc})") from None
    data.pop("meta", None)
    plugins = data.get("plugins")
    if isinstance(plugins, list) and plugins:   # stored relative to the run folder (runs.folders.plugin_record)
        from ..config.plugins import is_file_plugin, resolve_plugin

        resolved = [resolve_plugin(p, Path(path).parent) if isinstance(p, str) and p.strip() else p
                    for p in plugins]
        data["plugins"] = [p for p in resolved if not (isinstance(p, str) and is_file_plugin(p))
                           or Path(p).is_file()]   # a moved run: what --plugin registered may stand in
        missing = [p for p in resolved if p not in data["plugins"]]
    else:
        missing = []
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        if missing or plugins:   # reading a run's arrays and metrics never needs its plugins
            return unchecked_config(data)
        raise ConfigError(f"{str(path)!r}: {exc}") from None


def unchecked_config(data: dict, cls=RunConfig):
    """A config built from a saved run's table as it is, without the registry and range checks:
    for reading the run (arrays, metrics, figures) where the plugins that defined its parts are not
    at hand.  Running it again needs them (``--plugin``)."""
    import dataclasses

    obj = cls()
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        v = data[f.name]
        if dataclasses.is_dataclass(getattr(obj, f.name)) and isinstance(v, dict):
            v = unchecked_config(v, type(getattr(obj, f.name)))
        setattr(obj, f.name, v)
    return obj


def _read_npz(path: Path, text: tuple = ("same_as",)) -> dict:
    """Every array of an .npz file, each numeric but those named in ``text`` (acship.io.lean's
    ``same_as`` pairs are strings); a ConfigError naming the file (and the array)
    when it is truncated, not an .npz, or holds text or objects."""
    import zipfile

    try:
        with np.load(path) as z:
            stored = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, AttributeError) as exc:
        raise ConfigError(f"{str(path)!r}: cannot read it ({type(exc).__name__}: {exc}); "
                          "the file is truncated or not an array file written by acship") from None
    for k, v in stored.items():
        if not isinstance(v, np.ndarray) or v.dtype.kind not in ("biufU" if k in text else "biuf"):
            raise ConfigError(f"{str(path)!r}: array {k!r} has dtype {getattr(v, 'dtype', type(v).__name__)}; "
                              "allowed: numbers (bool, int, float)")
    return stored


def load_run(folder: str | Path) -> RunData:
    """A run folder written by ``acship simulate`` (or a sweep cell, a reproduce run)."""
    folder = Path(folder)
    for name in ("config.toml", "trajectory.npz", "metrics.json"):
        if not (folder / name).is_file():
            why = " (a run with record.trajectories = false writes none)" if name == "trajectory.npz" else ""
            if (folder / "last_episode").is_dir():
                why = f"; a train folder's last run is {str(folder / 'last_episode')!r}"
            elif (folder / "cells").is_dir():
                why = f"; a sweep's runs are the folders under {str(folder / 'cells')!r}"
            raise ConfigError(f"{str(folder)!r} is not a run folder: it has no {name}{why}")
    cfg = load_config_toml(folder / "config.toml")
    stored = _read_npz(folder / "trajectory.npz")
    try:
        m = json.loads((folder / "metrics.json").read_text())
        if not isinstance(m, dict) or not isinstance(m.get("per_ship", {}), dict):
            raise ValueError("expected a table with per_ship")
    except (OSError, ValueError) as exc:  # a truncated or foreign file: one line naming it
        raise ConfigError(f"{str(folder / 'metrics.json')!r}: cannot read it ({type(exc).__name__}: {exc})") from None
    try:
        arrays, version = unpack(stored, str(folder / "trajectory.npz"))
    except (KeyError, IndexError, TypeError) as exc:
        raise ConfigError(f"{str(folder / 'trajectory.npz')!r}: not the arrays of a run ({type(exc).__name__}: "
                          f"{exc})") from None
    if int(m.get("format_version", 1)) > FORMAT_VERSION:
        raise ConfigError(f"{str(folder / 'metrics.json')!r}: format_version {m['format_version']} is newer than "
                          f"this acship reads (1 .. {FORMAT_VERSION}); update acship")
    per_ship = {k: np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
                for k, vals in m["per_ship"].items()}
    weights = {}
    for tag in ("init", "final"):
        p = folder / f"weights_{tag}.npz"
        if p.exists():
            weights[tag] = _read_npz(p)
    return RunData(folder, cfg, arrays, per_ship, m.get("diverged", []), float(m.get("wall_time_s", 0.0)),
                   weights, version, dict(m.get("meta", {})))
