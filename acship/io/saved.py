"""Reading a saved run folder back: config, arrays, per-ship metrics, weights (``acship.load_run``).

:func:`load_run` reads every format the project has written (:mod:`acship.io.lean`: version 1,
before issue 12, and version 2) and returns the arrays in one shape, the in-memory one of a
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
    data = tomllib.loads(Path(path).read_text())
    data.pop("meta", None)
    return config_from_dict(data)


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
    try:
        with np.load(folder / "trajectory.npz") as z:
            stored = {k: z[k] for k in z.files}
        m = json.loads((folder / "metrics.json").read_text())
    except (OSError, ValueError) as exc:  # a truncated or foreign file: one line naming it
        raise ConfigError(f"{str(folder)!r}: cannot read its run files ({type(exc).__name__}: {exc})") from None
    arrays, version = unpack(stored, str(folder / "trajectory.npz"))
    if int(m.get("format_version", 1)) > FORMAT_VERSION:
        raise ConfigError(f"{str(folder / 'metrics.json')!r}: format_version {m['format_version']} is newer than "
                          f"this acship reads (1 .. {FORMAT_VERSION}); update acship")
    per_ship = {k: np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
                for k, vals in m["per_ship"].items()}
    weights = {}
    for tag in ("init", "final"):
        p = folder / f"weights_{tag}.npz"
        if p.exists():
            with np.load(p) as z:
                weights[tag] = {k: z[k] for k in z.files}
    return RunData(folder, cfg, arrays, per_ship, m.get("diverged", []), float(m.get("wall_time_s", 0.0)),
                   weights, version, dict(m.get("meta", {})))
