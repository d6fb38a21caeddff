"""Plots of a sweep's tidy table, chosen by the grid's shape.

The axes of a sweep are its result columns that take more than one value.
``auto`` picks, per metric:

- one categorical axis (strings, booleans, lists): bars with 95% intervals;
- one numeric axis: a line with a 95% band (log x when the values span a
  factor of 50 or more and are all positive);
- two axes forming a full grid: a heatmap of the mean, and, when one axis is
  numeric and the other has at most 8 values, lines with bands, one per value
  of the other axis;
- anything else (three or more axes, or cells that do not form a grid): bars
  over the cells.

A sweep file may list ``[[plots]]`` of its own instead (add ``{kind = "auto"}``
among them to keep the automatic ones), each optionally restricted to the
cells whose columns match ``where = {column = value}``: ``kind = "scatter"`` with
``x`` and ``y`` metrics (e.g. tracking error against control effort, study e)
and an optional ``color`` column, or ``bars`` / ``lines`` / ``heatmap`` with
the axes named (``x``, and ``y`` or ``color``) and an optional ``metrics``
list.  Every figure is written atomically (acship.io).
"""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np

from ..analysis.tables import metric_label
from ..io.atomic import atomic_write_bytes
from .sweep_spec import _fmt_value, column_value, get_dotted

MAX_LINES = 8


def parse_cell_value(text: str):
    """A results.csv column value back to a Python value (number, bool, list, or string)."""
    if text == "":
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _f(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


class Table:
    """The tidy rows of results.csv, indexed by cell and metric."""

    def __init__(self, rows: list[dict], columns: list[str]):
        self.columns = columns
        self.cells: list[str] = []
        self.values: dict[str, dict] = {}      # cell -> column -> raw text
        self.stats: dict[tuple, tuple] = {}    # (cell, metric) -> (mean, lo, hi)
        self.metrics: list[str] = []
        for r in rows:
            c = r["cell"]
            if c not in self.values:
                self.cells.append(c)
                self.values[c] = {k: r.get(k, "") for k in columns}
            if r["metric"] not in self.metrics:
                self.metrics.append(r["metric"])
            self.stats[(c, r["metric"])] = (_f(r["mean"]), _f(r["ci_low"]), _f(r["ci_high"]))

    def distinct(self, col: str) -> list[str]:
        """The distinct values of column ``col``, in order of appearance."""
        seen: list[str] = []
        for c in self.cells:
            v = self.values[c].get(col, "")
            if v not in seen:
                seen.append(v)
        return seen

    def numeric(self, col: str) -> bool:
        """True when every value of ``col`` is a number."""
        vals = [parse_cell_value(v) for v in self.distinct(col)]
        return bool(vals) and all(_is_num(v) for v in vals)

    def axes(self) -> list[str]:
        """The columns whose value varies between cells."""
        return [k for k in self.columns if len(self.distinct(k)) > 1]

    def full_grid(self, axes: list[str]) -> bool:
        """True when the cells are exactly the product of the ``axes``' values."""
        combos = {tuple(self.values[c][k] for k in axes) for c in self.cells}
        return len(combos) == len(self.cells) == int(np.prod([len(self.distinct(k)) for k in axes]))

    def stat(self, cell: str, metric: str) -> tuple:
        """(mean, ci_low, ci_high) of ``metric`` in ``cell`` (NaN when absent)."""
        return self.stats.get((cell, metric), (float("nan"),) * 3)

    def label(self, cell: str, axes: list[str]) -> str:
        """The cell's label from its values on ``axes``."""
        parts = [self.values[cell][k] for k in axes]
        return ", ".join(p for p in parts if p) or cell


def _sorted_values(tab: Table, col: str) -> list[str]:
    vals = tab.distinct(col)
    if tab.numeric(col):
        vals = sorted(vals, key=lambda v: float(parse_cell_value(v)))
    return vals


def _log_x(tab: Table, col: str) -> bool:
    xs = [float(parse_cell_value(v)) for v in tab.distinct(col)]
    return all(x > 0 for x in xs) and max(xs) / min(xs) >= 50


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())
    return path


def _figure(w=6.0, h=4.0):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h))


def _errs(stats):
    m = np.array([s[0] for s in stats])
    lo = np.array([s[1] for s in stats])
    hi = np.array([s[2] for s in stats])
    return m, np.where(np.isfinite(lo), m - lo, 0.0), np.where(np.isfinite(hi), hi - m, 0.0), lo, hi


def _ylabel(metric: str, t_after: float, what: str = "mean, 95% interval") -> str:
    """The metric's name, window and unit (acship.analysis.tables.metric_label), and what is drawn."""
    return f"{metric_label(metric, t_after)}\n{what}"


def plot_bars(tab: Table, metric: str, x: str | None, path: Path, title: str = "", t_after: float = 5.0) -> Path:
    """Bars of the mean with 95% intervals, one per value of ``x`` (or per cell)."""
    if x is None:
        axes = tab.axes()
        cells = tab.cells
        labels = [tab.label(c, axes) for c in cells]
    else:
        vals = _sorted_values(tab, x)
        cells = [next(c for c in tab.cells if tab.values[c][x] == v) for v in vals]
        labels = vals
    m, el, eh, _, _ = _errs([tab.stat(c, metric) for c in cells])
    fig = _figure(max(4.0, 0.6 * len(cells) + 2), 4.0)
    ax = fig.subplots()
    pos = np.arange(len(cells))
    ax.bar(pos, np.nan_to_num(m), yerr=[el, eh], capsize=4, color="tab:blue", alpha=0.8)
    for i, v in enumerate(m):
        if not np.isfinite(v):
            ax.text(i, 0, "n/a", ha="center", va="bottom", rotation=90, color="gray")
    if metric.startswith("delta_"):
        ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xticks(pos)
    ax.set_xticklabels(labels, rotation=30 if len(cells) > 4 else 0, ha="right" if len(cells) > 4 else "center")
    ax.set_xlabel(x or "cell")
    ax.set_ylabel(_ylabel(metric, t_after, "mean over ships, 95% interval (bars)"), fontsize=8)
    ax.set_title(title or metric)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def plot_lines(tab: Table, metric: str, x: str, color: str | None, path: Path, title: str = "",
               log_x: bool | None = None, t_after: float = 5.0) -> Path:
    """Mean against a numeric ``x`` with its 95% interval at each point (error bars) and, where a
    line has two points or more, the band between them; one line per value of ``color``."""
    fig = _figure()
    ax = fig.subplots()
    groups = _sorted_values(tab, color) if color else [None]
    for g in groups:
        cells = [c for c in tab.cells if g is None or tab.values[c][color] == g]
        cells.sort(key=lambda c: float(parse_cell_value(tab.values[c][x])))
        xs = np.array([float(parse_cell_value(tab.values[c][x])) for c in cells])
        m, el, eh, lo, hi = _errs([tab.stat(c, metric) for c in cells])
        (ln,) = ax.plot(xs, m, marker="o", label=None if g is None else f"{color} = {g}")
        # an interval is drawn at every point (a single point has no band to show it)
        ax.errorbar(xs, m, yerr=[el, eh], fmt="none", ecolor=ln.get_color(), capsize=3, linewidth=0.8)
        ok = np.isfinite(lo) & np.isfinite(hi)
        if ok.sum() >= 2:
            ax.fill_between(xs[ok], lo[ok], hi[ok], color=ln.get_color(), alpha=0.2, linewidth=0)
    if metric.startswith("delta_"):
        ax.axhline(0.0, color="black", linewidth=0.8, label="0: no difference")
    if log_x if log_x is not None else _log_x(tab, x):
        ax.set_xscale("log")
    ax.set_xlabel(x)
    ax.set_ylabel(_ylabel(metric, t_after, "mean over ships, 95% interval (bars, band)"), fontsize=8)
    ax.set_title(title or metric)
    ax.grid(alpha=0.3)
    if color or metric.startswith("delta_"):
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_heatmap(tab: Table, metric: str, x: str, y: str, path: Path, title: str = "", t_after: float = 5.0) -> Path:
    """Mean of ``metric`` over a two-key grid (failed cells blank)."""
    xs, ys = _sorted_values(tab, x), _sorted_values(tab, y)
    grid = np.full((len(ys), len(xs)), np.nan)
    for c in tab.cells:
        i, j = ys.index(tab.values[c][y]), xs.index(tab.values[c][x])
        grid[i, j] = tab.stat(c, metric)[0]
    fig = _figure(max(4.5, 0.9 * len(xs) + 2.5), max(3.5, 0.6 * len(ys) + 2))
    ax = fig.subplots()
    im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, label=_ylabel(metric, t_after, "mean over ships"))
    ax.set_xticks(range(len(xs)))
    ax.set_xticklabels(xs, rotation=30 if len(xs) > 5 else 0)
    ax.set_yticks(range(len(ys)))
    ax.set_yticklabels(ys)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    finite = grid[np.isfinite(grid)]
    mid = float(np.median(finite)) if finite.size else 0.0
    for i in range(len(ys)):
        for j in range(len(xs)):
            v = grid[i, j]
            txt = "n/a" if not np.isfinite(v) else f"{v:.3g}"
            ax.text(j, i, txt, ha="center", va="center", fontsize=7,
                    color="white" if np.isfinite(v) and v < mid else "black")
    ax.set_title(title or metric)
    return _save(fig, path)


def plot_scatter(tab: Table, xm: str, ym: str, color: str | None, label: str | None, path: Path,
                 title: str = "", t_after: float = 5.0) -> Path:
    """Metric against metric, one point per cell with 95% intervals on both, coloured by a column."""
    fig = _figure(6.5, 4.5)
    ax = fig.subplots()
    groups = tab.distinct(color) if color else [None]
    for g in groups:
        cells = [c for c in tab.cells if g is None or tab.values[c][color] == g]
        mx, xl, xh, _, _ = _errs([tab.stat(c, xm) for c in cells])
        my, yl, yh, _, _ = _errs([tab.stat(c, ym) for c in cells])
        ax.errorbar(mx, my, xerr=[xl, xh], yerr=[yl, yh], fmt="o", capsize=3, ms=5,
                    label=None if g is None else f"{color} = {g}")
        if label:
            for c, a, b in zip(cells, mx, my):
                if np.isfinite(a) and np.isfinite(b):
                    ax.annotate(tab.values[c].get(label, ""), (a, b), fontsize=6, xytext=(3, 3),
                                textcoords="offset points")
    ax.set_xlabel(_ylabel(xm, t_after).replace("\n", ": "), fontsize=8)
    ax.set_ylabel(_ylabel(ym, t_after), fontsize=8)
    ax.set_title(title or f"{ym} against {xm}")
    ax.grid(alpha=0.3)
    if color:
        ax.legend(fontsize=8)
    return _save(fig, path)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "-" for ch in name)


def auto_kinds(tab: Table) -> list[tuple]:
    """The plots the grid's shape calls for: [(kind, x, y_or_color)]."""
    axes = tab.axes()
    if not axes:
        return []
    if len(axes) == 1:
        return [("lines", axes[0], None)] if tab.numeric(axes[0]) else [("bars", axes[0], None)]
    if len(axes) == 2 and tab.full_grid(axes):
        a, b = axes
        out = [("heatmap", b, a)]
        num = [k for k in axes if tab.numeric(k)]
        if num:
            x = max(num, key=lambda k: len(tab.distinct(k)))
            other = b if x == a else a
            if len(tab.distinct(other)) <= MAX_LINES:
                out.append(("lines", x, other))
        return out
    return [("bars", None, None)]


def plot_sweep(sweep, rows: list[dict], out: Path) -> list[Path]:
    """All figures of a sweep into ``out`` (``<kind>_<metric>.png``); returns their paths."""

    all_rows = rows
    tab = Table(rows, sweep.columns)
    if not tab.cells:
        return []
    # the metric window of the labels: the first cell's (a sweep that varies it says so in its columns)
    t_after = float(get_dotted(sweep.cells[0].raw, "metrics.t_after", 5.0)) if sweep.cells else 5.0
    out = Path(out)
    paths: list[Path] = []
    specs = sweep.plots or [{"kind": "auto"}]  # a sweep's own [[plots]] replace the automatic ones
    for p in specs:
        kind = p.get("kind", "auto")
        metrics = p.get("metrics", tab.metrics)
        title = p.get("title", "")
        name = p.get("name", "")
        sub = ""
        if "where" in p:
            want = {k: _fmt_value(column_value(k, v)) for k, v in p["where"].items()}
            sel = [r for r in all_rows if all(r.get(k) == v for k, v in want.items())]
            tab = Table(sel, [k for k in sweep.columns if k not in want])
            if not tab.cells:
                continue
            name = name or "_".join(f"{k.split('.')[-1]}-{v}" for k, v in want.items())
            sub = ", ".join(f"{k} = {v}" for k, v in want.items())
        else:
            tab = Table(all_rows, sweep.columns)
        if kind == "scatter":
            fn = out / f"{_safe((name + '_' if name else '') + 'scatter_' + p['y'] + '_vs_' + p['x'])}.png"
            t = title or (f"{p['y']} against {p['x']} ({sub})" if sub else "")
            paths.append(plot_scatter(tab, p["x"], p["y"], p.get("color"), p.get("label"), fn, t, t_after))
            continue
        kinds = auto_kinds(tab) if kind == "auto" else [(kind, p["x"], p.get("y", p.get("color")))]
        for k, x, y in kinds:
            for m in metrics:
                if not any(np.isfinite(tab.stat(c, m)[0]) for c in tab.cells):
                    continue  # nothing to draw (a metric no cell produced, or every ship diverged)
                stem = _safe(f"{name + '_' if name else ''}{k}_{m}")
                fn = out / f"{stem}.png"
                t = title or (f"{m} ({sub})" if sub else "")
                try:
                    if k == "bars":
                        paths.append(plot_bars(tab, m, x, fn, t, t_after))
                    elif k == "lines":
                        paths.append(plot_lines(tab, m, x, y, fn, t, p.get("log_x"), t_after))
                    elif k == "heatmap":
                        paths.append(plot_heatmap(tab, m, x, y, fn, t, t_after))
                except (ValueError, KeyError, IndexError) as exc:  # one bad figure must not stop the rest
                    print(f"acship sweep: plot {fn.name} skipped ({type(exc).__name__}: {exc})", file=sys.stderr)
    return paths
