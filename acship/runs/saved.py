"""Reading a saved run folder back: config, arrays, per-ship metrics, weights (``acship.load_run``)."""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import RunConfig, config_from_dict
from ..errors import ConfigError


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

    @property
    def h(self) -> float:
        return self.cfg.sim.dt

    @property
    def t_state(self) -> np.ndarray:
        return np.asarray(self.arrays["t"], dtype=np.float64)

    @property
    def t_step(self) -> np.ndarray:
        return np.asarray(self.arrays["input_step_index"], dtype=np.float64) * self.h

    def has(self, *names) -> bool:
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
            raise ConfigError(f"{str(folder)!r} is not a run folder: it has no {name}")
    cfg = load_config_toml(folder / "config.toml")
    with np.load(folder / "trajectory.npz") as z:
        arrays = {k: z[k] for k in z.files}
    m = json.loads((folder / "metrics.json").read_text())
    per_ship = {k: np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
                for k, vals in m["per_ship"].items()}
    weights = {}
    for tag in ("init", "final"):
        p = folder / f"weights_{tag}.npz"
        if p.exists():
            with np.load(p) as z:
                weights[tag] = {k: z[k] for k in z.files}
    return RunData(folder, cfg, arrays, per_ship, m.get("diverged", []), float(m.get("wall_time_s", 0.0)),
                   weights)
