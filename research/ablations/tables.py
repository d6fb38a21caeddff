"""The ablation README's tables, recomputed from the committed per-ship values.

    python research/ablations/tables.py [--results research/ablations/results] [--readme research/ablations/README.md]

Every statistic in a table comes from ``results/<study>/per_ship.csv`` (the sweep's per-ship values,
``acship sweep`` writes it): a cell's mean and 95% Student-t interval over its ships
(acship.engine.metrics.summarize, D31), and the ``Δ`` columns, the paired difference cell - baseline
ship by ship (acship.sweeps.sweep_results.paired_summary: ship b of every cell draws the same random
streams; a ship diverged in either cell is left out).  From the sweep's ``results.csv`` come only
what is not a per-ship statistic: the cells' order, the count of diverged ships (``div``), the
cell's wall time (``wall_time_s``) and which cell is each cell's baseline (its ``baseline`` column).
The tables sit between ``<!-- begin: ablation-<study> -->`` / ``<!-- end: ... -->`` markers of the
README, rewritten on every run (``--readme ''`` prints them instead).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from acship.engine.metrics import summarize  # noqa: E402
from acship.sweeps.sweep_results import paired_summary  # noqa: E402

#: the README's tables: marker key -> (results folder, metrics shown, metrics with a Δ column)
M3 = ["rmse_pos_all", "rmse_psi_all", "effort_all"]
TABLES = {
    "a": ("a", [*M3, "actor_saturation"], M3),
    "b": ("b", [*M3, "actor_saturation"], M3),
    "c": ("c", M3, M3),
    "d": ("d", [*M3, "actor_saturation"], M3),
    "e": ("e", M3, M3),
    "f": ("f", [*M3, "actor_saturation"], M3),
    "g": ("g", ["rmse_pos_all", "effort_all", "wall_time_s", "critic_steps_mean", "actor_steps_mean"],
          ["rmse_pos_all", "effort_all"]),
    "h_scale": ("h_scale", [*M3, "actor_saturation"], M3),
    "h_lr": ("h_lr", [*M3, "actor_saturation"], M3),
    "i": ("i", M3, M3),
}
HIDDEN_COLUMNS = ("controller.kind",)   # a sweep column the tables leave out (the label says it)
RESULT_FIELDS = ("metric", "mean", "std", "ci_low", "ci_high", "n", "ships", "diverged", "status", "error",
                 "wall_time", "baseline")


def fmt(x: float) -> str:
    """A number as the tables print it: 3 decimals for 0.001 <= |x| < 1 (and 0), else 3 significant
    digits; n/a for NaN."""
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.3f}" if x == 0 or 0.001 <= abs(x) < 1 else f"{x:.3g}"


def interval(s: dict) -> str:
    """``mean [ci_low, ci_high]`` of a summarize() result (the mean alone where n = 1)."""
    if s["n"] == 1:
        return fmt(s["mean"])
    return f"{fmt(s['mean'])} [{fmt(s['ci_low'])}, {fmt(s['ci_high'])}]"


def load_per_ship(path: Path) -> dict:
    """per_ship.csv -> {cell: {metric: (ships,) float array, NaN where the value is empty}}."""
    out: dict[str, dict[str, dict[int, float]]] = {}
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            v = float(r["value"]) if r["value"] != "" else float("nan")
            out.setdefault(r["cell"], {}).setdefault(r["metric"], {})[int(r["ship"])] = v
    return {c: {m: np.array([vals[b] for b in sorted(vals)]) for m, vals in ms.items()} for c, ms in out.items()}


def load_cells(path: Path) -> tuple[list[str], dict]:
    """results.csv -> (columns, {cell: {"columns", "diverged", "ships", "status", "wall_time", "baseline"}}),
    cells in the file's order."""
    cells: dict[str, dict] = {}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        columns = [k for k in reader.fieldnames if k != "cell" and k not in RESULT_FIELDS]
        for r in reader:
            c = cells.setdefault(r["cell"], {"columns": {k: r[k] for k in columns}, "diverged": r["diverged"],
                                             "ships": r["ships"], "status": r["status"], "wall_time": None,
                                             "baseline": ""})
            if r["metric"] == "wall_time_s" and r["mean"]:
                c["wall_time"] = float(r["mean"])
            if r["metric"].startswith("delta_") and r.get("baseline"):
                c["baseline"] = r["baseline"]
    return columns, cells


def table(folder: Path, metrics: list[str], deltas: list[str]) -> str:
    """The Markdown table of one study folder (results.csv and per_ship.csv)."""
    columns, cells = load_cells(folder / "results.csv")
    per = load_per_ship(folder / "per_ship.csv")
    shown = [k for k in columns if k not in HIDDEN_COLUMNS]
    head = [*shown, *metrics, "div", *(f"Δ {m}" for m in deltas)]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    for cid, c in cells.items():
        vals = per.get(cid, {})
        row = [c["columns"][k] for k in shown]
        for m in metrics:
            if m == "wall_time_s":
                row.append(fmt(c["wall_time"]) if c["wall_time"] is not None else "missing")
            else:
                row.append(interval(summarize(vals[m])) if m in vals else "missing")
        row.append(f"{c['diverged']}/{c['ships']}")
        base = per.get(c["baseline"]) if c["baseline"] else None
        for m in deltas:
            if base is None or m not in vals or m not in base:
                row.append("—")
            else:
                row.append(interval(paired_summary(vals[m], base[m])))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def splice(text: str, key: str, body: str) -> str:
    """``text`` with the block between ``<!-- begin: key -->`` and ``<!-- end: key -->`` replaced."""
    b, e = f"<!-- begin: {key} -->", f"<!-- end: {key} -->"
    i, j = text.find(b), text.find(e)
    if i < 0 or j < i:
        raise SystemExit(f"tables.py: README has no {b!r} ... {e!r} block")
    return text[:i + len(b)] + "\n" + body + text[j:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default=str(HERE / "results"))
    ap.add_argument("--readme", default=str(HERE / "README.md"), help="'' prints the tables instead")
    a = ap.parse_args(argv)
    res = Path(a.results)
    blocks = {}
    for key, (sub, metrics, deltas) in TABLES.items():
        if not (res / sub / "per_ship.csv").is_file():
            print(f"tables.py: {res / sub / 'per_ship.csv'} missing: table {key} left as it is", file=sys.stderr)
            continue
        blocks[f"ablation-{key}"] = table(res / sub, metrics, deltas)
    if not a.readme:
        for k, v in blocks.items():
            print(f"{k}\n{v}")
        return 0
    readme = Path(a.readme)
    text = readme.read_text()
    for k, v in blocks.items():
        text = splice(text, k, v)
    readme.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
