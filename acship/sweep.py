"""``acship sweep SWEEP.toml --out DIR``: an ablation grid of batched runs (issue 6).

A sweep file names a base config, a grid (cartesian product) and/or a list of
cells of config overrides, and the ships per cell.  A cell is ONE batched run
(``batch = ships``, :func:`acship.runner.simulate`); ship b of every cell draws
the same random streams (same seed, per-ship streams of acship.seeding), so
cells are compared on common random numbers.  The format is documented in
``docs/SWEEP.md``.

Layout of ``--out``::

    sweep.toml          copy of the sweep file
    plan.json           the expanded cells (id, label, columns, overrides)
    results.csv         tidy: one row per cell and metric
    errors.json         failed cells with their error and traceback
    plots/*.png         chosen by the grid's shape (acship.sweep_plots)
    tensorboard/<cell>/ hparams view: each cell's columns and final metrics
    cells/<cell>/       write_run's files, then done.json (written last)

Crash safety: every file goes through acship.io (temporary name, then
rename); a cell's ``done.json`` is written after all its other files, so a
cell folder without it is half-written and ``--resume`` reruns it.  Only the
driver process writes; workers (processes or Ray tasks) return results.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import re
import shutil
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from .config import ConfigError, RunConfig, config_from_dict, config_to_dict, load_raw
from .io import atomic_write_json, atomic_write_text
from .metrics import summarize

SWEEP_KEYS = ("name", "description", "base", "ships", "seed", "threads", "metrics", "set", "grid",
              "cells", "baseline", "plots")
BASELINE_KEYS = ("match", "by")
WALL_TIME = "wall_time_s"   # a pseudo-metric: the cell's wall time (one value, no interval)
CELL_KEYS = ("label", "set", "grid")
AXIS_KEYS = ("values", "key", "times", "set")

DEFAULT_METRICS = ("rmse_x_all", "rmse_y_all", "rmse_psi_all", "rmse_pos_all",
                   "rmse_x_after", "rmse_y_after", "rmse_psi_after", "rmse_pos_after",
                   "effort_all", "tv_all")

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


def _flatten(d: dict, prefix: str = "", stop=lambda v: False) -> dict:
    """Nested tables -> dotted keys (``{a = {b = 1}}`` and ``"a.b" = 1`` both give ``a.b``)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and not stop(v):
            out.update(_flatten(v, key, stop))
        else:
            out[key] = v
    return out


def _is_axis_table(v) -> bool:
    return isinstance(v, dict) and "values" in v


def _axes_from_grid(grid: dict, where: str) -> list[tuple[str, list[dict], list]]:
    """A grid table -> [(column, [overrides per value], [value per value])]."""
    if not isinstance(grid, dict):
        raise ConfigError(f"{where}: expected a table of config keys and lists of values")
    axes = []
    for col, spec in _flatten(grid, stop=_is_axis_table).items():
        if _is_axis_table(spec):
            unknown = [k for k in spec if k not in AXIS_KEYS]
            if unknown:
                raise ConfigError(f"{where}.{col}: unknown key {unknown[0]!r}; allowed keys: "
                                  + ", ".join(AXIS_KEYS))
            values = spec["values"]
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{where}.{col}.values: expected a non-empty list")
            if "set" in spec:
                sets = spec["set"]
                if not isinstance(sets, list) or len(sets) != len(values) or not all(
                        isinstance(s, dict) for s in sets):
                    raise ConfigError(f"{where}.{col}.set: expected one table of overrides per value "
                                      f"({len(values)})")
                if "times" in spec or "key" in spec:
                    raise ConfigError(f"{where}.{col}: 'set' cannot be combined with 'key' or 'times'")
                ovs = [_flatten(s) for s in sets]
            else:
                key = spec.get("key", col)
                if not isinstance(key, str):
                    raise ConfigError(f"{where}.{col}.key: expected a dotted config key")
                times = spec.get("times")
                if times is not None:
                    if not isinstance(times, list) or not all(_is_number(t) for t in times):
                        raise ConfigError(f"{where}.{col}.times: expected a list of numbers")
                    if not all(_is_number(v) for v in values):
                        raise ConfigError(f"{where}.{col}.values: 'times' needs numbers")
                    ovs = [{key: [float(v) * float(t) for t in times]} for v in values]
                else:
                    ovs = [{key: v} for v in values]
            axes.append((col, ovs, list(values)))
        else:
            if not isinstance(spec, list) or not spec:
                raise ConfigError(f"{where}.{col}: expected a non-empty list of values, got {spec!r}")
            axes.append((col, [{col: v} for v in spec], list(spec)))
    return axes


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


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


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


def load_sweep(path: str | Path, overrides: list[str] | None = None, ships: int | None = None) -> Sweep:
    """Read and expand a sweep file; a bad file raises ConfigError naming the sweep field.

    ``overrides`` (``KEY=VALUE`` strings, as ``--set``) apply to every cell after its own
    overrides, and ``ships`` replaces the file's: both for quick or resized runs of a study."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sweep file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    unknown = [k for k in data if k not in SWEEP_KEYS]
    if unknown:
        raise ConfigError(f"sweep file: unknown key {unknown[0]!r}; allowed keys: " + ", ".join(SWEEP_KEYS))
    if "base" not in data:
        raise ConfigError("sweep file: 'base' (the base config, relative to the sweep file) is required")
    ships = data.get("ships", 8) if ships is None else ships
    if isinstance(ships, bool) or not isinstance(ships, int) or ships < 1:
        raise ConfigError(f"ships: expected an integer >= 1 (Monte Carlo ships per cell), got {ships!r}")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed: expected an integer >= 0, got {seed!r}")
    threads = data.get("threads", 1)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ConfigError(f"threads: expected an integer >= 1 (torch threads per cell), got {threads!r}")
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
    from .sweep_plots import check_plot_spec

    for i, p in enumerate(plots):
        check_plot_spec(p, f"plots[{i}]")

    grid_axes = _axes_from_grid(data.get("grid", {}), "grid")
    cells_spec = data.get("cells")
    combos: list[tuple[str, dict, dict]] = []   # (label, overrides, axis values)
    if cells_spec is None:
        combos = [("", ov, vals) for ov, vals in _product(grid_axes)]
    else:
        if not isinstance(cells_spec, list) or not cells_spec or not all(isinstance(c, dict) for c in cells_spec):
            raise ConfigError("cells: expected a non-empty array of tables ([[cells]])")
        for i, c in enumerate(cells_spec):
            unknown = [k for k in c if k not in CELL_KEYS]
            if unknown:
                raise ConfigError(f"cells[{i}]: unknown key {unknown[0]!r}; allowed keys: " + ", ".join(CELL_KEYS)
                                  + " (put config overrides under 'set')")
            label = c.get("label", f"cell{i}")
            if not isinstance(label, str) or not label:
                raise ConfigError(f"cells[{i}].label: expected a non-empty string")
            own = c.get("set", {})
            if not isinstance(own, dict):
                raise ConfigError(f"cells[{i}].set: expected a table of config overrides")
            own = _flatten(own)
            own_axes = _axes_from_grid(c.get("grid", {}), f"cells[{i}].grid")
            for ov, vals in _product(own_axes + grid_axes):
                combos.append((label, {**own, **ov}, {**{k: v for k, v in own.items()}, **vals}))
    labels = [lb for lb, _, _ in combos if lb]
    if cells_spec is not None and len(set(c.get("label", f"cell{i}") for i, c in enumerate(cells_spec))) \
            != len(cells_spec):
        raise ConfigError("cells: every cell needs its own label")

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

    raws: dict[Path, dict] = {}
    for c in cells:
        if c.base not in raws:
            raws[c.base] = load_raw(c.base)   # ConfigError if missing: the whole sweep is wrong
        raw = copy.deepcopy(raws[c.base])
        for k, v in c.overrides.items():
            set_dotted(raw, k, v)
        raw["batch"] = ships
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
    if spec is None:
        return None
    if not isinstance(spec, dict) or not isinstance(spec.get("match"), dict) or not spec["match"]:
        raise ConfigError("baseline: expected a table with 'match' = {column = value, ...} naming the "
                          "baseline cell(s), and optionally 'by' = [columns that must agree]")
    unknown = [k for k in spec if k not in BASELINE_KEYS]
    if unknown:
        raise ConfigError(f"baseline: unknown key {unknown[0]!r}; allowed keys: " + ", ".join(BASELINE_KEYS))
    match = _flatten(spec["match"])
    by = spec.get("by", [k for k in columns if k not in match])
    if not isinstance(by, list) or not all(isinstance(k, str) for k in by):
        raise ConfigError("baseline.by: expected a list of result columns")
    for k in list(match) + by:
        if k not in columns:
            raise ConfigError(f"baseline: {k!r} is not a result column of this sweep; columns: "
                              + ", ".join(columns))
    return {"match": match, "by": by}


def _parse_sets(items: list[str]) -> dict:
    from .config import parse_value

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
# --------------------------------------------------------------------------

SATURATION = 0.95  # |a| above this counts as a saturated actor output (D17: a in (-1, 1))


def derived_metrics(per_ship: dict, arrays: dict | None = None, learner=None) -> dict:
    """Per-ship metrics a sweep adds to D31's per-axis ones.

    - ``rmse_pos_{all,after}``: the position RMSE sqrt(rmse_x^2 + rmse_y^2) =
      sqrt(mean_k(e_x^2 + e_y^2)) over the same samples (D31);
    - ``diverged_frac``: 1 for a ship that diverged, else 0 (its mean: the fraction diverged);
    - with an AC-TDC run's arrays: ``critic_steps_mean``, ``actor_steps_mean``, the inner
      steps taken per control step (D26), and ``actor_saturation``, the fraction of samples
      and axes with |u_AC| > 0.95 action_scale (network actor, D17).  A diverged ship gets
      NaN, as for D31's metrics.
    """
    import numpy as np

    out = {}
    for tag in ("all", "after"):
        x, y = per_ship.get(f"rmse_x_{tag}"), per_ship.get(f"rmse_y_{tag}")
        if x is not None and y is not None:
            out[f"rmse_pos_{tag}"] = np.sqrt(np.asarray(x) ** 2 + np.asarray(y) ** 2)
    if not arrays:
        return out
    div = np.asarray(arrays.get("diverged_step", []))
    bad = div >= 0 if div.size else None
    if bad is not None:
        out["diverged_frac"] = bad.astype(np.float64)  # its mean is the fraction of ships that diverged

    def per_ship_mean(a):
        with np.errstate(invalid="ignore"):
            m = np.nanmean(a.reshape(a.shape[0], a.shape[1], -1), axis=(0, 2)) if a.size else np.array([])
        if bad is not None and m.shape == bad.shape:
            m = np.where(bad, np.nan, m)
        return m

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a ship with no finite sample: NaN
        for name, key in (("critic_steps_mean", "n_critic_steps"), ("actor_steps_mean", "n_actor_steps")):
            if key in arrays:
                out[name] = per_ship_mean(np.asarray(arrays[key], dtype=np.float64))
        if "u_ac" in arrays and learner is not None and learner.actor == "network" and learner.action_scale > 0:
            u = np.asarray(arrays["u_ac"], dtype=np.float64)
            sat = np.where(np.isfinite(u), (np.abs(u) > SATURATION * learner.action_scale).astype(float), np.nan)
            out["actor_saturation"] = per_ship_mean(sat)
    return out


def run_cell(payload: dict) -> dict:
    """Validate and simulate one cell; never raises for a bad cell (the error is returned).

    payload: {"cell_id", "raw" (merged raw config), "threads"}.  Returns
    {"cell_id", "status": "ok" | "failed", "result" (RunResult) | "error", "traceback"}.
    """
    import torch

    from .runner import simulate

    prev = torch.get_num_threads()
    torch.set_num_threads(int(payload.get("threads", 1)))
    try:
        cfg = config_from_dict(copy.deepcopy(payload["raw"]))
        result = simulate(cfg)
        learner = cfg.controller.learner if cfg.controller.kind == "actdc" else None
        result.per_ship.update(derived_metrics(result.per_ship, result.arrays, learner))
        return {"cell_id": payload["cell_id"], "status": "ok", "result": result}
    except Exception as exc:  # a failing cell is recorded and the sweep goes on (issue 6)
        msg = str(exc).splitlines()[0] if str(exc) else ""
        return {"cell_id": payload["cell_id"], "status": "failed",
                "error": f"{type(exc).__name__}: {msg}", "traceback": traceback.format_exc()}
    finally:
        torch.set_num_threads(prev)


def _payload(c: Cell, sweep: Sweep) -> dict:
    return {"cell_id": c.cell_id, "raw": c.raw, "threads": sweep.threads}


# --------------------------------------------------------------------------
# Aggregation: a cell's per-ship metrics -> tidy rows
# --------------------------------------------------------------------------

def cell_summary(per_ship: dict, metrics: list[str], wall_time: float | None = None) -> dict:
    """metric -> summarize() of the per-ship values (mean, std ddof 1, 95% t interval over the
    finite values, n; acship.metrics, D31), or None for a metric the run did not produce.
    The pseudo-metric ``wall_time_s`` is the cell's wall time (n = 1, no interval)."""
    names = sorted(per_ship) if metrics == ["*"] else metrics
    out = {}
    for m in names:
        if m == WALL_TIME and wall_time is not None:
            out[m] = {"mean": float(wall_time), "std": float("nan"), "ci_low": float("nan"),
                      "ci_high": float("nan"), "n": 1}
        else:
            out[m] = summarize(per_ship[m]) if m in per_ship else None
    return out


def _ship_values(per_ship: dict, metrics: list[str]) -> dict:
    """The per-ship values kept in done.json (for paired differences against a baseline)."""
    import numpy as np

    names = sorted(per_ship) if metrics == ["*"] else [m for m in metrics if m in per_ship]
    return {m: [float(v) for v in np.asarray(per_ship[m], dtype=np.float64).ravel()] for m in names}


def paired_summary(values, base_values) -> dict:
    """summarize() of the ship-wise differences cell - baseline.  Ship b of every cell draws the
    same random streams (same seed), so this is a paired comparison; a ship diverged in either
    cell is left out."""
    import numpy as np

    a = np.asarray(values, dtype=np.float64)
    b = np.asarray(base_values, dtype=np.float64)
    return summarize(a - b)


def _num(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


def cell_rows(c: Cell, record: dict, columns: list[str]) -> list[dict]:
    """Tidy rows (one per metric) of a cell from its done/error record."""
    colvals = record.get("columns", {})
    base = {"cell": c.cell_id}
    for k in columns:
        base[k] = _fmt_value(colvals[k]) if k in colvals else ""
    rows = []
    if record["status"] == "ok":
        for m, s in record["summary"].items():
            row = dict(base, metric=m)
            if s is None:
                row.update({k: "" for k in RESULT_STATS})
                row.update(ships=str(record["ships"]), diverged=str(record["diverged"]), status="missing",
                           error="metric not produced by this run")
            else:
                row.update(mean=_num(s["mean"]), std=_num(s["std"]), ci_low=_num(s["ci_low"]),
                           ci_high=_num(s["ci_high"]), n=str(s["n"]), ships=str(record["ships"]),
                           diverged=str(record["diverged"]), status="ok", error="")
            row["wall_time"] = f"{record['wall_time']:.3f}"
            rows.append(row)
    else:
        for m in record["metrics"]:
            row = dict(base, metric=m)
            row.update({k: "" for k in RESULT_STATS})
            row.update(ships=str(record["ships"]), status="failed", error=record["error"])
            rows.append(row)
    return rows


def _null_nan(obj):
    if isinstance(obj, dict):
        return {k: _null_nan(v) for k, v in obj.items()}
    if isinstance(obj, float) and math.isnan(obj):
        return None
    return obj


def _restore_nan(summary: dict) -> dict:
    out = {}
    for m, s in summary.items():
        out[m] = None if s is None else {k: (float("nan") if v is None else v) for k, v in s.items()}
    return out


def _columns_of(c: Cell, cfg_dict: dict | None, columns: list[str]) -> dict:
    """Column values of a cell: its override or axis value, else the resolved config's value
    (else, for a cell whose config did not validate, the value its raw config gives, if any)."""
    if cfg_dict is None:
        cfg_dict = c.raw
    out = {}
    for k in columns:
        if k == "label":
            out[k] = c.label
        elif k in c.axes and k in c.overrides:
            out[k] = column_value(k, c.overrides[k])
        elif k in c.axes:
            out[k] = c.axes[k]
        elif k in c.overrides:
            out[k] = column_value(k, c.overrides[k])
        elif cfg_dict is not None and get_dotted(cfg_dict, k, None) is not None:
            out[k] = column_value(k, get_dotted(cfg_dict, k))
    return out


# --------------------------------------------------------------------------
# The driver: plan, dispatch, write
# --------------------------------------------------------------------------

class SweepWriter:
    """Writes cell folders, the tidy table, errors and TensorBoard; the only writer."""

    def __init__(self, out: Path, sweep: Sweep):
        self.out, self.sweep = out, sweep
        self.records: dict[str, dict] = {}

    def cell_dir(self, c: Cell) -> Path:
        return self.out / "cells" / c.cell_id

    def finished(self, c: Cell) -> dict | None:
        """The done record of a finished cell, or None (missing, half-written or stale)."""
        p = self.cell_dir(c) / DONE
        if not p.is_file():
            return None
        try:
            rec = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            return None
        if rec.get("spec_hash") != c.spec_hash or rec.get("status") != "ok":
            return None
        rec["summary"] = _restore_nan(rec["summary"])
        rec["per_ship"] = {m: [float("nan") if v is None else v for v in vals]
                           for m, vals in rec.get("per_ship", {}).items()}
        if self.sweep.metrics == ["*"] or list(rec["summary"]) != self.sweep.metrics:
            # the metric list may have changed: re-tabulate from the cell's per-ship metrics
            try:
                per_ship = json.loads((self.cell_dir(c) / "metrics.json").read_text())["per_ship"]
            except (OSError, json.JSONDecodeError, KeyError):
                return None
            per_ship = {k: [float("nan") if v is None else v for v in (vals if isinstance(vals, list) else [vals])]
                        for k, vals in per_ship.items()}
            rec["summary"] = cell_summary(per_ship, self.sweep.metrics, rec["wall_time"])
            rec["per_ship"] = _ship_values(per_ship, self.sweep.metrics)
        if list(rec.get("columns", {})) != self.sweep.columns:  # the sweep's columns changed
            try:
                resolved = tomllib.loads((self.cell_dir(c) / "config.toml").read_text())
            except (OSError, tomllib.TOMLDecodeError):
                return None
            rec["columns"] = _columns_of(c, resolved, self.sweep.columns)
        return rec

    def record_ok(self, c: Cell, result) -> dict:
        from .outputs import write_run

        d = self.cell_dir(c)
        if d.exists():
            shutil.rmtree(d)  # a half-written earlier attempt (resume)
        write_run(d, result, extra_meta={"sweep": self.sweep.name, "cell": c.cell_id})
        rec = {"cell_id": c.cell_id, "spec_hash": c.spec_hash, "label": c.label, "status": "ok",
               "columns": _columns_of(c, config_to_dict(result.config), self.sweep.columns),
               "overrides": c.overrides, "ships": self.sweep.ships, "diverged": len(result.diverged),
               "wall_time": float(result.wall_time),
               "summary": cell_summary(result.per_ship, self.sweep.metrics, float(result.wall_time)),
               "per_ship": _ship_values(result.per_ship, self.sweep.metrics)}
        self.tensorboard(c, rec)
        atomic_write_json(d / DONE, {**rec, "summary": _null_nan(rec["summary"]),  # last: the done-marker
                                     "per_ship": _null_nan(rec["per_ship"])})
        self.records[c.cell_id] = rec
        return rec

    def record_failed(self, c: Cell, error: str, tb: str = "") -> dict:
        d = self.cell_dir(c)
        if d.exists():
            shutil.rmtree(d)
        rec = {"cell_id": c.cell_id, "spec_hash": c.spec_hash, "label": c.label, "status": "failed",
               "columns": _columns_of(c, None, self.sweep.columns), "overrides": c.overrides,
               "ships": self.sweep.ships, "error": error, "traceback": tb,
               "metrics": self.sweep.metrics if self.sweep.metrics != ["*"] else ["*"]}
        atomic_write_json(d / ERROR, rec)
        self.records[c.cell_id] = rec
        return rec

    def tensorboard(self, c: Cell, rec: dict) -> None:
        """The cell's columns (hyperparameters) and final metric means in the hparams view.
        Written into a temporary folder that is renamed when closed (no half-written events)."""
        from torch.utils.tensorboard import SummaryWriter
        from torch.utils.tensorboard.summary import hparams

        root = self.out / "tensorboard"
        final = root / c.cell_id
        if final.exists():
            shutil.rmtree(final)
        tmp = root / f".tmp-{c.cell_id}"
        if tmp.exists():
            shutil.rmtree(tmp)
        hp = {"cell": c.cell_id}
        for k, v in rec["columns"].items():
            hp[k] = v if isinstance(v, (bool, int, float, str)) else _fmt_value(v)
        metric = {f"sweep/{m}": float(s["mean"]) for m, s in rec["summary"].items()
                  if s is not None and math.isfinite(s["mean"])}
        metric["sweep/diverged"] = float(rec["diverged"])
        try:
            w = SummaryWriter(log_dir=str(tmp))
            exp, ssi, sei = hparams(hp, metric)
            for s in (exp, ssi, sei):
                w.file_writer.add_summary(s)
            for k, v in metric.items():
                w.add_scalar(k, v, 0)
            w.close()
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def baseline_of(self, c: Cell, rec: dict) -> tuple[Cell, dict] | None:
        """The one finished cell that matches ``baseline.match`` and agrees with ``c`` on
        ``baseline.by``; None if there is none, several, or it is ``c`` itself."""
        spec = self.sweep.baseline
        if spec is None:
            return None
        fmt = lambda k, v: _fmt_value(column_value(k, v))  # noqa: E731
        mine = rec.get("columns", {})
        found = []
        for b in self.sweep.cells:
            br = self.records.get(b.cell_id)
            if br is None:
                continue
            cols = br.get("columns", {})
            if all(k in cols and fmt(k, cols[k]) == fmt(k, v) for k, v in spec["match"].items()) and all(
                    fmt(k, cols.get(k)) == fmt(k, mine.get(k)) for k in spec["by"]):
                found.append((b, br))
        if len(found) != 1 or found[0][0].cell_id == c.cell_id or found[0][1]["status"] != "ok":
            return None
        return found[0]

    def delta_rows(self, c: Cell, rec: dict) -> list[dict]:
        """``delta_<metric>`` rows: the paired difference of the cell against its baseline."""
        if rec["status"] != "ok":
            return []
        hit = self.baseline_of(c, rec)
        if hit is None:
            return []
        b, br = hit
        delta = {}
        for m in rec["summary"]:
            if m in rec["per_ship"] and m in br["per_ship"] and len(rec["per_ship"][m]) == len(br["per_ship"][m]):
                delta[f"delta_{m}"] = paired_summary(rec["per_ship"][m], br["per_ship"][m])
        rows = cell_rows(c, {**rec, "summary": delta}, self.sweep.columns)
        for r in rows:
            r["baseline"] = b.cell_id
        return rows

    def write_tables(self) -> list[dict]:
        sw = self.sweep
        rows, errors = [], []
        n_delta = n_ok = 0
        for c in sw.cells:
            rec = self.records.get(c.cell_id)
            if rec is None:
                continue
            rows.extend(cell_rows(c, rec, sw.columns))
            d = self.delta_rows(c, rec)
            rows.extend(d)
            n_delta += bool(d)
            n_ok += rec["status"] == "ok"
            if rec["status"] != "ok":
                errors.append({k: rec[k] for k in ("cell_id", "label", "overrides", "error", "traceback")})
        if sw.baseline and n_ok > 1 and n_delta == 0:
            print(f"acship sweep: warning: [baseline] match = {sw.baseline['match']} with by = "
                  f"{sw.baseline['by']} paired no cell with exactly one baseline cell; no delta_* rows "
                  "were written (set 'by' to the columns a cell and its baseline share)", file=sys.stderr)
        header = ["cell"] + sw.columns + ["metric"] + list(RESULT_STATS) + (["baseline"] if sw.baseline else [])
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=header, lineterminator="\n", restval="")
        w.writeheader()
        w.writerows(rows)
        atomic_write_text(self.out / "results.csv", buf.getvalue())
        atomic_write_json(self.out / "errors.json", errors)
        return rows


def _clean_stale(out: Path) -> None:
    """Temporary files a killed process (SIGKILL) could not remove."""
    for p in list(out.rglob(".*.tmp")) + list((out / "tensorboard").glob(".tmp-*")):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


SWEEP_FILES = ("plan.json", "results.csv", "errors.json", "sweep.toml")
SWEEP_DIRS = ("cells", "tensorboard", "plots")


def prepare_sweep_out(out: Path, resume: bool, force: bool) -> None:
    holds = any((out / f).exists() for f in SWEEP_FILES) or (out / "cells").is_dir()
    if holds and not (resume or force):
        raise RuntimeError(f"--out {str(out)!r} already holds a sweep; pass --resume to finish it "
                           "or --force to start over")
    if force and not resume:
        for f in SWEEP_FILES:
            (out / f).unlink(missing_ok=True)
        for d in SWEEP_DIRS:
            shutil.rmtree(out / d, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    _clean_stale(out)


def _plan_json(sweep: Sweep) -> dict:
    return {"name": sweep.name, "description": sweep.description, "ships": sweep.ships, "seed": sweep.seed,
            "metrics": sweep.metrics, "columns": sweep.columns,
            "cells": [{"cell_id": c.cell_id, "index": c.index, "label": c.label, "base": str(c.base),
                       "axes": c.axes, "overrides": c.overrides, "spec_hash": c.spec_hash}
                      for c in sweep.cells]}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _pre_validate(c: Cell) -> str | None:
    try:
        config_from_dict(copy.deepcopy(c.raw))
    except ConfigError as exc:
        return f"ConfigError: {str(exc).splitlines()[0]}"
    return None


def run_sweep(sweep: Sweep, out: str | Path, backend: str = "local", jobs: int = 1, address: str | None = None,
              resume: bool = False, force: bool = False, plots: bool = True) -> dict:
    """Run (or finish) a sweep into ``out``; returns {"ran", "skipped", "failed", "rows"}."""
    out = Path(out)
    if backend not in ("local", "ray"):
        raise ConfigError(f"--backend: {backend!r} is not allowed; allowed values: 'local', 'ray'")
    if jobs < 1:
        raise ConfigError(f"--jobs: expected an integer >= 1, got {jobs}")
    prepare_sweep_out(out, resume, force)
    atomic_write_text(out / "sweep.toml", sweep.raw_text)
    atomic_write_json(out / "plan.json", _plan_json(sweep))
    wr = SweepWriter(out, sweep)

    todo: list[Cell] = []
    skipped = 0
    for c in sweep.cells:
        rec = wr.finished(c) if resume else None
        if rec is not None:
            wr.records[c.cell_id] = rec
            skipped += 1
            continue
        err = _pre_validate(c)
        if err is not None:  # an invalid override: recorded, never dispatched
            wr.record_failed(c, err)
            _log(f"acship sweep: cell {c.cell_id} failed: {err}")
            continue
        todo.append(c)
    if skipped:
        _log(f"acship sweep: {skipped} finished cell(s) kept (--resume)")
    by_id = {c.cell_id: c for c in todo}
    n_total, n_done = len(todo), 0

    def on_result(res: dict) -> None:
        nonlocal n_done
        c = by_id[res["cell_id"]]
        n_done += 1
        if res["status"] == "ok":
            rec = wr.record_ok(c, res["result"])
            _log(f"acship sweep: [{n_done}/{n_total}] {c.cell_id} ok ({rec['wall_time']:.2f} s, "
                 f"{rec['diverged']} diverged)")
        else:
            wr.record_failed(c, res["error"], res.get("traceback", ""))
            _log(f"acship sweep: [{n_done}/{n_total}] {c.cell_id} failed: {res['error']}")
        wr.write_tables()  # a live table after every cell

    payloads = [_payload(c, sweep) for c in todo]
    if backend == "ray":
        _run_ray(payloads, on_result, jobs, address)
    elif jobs > 1 and len(payloads) > 1:
        _run_pool(payloads, on_result, jobs)
    else:
        for p in payloads:
            on_result(run_cell(p))

    rows = wr.write_tables()
    if plots:
        from .sweep_plots import plot_sweep

        try:
            plot_sweep(sweep, rows, out / "plots")
        except Exception as exc:  # a plot must not lose a finished sweep's table
            _log(f"acship sweep: plots skipped ({type(exc).__name__}: {exc})")
    failed = sum(1 for r in wr.records.values() if r["status"] != "ok")
    return {"ran": n_total, "skipped": skipped, "failed": failed, "rows": rows}


def _run_pool(payloads: list[dict], on_result, jobs: int) -> None:
    """N spawned processes (spawn: no fork of a process that holds torch threads)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ex = ProcessPoolExecutor(max_workers=min(jobs, len(payloads)), mp_context=mp.get_context("spawn"))
    try:
        pending = {ex.submit(run_cell, p): p for p in payloads}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                p = pending.pop(f)
                try:
                    res = f.result()
                except Exception as exc:  # the worker itself died (e.g. out of memory)
                    res = {"cell_id": p["cell_id"], "status": "failed",
                           "error": f"{type(exc).__name__}: worker died ({exc})"}
                on_result(res)
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _run_ray(payloads: list[dict], on_result, jobs: int, address: str | None) -> None:
    """Cells as Ray tasks: a local Ray instance by default, an existing cluster with ``address``."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs the ray extra: pip install 'acship[ray]' "
                           "(or pip install 'ray[default]>=2.9')") from None
    started = False
    if not ray.is_initialized():
        if address:
            pkg = str(Path(__file__).resolve().parent)
            ray.init(address=address, runtime_env={"py_modules": [pkg]}, log_to_driver=True)
        else:
            ray.init(num_cpus=jobs if jobs > 1 else (os.cpu_count() or 1), include_dashboard=False,
                     log_to_driver=True)
        started = True
    task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
    refs = {}
    try:
        for p in payloads:
            gpu = 1 if p["raw"].get("device") == "cuda" else 0
            refs[task.options(num_gpus=gpu).remote(p)] = p
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for r in done:
                p = refs.pop(r)
                try:
                    res = ray.get(r)
                except Exception as exc:  # the task's worker died
                    res = {"cell_id": p["cell_id"], "status": "failed",
                           "error": f"{type(exc).__name__}: Ray task failed ({str(exc).splitlines()[0]})"}
                on_result(res)
    except BaseException:
        for r in refs:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def cmd_sweep(args) -> int:
    # --set / --ships are read when the CLI defines them (quick or resized runs of a study)
    sweep = load_sweep(args.sweep, getattr(args, "set", None), getattr(args, "ships", None))
    t0 = time.perf_counter()
    res = run_sweep(sweep, args.out, backend=args.backend, jobs=args.jobs, address=args.address,
                    resume=args.resume, force=args.force)
    n = len(sweep.cells)
    print(f"acship sweep: {sweep.name}: {n} cell(s) x {sweep.ships} ship(s); ran {res['ran']}, "
          f"kept {res['skipped']}, failed {res['failed']} in {time.perf_counter() - t0:.1f} s "
          f"-> {Path(args.out) / 'results.csv'}")
    if res["failed"]:
        print(f"acship sweep: {res['failed']} cell(s) failed; see {Path(args.out) / 'errors.json'}",
              file=sys.stderr)
        return 1
    return 0
