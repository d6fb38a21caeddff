"""The reproduction's numbers: D31 metric names and labels, paired differences, verdicts, tables."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..engine.metrics import AXES, summarize

CONTROLLERS = ("tdc", "actdc")
LABEL = {"tdc": "TDC", "actdc": "AC-TDC"}
DIFF = "actdc_minus_tdc"

# D31 metric names of the runner's per_ship dict (acship/metrics.py), main ones first.
MAIN_METRICS = ([f"rmse_{a}_after" for a in AXES] + [f"iae_{a}_after" for a in AXES]
                + [f"max_abs_{a}_after" for a in AXES] + ["effort_all", "tv_all"])
OTHER_METRICS = ([f"rmse_{a}_all" for a in AXES] + [f"iae_{a}_all" for a in AXES]
                 + [f"max_abs_{a}_all" for a in AXES] + ["effort_after", "tv_after"])
METRICS = MAIN_METRICS + OTHER_METRICS

_KIND = {"rmse": "RMSE", "iae": "IAE", "max_abs": "max |e|"}
_UNIT = {("rmse", "x"): "m", ("rmse", "y"): "m", ("rmse", "psi"): "rad",
         ("max_abs", "x"): "m", ("max_abs", "y"): "m", ("max_abs", "psi"): "rad",
         ("iae", "x"): "m s", ("iae", "y"): "m s", ("iae", "psi"): "rad s"}


#: metrics a sweep adds (acship.sweeps.sweep_results.derived_metrics, Controller.derived_metrics)
_OTHER = {"diverged_frac": ("fraction of ships diverged", "-"),
          "critic_steps_mean": ("critic inner steps per control step (D26)", "-"),
          "actor_steps_mean": ("actor inner steps per control step (D26)", "-"),
          "actor_saturation": ("share of |u_AC| > 0.95 action_scale (D17)", "-"),
          "wall_time_s": ("wall time of the cell", "s")}


def metric_label(name: str, t_after: float = 5.0) -> str:
    """'rmse_x_after' -> 'RMSE x, t >= 5 s (m)'; also a sweep's 'rmse_pos_all', its 'delta_<metric>'
    (the paired difference against the baseline cell) and its other metrics; a name it does not know
    is returned as it is."""
    if name.startswith("delta_"):
        return "paired difference of " + metric_label(name[len("delta_"):], t_after)
    if name in _OTHER:
        what, unit = _OTHER[name]
        return f"{what} ({unit})"
    *kind, last = name.split("_")
    if last not in ("all", "after") or not kind:
        return name
    if kind == ["rmse", "pos"]:
        return f"position RMSE, {'whole run' if last == 'all' else f't >= {t_after:g} s'} (m)"
    window = f"t >= {t_after:g} s" if last == "after" else "whole run"
    if kind[0] in ("effort", "tv"):
        what, unit = ("effort h sum |U|^2", "N^2 s") if kind[0] == "effort" else ("total variation of U", "N")
        return f"{what}, {window} ({unit})"
    ax = kind[-1]
    k = "_".join(kind[:-1])
    if (k, ax) not in _UNIT:
        return name
    return f"{_KIND[k]} {ax}, {window} ({_UNIT[(k, ax)]})"


# --------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------

def paired_difference(treated, baseline, level: float = 0.95) -> dict:
    """Per-ship d_b = treated_b - baseline_b over the ships where both are finite.

    Returns :func:`acship.metrics.summarize` of d (mean, std, Student-t
    interval, n) plus ``share_better``: the fraction of those ships with
    d_b < 0 (lower is better for every D31 metric; a tie is not better), and
    ``n_better``.
    """
    a = np.asarray(treated, dtype=np.float64).ravel()
    b = np.asarray(baseline, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired difference needs one value per ship in both runs, got {a.size} and {b.size}")
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok]
    out = summarize(d, level)
    out["n_better"] = int(np.sum(d < 0))
    out["share_better"] = float(np.mean(d < 0)) if d.size else float("nan")
    return out


def verdict(diff: dict) -> str:
    """'lower' / 'higher' when the 95% interval excludes 0, else 'unresolved' (or 'n/a')."""
    lo, hi = diff.get("ci_low", float("nan")), diff.get("ci_high", float("nan"))
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "n/a"
    if hi < 0:
        return "lower"
    if lo > 0:
        return "higher"
    return "unresolved"


def case_table(runs: dict) -> dict:
    """{metric: {"tdc": summary, "actdc": summary, DIFF: paired summary}} for one case."""
    table = {}
    for name in METRICS:
        if not all(name in runs[c].per_ship for c in CONTROLLERS):
            continue
        row = {c: summarize(runs[c].per_ship[name]) for c in CONTROLLERS}
        row[DIFF] = paired_difference(runs["actdc"].per_ship[name], runs["tdc"].per_ship[name])
        table[name] = row
    return table


# --------------------------------------------------------------------------
# Writing the table
# --------------------------------------------------------------------------

CSV_FIELDS = ("case", "metric", "controller", "mean", "std", "ci_low", "ci_high", "n", "n_better", "share_better")


def metrics_csv(tables: dict) -> str:
    """The TDC / AC-TDC metric tables of every case as CSV text (columns :data:`CSV_FIELDS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_FIELDS)
    for case, table in tables.items():
        for name, row in table.items():
            for ctrl in (*CONTROLLERS, DIFF):
                s = row[ctrl]
                w.writerow([case, name, ctrl] + [repr(float(s[k])) for k in ("mean", "std", "ci_low", "ci_high")]
                           + [s["n"], s.get("n_better", ""), repr(s["share_better"]) if "share_better" in s else ""])
    return buf.getvalue()


def read_metrics_csv(path: str | Path) -> dict:
    """{(case, metric, controller): {field: float}} from a metrics.csv."""
    out = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            vals = {k: (float(v) if v != "" else float("nan")) for k, v in r.items()
                    if k not in ("case", "metric", "controller")}
            out[(r["case"], r["metric"], r["controller"])] = vals
    return out


def fmt(x: float, digits: int = 4) -> str:
    """``x`` with ``digits`` significant digits; ``n/a`` for None or a non-finite value."""
    if x is None or not math.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    return f"{x:.{digits}g}"


def fmt_ci(s: dict) -> str:
    """A summary ``s`` as ``mean [ci_low, ci_high]``."""
    return f"{fmt(s['mean'])} [{fmt(s['ci_low'])}, {fmt(s['ci_high'])}]"


def markdown_table(table: dict, names, t_after: float) -> str:
    """One case's table of the metrics ``names``: TDC, AC-TDC, the paired difference and on how many ships AC-TDC is
    lower."""
    head = ("| metric | TDC | AC-TDC | AC-TDC - TDC (paired) | AC-TDC lower on |\n"
            "|---|---|---|---|---|\n")
    rows = []
    for name in names:
        if name not in table:
            continue
        r = table[name]
        d = r[DIFF]
        share = "n/a" if d["n"] == 0 else f"{d['n_better']}/{d['n']} ({100 * d['share_better']:.0f}%)"
        label = metric_label(name, t_after).replace("|", "\\|")  # a bare | would end the cell
        rows.append(f"| {label} | {fmt_ci(r['tdc'])} | {fmt_ci(r['actdc'])} | "
                    f"{fmt_ci(d)} | {share} |")
    return head + "\n".join(rows) + "\n"


TABLE_NOTE = ("Each cell: mean over ships [95% Student-t interval of the mean] (D31). The paired column is the "
              "mean of the per-ship difference AC-TDC minus TDC (same seed, so ship b sees the same noise under "
              "both), with its own interval; negative means AC-TDC is lower (better). Ships that diverged in "
              "either run are left out of the pair. U mixes N and N m, so effort and total variation mix "
              "units (D31).")


def metrics_markdown(tables: dict, runs_by_case: dict) -> str:
    """The metrics report (docs/RESULTS.md style) of every case: main and other windows."""
    parts = ["# Metrics: TDC against AC-TDC\n", TABLE_NOTE + "\n"]
    for case, table in tables.items():
        t_after = runs_by_case[case]["tdc"].cfg.metrics.t_after
        n = runs_by_case[case]["tdc"].cfg.batch
        parts.append(f"\n## {case} ({n} ships)\n\n{markdown_table(table, MAIN_METRICS, t_after)}")
        parts.append(f"\nOther windows:\n\n{markdown_table(table, OTHER_METRICS, t_after)}")
    return "".join(parts)


