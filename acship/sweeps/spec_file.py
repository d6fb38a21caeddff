"""The keys of a sweep file (docs/SWEEP.md), declared with the run config's field specs.

:class:`SweepFile` is the one declaration of every key a sweep file may hold (type, default, range,
meaning), with the structure of its tables declared the same way: a ``[[cells]]`` entry is a
:class:`CellSpec`, a grid axis written as a table is an :class:`AxisSpec`, ``[baseline]`` is a
:class:`BaselineSpec`.  :mod:`acship.sweeps.sweep_spec` checks a file against them with the config
loader's one-line errors (:func:`acship.config.fields.check_field`), and docs/CONFIG.md's tables of
sweep keys are generated from them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..config.fields import build_section, check_field, opt, sub
from ..errors import ConfigError

#: the metrics a sweep aggregates unless its file says otherwise (D31)
DEFAULT_METRICS = ("rmse_x_all", "rmse_y_all", "rmse_psi_all", "rmse_pos_all",
                   "rmse_x_after", "rmse_y_after", "rmse_psi_after", "rmse_pos_after",
                   "effort_all", "tv_all")


def flatten(d: dict, prefix: str = "", stop=lambda v: False) -> dict:
    """Nested tables -> dotted keys (``{a = {b = 1}}`` and ``"a.b" = 1`` both give ``a.b``); a table for
    which ``stop`` is true, and an empty table ({} clears a table), is a value."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v and not stop(v):
            out.update(flatten(v, key, stop))
        else:
            out[key] = v
    return out


def is_number(v) -> bool:
    """True for an int or float (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_axis_table(v) -> bool:
    return isinstance(v, dict) and "values" in v


@dataclass
class AxisSpec:
    """A grid axis written as a table, ``column = {values = [...], ...}``: its values and what each sets."""

    values: list = opt([], "The axis's values (its column's values in the results).", nonempty=True, required=True)
    key: str = opt("", "The dotted config key each value sets (default: the axis's name).", nonempty=True)
    times: list = opt([], "Each value v sets the key to [v * t for t in times] (e.g. Mbar = f diag(M)).", "D12",
                      item=float)
    set: list = opt([], "One table of config overrides per value (instead of key and times).", item=dict)


def grid_axes(where: str, grid, meta=None) -> list[tuple[str, list[dict], list]]:
    """A ``[grid]`` table -> [(column, [overrides per value], [value per value])]: each dotted key holds a
    non-empty list of values or an :class:`AxisSpec` table (the ``check`` of the grid fields)."""
    if not isinstance(grid, dict):
        raise ConfigError(f"{where}: expected a table of config keys and lists of values")
    axes = []
    for col, spec in flatten(grid, stop=_is_axis_table).items():
        if not _is_axis_table(spec):
            if not isinstance(spec, list) or not spec:
                raise ConfigError(f"{where}.{col}: expected a non-empty list of values, got {spec!r}")
            axes.append((col, [{col: v} for v in spec], list(spec)))
            continue
        axis = build_section(AxisSpec, spec, f"{where}.{col}")
        values = spec["values"]
        if "set" in spec:
            if len(axis.set) != len(values):
                raise ConfigError(f"{where}.{col}.set: expected one table of overrides per value ({len(values)})")
            if "times" in spec or "key" in spec:
                raise ConfigError(f"{where}.{col}: 'set' cannot be combined with 'key' or 'times'")
            ovs = [flatten(s) for s in axis.set]
        else:
            key = axis.key or col
            if "times" in spec:
                if not all(is_number(v) for v in values):
                    raise ConfigError(f"{where}.{col}.values: 'times' needs numbers")
                ovs = [{key: [float(v) * t for t in axis.times]} for v in values]
            else:
                ovs = [{key: v} for v in values]
        axes.append((col, ovs, list(values)))
    return axes


@dataclass
class CellSpec:
    """A ``[[cells]]`` entry: a labelled cell with its own overrides and grid."""

    #: appended to the unknown-key line (:func:`acship.config.fields.build_section`)
    unknown_hint = " (put config overrides under 'set')"

    label: str = opt("", "The cell's label (default cell<i>), one per cell.", nonempty=True)
    set: dict = opt({}, "This cell's config overrides.")
    grid: object = opt({}, "This cell's own grid (as [grid]), crossed with the file's.", check=grid_axes)


@dataclass
class BaselineSpec:
    """``[baseline]``: the cells every other cell is compared with."""

    match: dict = opt({}, "{column = value, ...}: the result columns and values that name the baseline cell(s).",
                      required=True, nonempty=True)
    by: list | None = opt(None, "The result columns a cell and its baseline must agree on (default: every column "
                          "that match does not name).", item=str)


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
    grid: object = opt({}, "Config keys and their lists of values (the cartesian product); a key may hold an axis "
                       "table {values, key, times, set}.", check=grid_axes)
    cells: list = opt([], "[[cells]]: labelled cells, each with its own label, set and grid.", item=CellSpec,
                      nonempty=True)
    baseline: BaselineSpec = sub(BaselineSpec, "The cells others are compared with.")
    plots: list = opt([], "[[plots]]: the figures drawn from the results.")
    plugins: list = opt([], "Plugin files (relative to the sweep file) or modules imported in every worker.")


SWEEP_KEYS = tuple(f.name for f in dataclasses.fields(SweepFile))


def integer_key(name: str, value) -> int:
    """A whole-number key of the sweep file, checked against its :class:`SweepFile` spec (a float such as
    2.0 is not a count of ships here)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name}: expected an integer, got {value!r}")
    return check_field(SweepFile, name, name, value)
