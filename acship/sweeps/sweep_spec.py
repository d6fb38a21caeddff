"""The sweep file: parsing, the grid and cells, validation (docs/SWEEP.md)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..config import ConfigError, RunConfig, load_raw
from ..config.fields import check_field
from ..config.load import read_toml
from ..config.plugins import load_plugins, resolve_plugin
from ..logs import Ticker
from .spec_file import DEFAULT_METRICS, SWEEP_KEYS, SweepFile, grid_axes, integer_key  # noqa: F401
from .spec_file import flatten as _flatten
from .spec_file import is_number as _is_number
from .sweep_plotspec import PLOT_KEYS, PLOT_KINDS, check_plot_spec  # noqa: F401

WALL_TIME = "wall_time_s"   # a pseudo-metric: the cell's wall time (one value, no interval)

RESULT_STATS = ("mean", "std", "ci_low", "ci_high", "n", "ships", "diverged", "status", "error", "wall_time")
DONE = "done.json"
ERROR = "error.json"


# --------------------------------------------------------------------------
# The sweep file
# --------------------------------------------------------------------------

@dataclass
class Cell:
    """One batched run of the sweep."""

    index: int
    label: str                      # "" for a pure grid cell
    base: Path                      # base config file
    overrides: dict                 # dotted config key -> value, in order (fixed first)
    axes: dict                      # column -> value as given (grid value, axis value, base stem)
    raw: dict = field(default_factory=dict)   # merged raw config (base + overrides + batch + seed)
    cell_id: str = ""
    spec_hash: str = ""


@dataclass
class Sweep:
    """A read and expanded sweep file: its settings, cells and result columns."""

    path: Path
    name: str
    description: str
    ships: int
    seed: int
    threads: int
    metrics: list
    cells: list
    columns: list                   # result columns: the axes that vary, in order
    plots: list
    raw_text: str = ""
    baseline: dict | None = None    # {"match": {column: value}, "by": [column, ...]}


def _product(axes) -> list[tuple[dict, dict]]:
    """Cartesian product of axes (first axis slowest) -> [(overrides, axis values)]."""
    if not axes:
        return [({}, {})]
    out = []
    for combo in itertools.product(*[range(len(a[1])) for a in axes]):
        ov, vals = {}, {}
        for (col, ovs, values), i in zip(axes, combo):
            ov.update(ovs[i])
            vals[col] = values[i]
        out.append((ov, vals))
    return out


def set_dotted(data: dict, key: str, value) -> None:
    """``data[a][b][c] = value`` for ``key = "a.b.c"`` (the --set rule of acship.config)."""
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {key}: {p!r} is not a table")
    node[parts[-1]] = copy.deepcopy(value)


def get_dotted(data: dict, key: str, default=None):
    """``data[a][b][c]`` for ``key = "a.b.c"``, ``default`` when a part is missing."""
    node = data
    for p in key.split("."):
        if not isinstance(node, dict) or p not in node:
            return default
        node = node[p]
    return node


def _field_meta(key: str) -> dict:
    """The config field's metadata (for ``length``), {} if not a config field."""
    cls = RunConfig
    meta: dict = {}
    for p in key.split("."):
        fields = {f.name: f for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else {}
        if p not in fields:
            return {}
        f = fields[p]
        meta = dict(f.metadata)
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        cls = type(default)
    return meta


def column_value(key: str, value):
    """The value as a results column: a broadcastable list whose entries are all
    equal (``controller.kp = [2, 2, 2]``) is written as the scalar it broadcasts
    from (acship.config broadcasts a scalar to such a list)."""
    if (isinstance(value, list) and value and all(_is_number(v) for v in value)
            and _field_meta(key).get("length") and all(v == value[0] for v in value)):
        return value[0]
    return value


def _slug(text: str, limit: int = 48) -> str:
    s = re.sub(r"[^A-Za-z0-9._=+-]+", "-", text).strip("-")
    return s[:limit].rstrip("-") or "cell"


def _fmt_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(", ", ": "))
    return str(v)


MAX_CELLS = 10_000   #: the most cells a sweep may have unless --max-cells allows more


def _cell_axes(cell) -> list:
    """A checked cell's own grid axes (its ``grid`` as :func:`~acship.sweeps.spec_file.grid_axes` gives them;
    the default, no grid, is the empty table)."""
    return cell.grid or []


def _count_cells(axes, cells) -> tuple[int, str]:
    """(cells, how they multiply) of a sweep, from the axes' lengths, before any cell is built; ``cells``:
    the checked :class:`~acship.sweeps.spec_file.CellSpec` entries, or None."""
    g, n_grid = [len(a[1]) for a in axes], math.prod(len(a[1]) for a in axes)
    if cells is None:
        return n_grid, " x ".join(map(str, g)) or "1"
    own = sum(math.prod(len(a[1]) for a in _cell_axes(c)) for c in cells)
    return own * n_grid, f"{own} cell(s) x {' x '.join(map(str, g)) or '1'}"


def load_sweep(path: str | Path, overrides: list[str] | None = None, ships: int | None = None,
               plugins: list[str] | None = None, max_cells: int = MAX_CELLS, progress: bool = True) -> Sweep:
    """Read and expand a sweep file; a bad file raises ConfigError naming the sweep field.

    ``overrides`` (``KEY=VALUE`` strings, as ``--set``) apply to every cell after its own
    overrides, and ``ships`` replaces the file's: both for quick or resized runs of a study; more
    than ``max_cells`` cells are refused before any is built (``--max-cells``)."""
    path = Path(path)
    data, text = read_toml(path, "sweep file")  # missing, a folder, not UTF-8, not TOML: one line
    unknown = [k for k in data if k not in SWEEP_KEYS]
    if unknown:
        raise ConfigError(f"sweep file: unknown key {unknown[0]!r}; allowed keys: " + ", ".join(SWEEP_KEYS))
    if "base" not in data:
        raise ConfigError("sweep file: 'base' (the base config, relative to the sweep file) is required")
    ships = integer_key("ships", data.get("ships", 8) if ships is None else ships)
    seed = integer_key("seed", data.get("seed", 0))
    threads = integer_key("threads", data.get("threads", 1))
    metrics = data.get("metrics", list(DEFAULT_METRICS))
    if metrics == "*":
        metrics = ["*"]
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise ConfigError("metrics: expected a non-empty list of metric names (e.g. 'rmse_x_all'), or '*'")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise ConfigError("set: expected a table of config overrides applied to every cell")
    fixed = _flatten(fixed)
    plots = data.get("plots", [])
    if not isinstance(plots, list) or not all(isinstance(p, dict) for p in plots):
        raise ConfigError("plots: expected an array of tables ([[plots]])")

    for i, p in enumerate(plots):
        check_plot_spec(p, f"plots[{i}]")

    axes = check_field(SweepFile, "grid", "grid", data.get("grid", {}))
    cells_spec = check_field(SweepFile, "cells", "cells", data["cells"]) if "cells" in data else None
    n_cells, how = _count_cells(axes, cells_spec)
    if n_cells > max_cells:
        raise ConfigError(f"grid: the sweep has {n_cells} cells ({how}); allowed: at most {max_cells} "
                          f"unless --max-cells allows more (e.g. --max-cells {n_cells})")
    ticker = Ticker("building the plan", on=progress)
    combos: list[tuple[str, dict, dict]] = []   # (label, overrides, axis values)
    if cells_spec is None:
        combos = [("", ov, vals) for ov, vals in _product(axes)]
    else:
        cell_labels = [c.label or f"cell{i}" for i, c in enumerate(cells_spec)]
        for label, c in zip(cell_labels, cells_spec):
            own = _flatten(c.set)
            for ov, vals in _product(_cell_axes(c) + axes):
                combos.append((label, {**own, **ov}, {**own, **vals}))
        if len(set(cell_labels)) != len(cell_labels):
            raise ConfigError("cells: every cell needs its own label")
    labels = [lb for lb, _, _ in combos if lb]

    base_default = data["base"]
    if not isinstance(base_default, str):
        raise ConfigError("base: expected a path (string) to a config file, relative to the sweep file")
    cells = []
    for i, (label, ov, vals) in enumerate(combos):
        ov = {**fixed, **ov, **_parse_sets(overrides or [])}
        base = ov.pop("base", base_default)
        if not isinstance(base, str):
            raise ConfigError(f"base: expected a path (string), got {base!r}")
        if "batch" in ov:
            raise ConfigError("batch: not an override in a sweep; 'ships' sets the batch of every cell")
        base_path = (path.parent / base).resolve()
        if "base" in vals:
            vals["base"] = Path(base).stem
        cells.append(Cell(i, label, base_path, ov, vals))

    # plugins (the sweep file's, relative to it, and --plugin's) go into every cell's config, as
    # absolute paths, so that every worker (process or Ray task) imports them before validating
    extra_plugins = data.get("plugins", [])
    if not isinstance(extra_plugins, list):
        raise ConfigError(f"plugins: expected a list of .py files or module names, got {extra_plugins!r}")
    extra_plugins = [resolve_plugin(p, path.parent) for p in extra_plugins] + [resolve_plugin(p) for p in plugins or []]
    load_plugins(extra_plugins)  # registered names are known when the cells are pre-validated
    raws: dict[Path, dict] = {}
    for i, c in enumerate(cells):
        ticker.tick(i, len(cells))
        if c.base not in raws:
            raws[c.base] = load_raw(c.base)   # ConfigError if missing: the whole sweep is wrong
        raw = copy.deepcopy(raws[c.base])
        for k, v in c.overrides.items():
            set_dotted(raw, k, v)
        raw["batch"] = ships
        if extra_plugins:
            have = raw.get("plugins", []) if isinstance(raw.get("plugins"), list) else []
            raw["plugins"] = have + [p for p in extra_plugins if p not in have]
        if "seed" not in c.overrides:  # the same seed in every cell: common random numbers
            raw["seed"] = seed
        raw["name"] = c.label or "sweep-cell"
        c.raw = raw
        blob = json.dumps(raw, sort_keys=True, default=str).encode()
        c.spec_hash = hashlib.sha1(blob).hexdigest()
    columns = _varying_columns(cells, bool(labels))
    for c in cells:
        parts = [c.label] if c.label else []
        parts += [f"{k.split('.')[-1]}={_fmt_value(column_value(k, c.axes[k]))}"
                  for k in columns if k != "label" and k in c.axes]
        c.cell_id = f"{_slug('_'.join(parts))}-{c.spec_hash[:8]}"
    seen: dict[str, str] = {}
    for c in cells:
        if c.spec_hash in seen:
            raise ConfigError(f"sweep file: cells {seen[c.spec_hash]} and {c.cell_id} have the same config "
                              "(a duplicate value, or an override of a grid key); remove the duplicate")
        seen[c.spec_hash] = c.cell_id
    baseline = _check_baseline(data.get("baseline"), columns)
    return Sweep(path, str(data.get("name", path.stem)), str(data.get("description", "")), ships, seed,
                 threads, list(metrics), cells, columns, plots, text, baseline)


def _check_baseline(spec, columns: list[str]) -> dict | None:
    """``[baseline]`` checked against :class:`~acship.sweeps.spec_file.BaselineSpec`, each column one of
    the sweep's result ``columns``; None where the file has none."""
    if spec is None:
        return None
    spec = check_field(SweepFile, "baseline", "baseline", spec)
    match = _flatten(spec.match)
    by = spec.by if spec.by is not None else [k for k in columns if k not in match]
    for k in list(match) + by:
        if k not in columns:
            raise ConfigError(f"baseline: {k!r} is not a result column of this sweep; columns: "
                              + ", ".join(columns))
    return {"match": match, "by": by}


def _parse_sets(items: list[str]) -> dict:
    from ..config import parse_value

    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. sim.duration=5")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def _varying_columns(cells: list[Cell], with_label: bool) -> list[str]:
    cols = ["label"] if with_label else []
    seen: list[str] = []
    for c in cells:
        for k in c.axes:
            if k not in seen:
                seen.append(k)
    for k in seen:
        vals = {_fmt_value(column_value(k, c.axes.get(k, get_dotted(c.raw, k, None)))) for c in cells}
        if len(vals) > 1 or len(cells) == 1:
            cols.append(k)
    return cols


# --------------------------------------------------------------------------
# Running one cell (worker side: a process, a Ray task, or the driver itself)
