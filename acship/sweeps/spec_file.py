"""The keys of a sweep file (docs/SWEEP.md), declared with the run config's field specs.

:class:`SweepFile` is the one declaration of every key a sweep file may hold (type, default, range,
meaning); :mod:`acship.sweeps.sweep_spec` checks a file's keys and whole-number settings against it
with the config loader's one-line errors, and docs/CONFIG.md's table of sweep keys is generated from it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..config.fields import check_field, opt
from ..errors import ConfigError

#: the metrics a sweep aggregates unless its file says otherwise (D31)
DEFAULT_METRICS = ("rmse_x_all", "rmse_y_all", "rmse_psi_all", "rmse_pos_all",
                   "rmse_x_after", "rmse_y_after", "rmse_psi_after", "rmse_pos_after",
                   "effort_all", "tv_all")


@dataclass
class SweepFile:
    """The keys of a sweep file (docs/SWEEP.md), one field spec each, as the run config's."""

    name: str = opt("", "Name of the sweep (default: the file's stem).")
    description: str = opt("", "A line saying what the sweep asks.")
    base: str = opt("", "The base config file, relative to the sweep file (required).")
    ships: int = opt(8, "Monte Carlo ships per cell (the batch of every cell); --ships overrides.", "D31", lo=1)
    seed: int = opt(0, "The seed of every cell (common random numbers across cells).", "D8", lo=0)
    threads: int = opt(1, "Torch threads per cell.", "", lo=1)
    metrics: object = opt(list(DEFAULT_METRICS), "Metric names to aggregate, or '*' (every one).", "D31")
    set: dict = opt({}, "Config overrides applied to every cell.")
    grid: dict = opt({}, "Config keys and their lists of values (the cartesian product).")
    cells: list = opt([], "[[cells]]: labelled cells, each with its own set and grid.")
    baseline: dict = opt({}, "{match = {column = value}, by = [columns]}: the cells others are compared with.")
    plots: list = opt([], "[[plots]]: the figures drawn from the results.")
    plugins: list = opt([], "Plugin files (relative to the sweep file) or modules imported in every worker.")


SWEEP_KEYS = tuple(f.name for f in dataclasses.fields(SweepFile))


def integer_key(name: str, value) -> int:
    """A whole-number key of the sweep file, checked against its :class:`SweepFile` spec (a float such as
    2.0 is not a count of ships here)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name}: expected an integer, got {value!r}")
    return check_field(SweepFile, name, name, value)
