"""A sweep's results: per-cell summaries, tidy rows, crash-safe writing of the output folder."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import shutil
import sys
import tomllib
from pathlib import Path

from ..config import config_to_dict
from ..control.base import per_ship_nanmean
from ..engine.metrics import summarize
from ..io.atomic import atomic_write_json, atomic_write_text
from .sweep_spec import (  # noqa: F401
    DONE,
    ERROR,
    RESULT_STATS,
    WALL_TIME,
    Cell,
    Sweep,
    _fmt_value,
    _varying_columns,
    column_value,
    get_dotted,
)

# --------------------------------------------------------------------------

def derived_metrics(per_ship: dict, arrays: dict | None = None) -> dict:
    """Per-ship metrics a sweep adds to D31's per-axis ones, for any controller.

    - ``rmse_pos_{all,after}``: the position RMSE sqrt(rmse_x^2 + rmse_y^2) =
      sqrt(mean_k(e_x^2 + e_y^2)) over the same samples (D31);
    - ``diverged_frac``: 1 for a ship that diverged, else 0 (its mean: the fraction diverged);
    - where the run recorded them: ``critic_steps_mean``, ``actor_steps_mean``, the inner
      steps taken per control step (D26).  A diverged ship gets NaN, as for D31's metrics.

    A controller adds its own through ``Controller.derived_metrics`` (AC-TDC: actor_saturation).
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
    if div.size:
        out["diverged_frac"] = (div >= 0).astype(np.float64)  # its mean is the fraction that diverged
    for name, key in (("critic_steps_mean", "n_critic_steps"), ("actor_steps_mean", "n_actor_steps")):
        if key in arrays:
            out[name] = per_ship_nanmean(np.asarray(arrays[key], dtype=np.float64), div if div.size else None)
    return out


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
    """Column values of a cell: its override or axis value, else the resolved config's (or raw config's) value."""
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
        """The run folder of cell ``c``."""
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
        """Write a finished cell's run and its results row; the row."""
        from ..engine.folders import write_run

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
        self.tensorboard(c, rec, result)
        atomic_write_json(d / DONE, {**rec, "summary": _null_nan(rec["summary"]),  # last: the done-marker
                                     "per_ship": _null_nan(rec["per_ship"])})
        self.records[c.cell_id] = rec
        return rec

    def record_failed(self, c: Cell, error: str, tb: str = "") -> dict:
        """Record a failed cell (its error and traceback); the row."""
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

    def tensorboard(self, c: Cell, rec: dict, result=None) -> None:
        """The cell's columns (hyperparameters) and final metric means in the hparams view, and
        (with ``result``) the per-step tracking, control, disturbance and learner scalars under
        RunLogger's tags, whatever the controller (``tensorboard --logdir`` overlays the cells).
        Written into a temporary folder that is renamed when closed (no half-written events)."""
        from torch.utils.tensorboard import SummaryWriter
        from torch.utils.tensorboard.summary import hparams

        from ..io.atomic import sigint_deferred
        from ..logging.tblog import close_writer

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
        with sigint_deferred():   # a Ctrl-C waits for the cell's events (about a second): no thread is left writing
            w = None
            try:
                w = SummaryWriter(log_dir=str(tmp))
                exp, ssi, sei = hparams(hp, metric)
                for s in (exp, ssi, sei):
                    w.file_writer.add_summary(s)
                for k, v in metric.items():
                    w.add_scalar(k, v, 0)
                close_writer(w)
                if result is not None:
                    from ..control.base import CONTROLLERS
                    from ..logging.tblog import log_recorded

                    scalars = CONTROLLERS.get(result.config.controller.kind).tensorboard_scalars
                    log_recorded(tmp, result.config, result.arrays, scalars)
                os.replace(tmp, final)
            except BaseException:
                if w is not None:  # stop its writer thread first: it would write into the removed folder
                    with contextlib.suppress(BaseException):
                        close_writer(w)
                shutil.rmtree(tmp, ignore_errors=True)
                raise

    def baseline_of(self, c: Cell, rec: dict) -> tuple[Cell, dict] | None:
        """The one finished cell matching ``baseline.match``, agreeing with ``c`` on ``baseline.by``; else None."""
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

    def write_tables(self, final: bool = False) -> list[dict]:
        """results.csv and errors.json from the cells recorded so far (after every cell: a live
        table); ``final``: the sweep's last call, the one that warns of a baseline that paired none."""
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
        if final and sw.baseline and n_ok > 1 and n_delta == 0:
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


SWEEP_FILES = ("plan.json", "results.csv", "errors.json", "sweep.toml", "per_ship.csv")
SWEEP_DIRS = ("cells", "tensorboard", "plots")


def prepare_sweep_out(out: Path, resume: bool, force: bool) -> None:
    """Make the sweep folder ``out`` ready: refuse one that holds a sweep without ``resume`` or ``force``."""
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


