"""``acship compare RUN_A RUN_B [...]``: two or more saved runs side by side.

For every D31 metric: the mean over ships and its 95% Student-t interval per run, and the
difference of each later run against the first.  The difference is paired when the runs share
seed, batch and episode: ship b then draws the same disturbance and sensor noise in every run
(common random numbers, :mod:`acship.seeding`), so d_b = m_b(RUN_X) - m_b(RUN_A) is taken ship by
ship and summarized (mean, 95% interval, D31); a ship diverged in either run is left out of the
pair.  Otherwise the comparison is unpaired, says so, and gives the difference of the means
with a Welch interval.  Runs whose time grid or metric window differ (``sim.dt``,
``sim.duration``, ``metrics.t_after``) measure different things: they are refused unless
``unpaired`` is asked for.

Written: ``compare.md`` (the tables and the pairing statement), ``compare.csv`` (tidy: one row
per metric and run or difference) and overlay figures (x-y path, states, inputs, and the
differences with their intervals).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..engine.metrics import summarize, t_quantile
from ..errors import ConfigError
from ..io.atomic import atomic_write_text
from ..io.saved import RunData, load_run
from .tables import MAIN_METRICS, METRICS, OTHER_METRICS, fmt, metric_label, paired_difference

#: config keys whose difference makes the runs' metrics incomparable (refused without --unpaired)
GRID_KEYS = (("sim.dt", lambda c: c.sim.dt, "s"), ("sim.duration", lambda c: c.sim.duration, "s"),
             ("metrics.t_after", lambda c: c.metrics.t_after, "s"))
CSV_FIELDS = ("metric", "label", "row", "run", "against", "kind", "mean", "std", "ci_low", "ci_high", "n",
              "n_lower")


@dataclass
class Comparison:
    """Two or more saved runs compared metric by metric (D31): per-run summaries and differences to the first."""

    labels: list[str]
    runs: list[RunData]
    paired: bool
    statement: str
    table: dict          # metric -> {"runs": [summary per run], "diffs": [difference per later run]}
    t_after: float


def labels_of(folders: list[Path]) -> list[str]:
    """Short names: the folders' names, or their paths where two names coincide."""
    names = [f.name or str(f) for f in folders]
    if len(set(names)) < len(names):
        names = [str(f) for f in folders]
    return names


def check_grid(runs: list[RunData], labels: list[str]) -> list[str]:
    """The GRID_KEYS in which a later run differs from the first, as phrases."""
    out = []
    for key, get, unit in GRID_KEYS:
        a = get(runs[0].cfg)
        for lab, r in zip(labels[1:], runs[1:]):
            if get(r.cfg) != a:
                out.append(f"{key} ({labels[0]} {a:g} {unit}, {lab} {get(r.cfg):g} {unit})")
    return out


def pairing(runs: list[RunData], labels: list[str], unpaired: bool) -> tuple[bool, str]:
    """(paired?, the sentence that says why)."""
    a = runs[0]
    why = []
    for lab, r in zip(labels[1:], runs[1:]):
        if r.cfg.seed != a.cfg.seed:
            why.append(f"{lab} has seed {r.cfg.seed}, {labels[0]} seed {a.cfg.seed}")
        if r.cfg.batch != a.cfg.batch:
            why.append(f"{lab} has {r.cfg.batch} ships, {labels[0]} {a.cfg.batch}")
        ea, eb = int(a.meta.get("episode", 0)), int(r.meta.get("episode", 0))
        if ea != eb:
            why.append(f"{lab} is episode {eb}, {labels[0]} episode {ea} (other noise streams)")
    if unpaired:
        why.insert(0, "--unpaired was asked for")
    if why:
        return False, ("Unpaired: " + "; ".join(why) + ". Ship b's noise is not shared between the runs, so each "
                       "difference is between the runs' means over ships, with a Welch 95% interval.")
    return True, (f"Paired: the runs share seed {a.cfg.seed}, {a.cfg.batch} ships and episode "
                  f"{int(a.meta.get('episode', 0))}, so ship b draws the same disturbance and sensor noise in each "
                  "(common random numbers). Each difference is taken ship by ship, then its mean and 95% "
                  "Student-t interval (D31); a ship diverged in either run is left out of the pair.")


def welch_difference(treated, baseline, level: float = 0.95) -> dict:
    """mean(treated) - mean(baseline) over each run's finite values, with the Welch interval
    (Welch-Satterthwaite degrees of freedom, rounded down: the conservative side)."""
    a = np.asarray(treated, dtype=np.float64).ravel()
    b = np.asarray(baseline, dtype=np.float64).ravel()
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    nan = float("nan")
    out = {"mean": nan, "std": nan, "ci_low": nan, "ci_high": nan, "n": int(min(a.size, b.size)),
           "n_treated": int(a.size), "n_baseline": int(b.size), "paired": False}
    if a.size == 0 or b.size == 0:
        return out
    out["mean"] = float(a.mean() - b.mean())
    if a.size < 2 or b.size < 2:
        return out
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0:
        out.update(ci_low=out["mean"], ci_high=out["mean"])
        return out
    dof = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    half = t_quantile(0.5 + level / 2, max(1, int(math.floor(dof)))) * se
    out.update(std=se, ci_low=out["mean"] - half, ci_high=out["mean"] + half)
    return out


def compare_runs(folders, unpaired: bool = False) -> Comparison:
    """Load the runs and build the comparison (refusing incomparable grids, see the module docstring)."""
    folders = [Path(f) for f in folders]
    if len(folders) < 2:
        raise ConfigError("compare: needs at least two run folders (RUN_A RUN_B ...)")
    runs = [load_run(f) for f in folders]
    labels = labels_of(folders)
    grid = check_grid(runs, labels)
    if grid and not unpaired:
        raise ConfigError(f"compare: the runs differ in {grid[0]}, so their metrics are not comparable ship by ship; "
                          "pass --unpaired to compare them anyway")
    paired, statement = pairing(runs, labels, unpaired)
    if grid:
        statement += " They also differ in " + ", ".join(grid) + "."
    table = {}
    for name in METRICS:
        if not all(name in r.per_ship for r in runs):
            continue
        base = runs[0].per_ship[name]
        diffs = []
        for r in runs[1:]:
            if paired:
                d = dict(paired_difference(r.per_ship[name], base), paired=True)
                d["n_lower"] = d["n_better"]
            else:
                d = welch_difference(r.per_ship[name], base)
            diffs.append(d)
        table[name] = {"runs": [summarize(r.per_ship[name]) for r in runs], "diffs": diffs}
    return Comparison(labels, runs, paired, statement, table, runs[0].cfg.metrics.t_after)


# --------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------

def fmt_summary(s: dict) -> str:
    """'0.1131 [0.103, 0.1232]', or the mean alone with why there is no interval (one ship)."""
    if s["n"] == 0 or not math.isfinite(s["mean"]):
        return "n/a"
    if not (math.isfinite(s["ci_low"]) and math.isfinite(s["ci_high"])):
        return f"{fmt(s['mean'])} (n = {s['n']}: no interval)"
    return f"{fmt(s['mean'])} [{fmt(s['ci_low'])}, {fmt(s['ci_high'])}]"


def markdown_table(comp: Comparison, names) -> str:
    """The comparison as a markdown table of the metrics ``names``: each run's mean [95% interval], the differences."""
    a = comp.labels[0]
    kind = "paired" if comp.paired else "unpaired"
    head = ["metric", *comp.labels, *(f"{b} - {a} ({kind})" for b in comp.labels[1:])]
    if comp.paired:
        head += [f"{b} lower on" for b in comp.labels[1:]]
    lines = ["| " + " | ".join(h.replace("|", "\\|") for h in head) + " |", "|" + "---|" * len(head)]
    for name in names:
        if name not in comp.table:
            continue
        row = comp.table[name]
        cells = [metric_label(name, comp.t_after).replace("|", "\\|")]
        cells += [fmt_summary(s) for s in row["runs"]] + [fmt_summary(d) for d in row["diffs"]]
        if comp.paired:
            cells += [f"{d['n_lower']}/{d['n']}" if d["n"] else "n/a" for d in row["diffs"]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown(comp: Comparison, figures: list[tuple[str, str]] = ()) -> str:
    """The whole comparison report (runs, statement, main and other metric tables, ``figures``) as markdown."""
    p = [f"# acship compare: {' against '.join(comp.labels)}\n\n"]
    for lab, r in zip(comp.labels, comp.runs):
        c = r.cfg
        p.append(f"- **{lab}**: `{r.folder}`: controller `{c.controller.kind}`, path `{c.path.kind}`, {c.batch} ships, "
                 f"seed {c.seed}, {c.sim.duration:g} s at dt {c.sim.dt:g} s\n")
    p.append(f"\n{comp.statement}\n\nEach cell: mean over ships [95% interval of the mean] (D31); a difference is the "
             f"later run minus {comp.labels[0]}, negative where the later run is lower (lower is better for every "
             "D31 metric). U mixes N and N m, so effort and total variation mix units (D31).\n\n")
    p.append("## Main metrics\n\n" + markdown_table(comp, MAIN_METRICS))
    p.append("\n## Other windows\n\n" + markdown_table(comp, OTHER_METRICS))
    if figures:
        p.append("\n## Figures\n\n" + "".join(f"**{cap}**\n\n![{cap}]({rel})\n\n" for cap, rel in figures))
    return "".join(p)


def csv_text(comp: Comparison) -> str:
    """The comparison as CSV text, one row per metric and run (columns :data:`CSV_FIELDS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_FIELDS)
    num = lambda v: repr(float(v)) if v is not None and math.isfinite(float(v)) else "nan"  # noqa: E731
    for name, row in comp.table.items():
        label = metric_label(name, comp.t_after)
        for lab, s in zip(comp.labels, row["runs"]):
            w.writerow([name, label, "run", lab, "", "run", num(s["mean"]), num(s["std"]), num(s["ci_low"]),
                        num(s["ci_high"]), s["n"], ""])
        for lab, d in zip(comp.labels[1:], row["diffs"]):
            kind = "paired difference" if d.get("paired") else "unpaired difference"
            w.writerow([name, label, "difference", lab, comp.labels[0], kind, num(d["mean"]), num(d["std"]),
                        num(d["ci_low"]), num(d["ci_high"]), d["n"], d.get("n_lower", "")])
    return buf.getvalue()


# --------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------

def comparison_figures(comp: Comparison) -> dict:
    """{name: (caption, Figure)}: overlays of the runs and their differences."""
    from ..viz import figures as F
    from ..viz import figures_signals as FS

    series = F.series_of(dict(zip(comp.labels, comp.runs)))
    ship = F.representative_ship(comp.runs)
    groups = {lab: [(metric_label(m, comp.t_after), comp.table[m]["diffs"][i], comp.table[m]["runs"][0]["mean"])
                    for m in MAIN_METRICS if m in comp.table] for i, lab in enumerate(comp.labels[1:])}
    kind = "paired by ship" if comp.paired else "unpaired"
    return {
        "differences": (f"differences against {comp.labels[0]} ({kind}), % of its mean, 95% intervals",
                        FS.differences(groups, comp.labels[0], title=f"against {comp.labels[0]}, {kind}")),
        "states": ("states and tracking errors, mean and 5-95% band of each run", F.states(series)),
        "path_xy": (f"x-y path, ship {ship}", F.path_xy(series, [ship])),
        "inputs": (f"control inputs, ship {ship}", F.inputs(series, [ship])),
    }


def default_out(folders) -> Path:
    """The default output folder of comparing ``folders``: ``compare_<names>`` beside the first."""
    folders = [Path(f) for f in folders]
    return folders[0].parent / ("compare_" + "_".join(f.name or "run" for f in folders))[:120]


def write_comparison(comp: Comparison, out: str | Path, formats=("png",), figures: bool = True) -> list[Path]:
    """compare.md, compare.csv and the figures under ``out`` (overwritten: they are derived files)."""
    from ..viz import figures as F

    out = Path(out)
    made, listed = [], []
    if figures:
        for name, (caption, fig) in comparison_figures(comp).items():
            path = F.save(fig, out / "figures", name, formats)
            made.append(path)
            listed.append((caption, path.relative_to(out).as_posix()))
    atomic_write_text(out / "compare.md", markdown(comp, listed))
    atomic_write_text(out / "compare.csv", csv_text(comp))
    return [out / "compare.md", out / "compare.csv", *made]
