"""Each study's committed tables recomputed from its committed per-ship values.

One table cell of every study (robustness, ablations, learning) is recomputed from the study's
committed per-ship CSV with an independent mean and 95% Student-t interval (scipy.stats.t, not
acship's summarize) and must match the number the README prints, to the digits it prints.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parent.parent
RESEARCH = ROOT / "research"


def t_interval(x) -> tuple[float, float, float]:
    """(mean, low, high): the mean and 95% Student-t interval of the finite values of ``x`` (scipy)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    lo, hi = stats.t.interval(0.95, x.size - 1, loc=x.mean(), scale=stats.sem(x))
    return float(x.mean()), float(lo), float(hi)


def block(readme: Path, key: str) -> list[dict]:
    """The Markdown table between ``<!-- begin: key -->`` and ``<!-- end: key -->`` of a README,
    as dicts by header (an empty header is its column index; a repeated one gets " #index")."""
    text = readme.read_text()
    body = text.split(f"<!-- begin: {key} -->", 1)[1].split(f"<!-- end: {key} -->", 1)[0]
    lines = [ln for ln in body.splitlines() if ln.startswith("|")]
    head = []
    for i, h in enumerate(lines[0].strip("|").split("|")):
        h = h.strip() or str(i)
        head.append(h if h not in head else f"{h} #{i}")   # a repeated header: the first keeps its name
    return [dict(zip(head, (c.strip() for c in ln.strip("|").split("|")))) for ln in lines[2:]]


NUM = re.compile(r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?")


def printed(cell: str) -> list[tuple[float, float]]:
    """The numbers of a printed cell ("0.2024 [0.1829, 0.2218]"), each with half a unit of its last
    printed digit (the rounding it may carry)."""
    out = []
    for s in NUM.findall(cell):
        mant, _, exp = s.partition("e")
        dec = len(mant.split(".")[1]) if "." in mant else 0
        out.append((float(s), 0.5 * 10.0 ** (int(exp or 0) - dec) * (1 + 1e-9)))
    return out


def assert_printed(cell: str, values) -> None:
    nums = printed(cell)
    assert len(nums) == len(values), (cell, values)
    for (p, tol), v in zip(nums, values):
        assert abs(p - v) <= tol, f"{cell!r}: recomputed {values}"


def test_robustness_cell_from_per_ship_csv():
    folder = RESEARCH / "robustness"
    rows = list(csv.DictReader((folder / "per_ship.csv").open()))
    sel = {}
    for r in rows:
        if (r["case"], r["controller"], r["observer"], r["metric"]) == ("case1", "tdc", "ekf", "pos_rmse_after_m"):
            sel.setdefault(float(r["sigma_p_m"]), {})[int(r["ship"])] = float(r["value"])
    ships = sorted(sel[0.1])
    assert len(ships) == 10
    hi_noise = np.array([sel[0.1][i] for i in ships])
    no_noise = np.array([sel[0.0][i] for i in ships])
    table = block(folder / "README.md", "results")
    row = next(r for r in table if (r["case"], r["controller"], r["observer"], r["sigma_p (m)"]) ==
               ("case1", "tdc", "ekf", "0.1"))
    assert_printed(row["position RMSE, t >= 5 s (m) [95% CI]"], t_interval(hi_noise))
    # the paired change: ship i at 0.1 m against the same ship (same draws) at 0 m
    assert_printed(row["paired change (m) [95% CI]"], t_interval(hi_noise - no_noise))


def _ablation_values(folder: Path, label: str, metric: str, **cols) -> np.ndarray:
    vals = {}
    for r in csv.DictReader((folder / "per_ship.csv").open()):
        if r["label"] == label and r["metric"] == metric and all(r[k] == v for k, v in cols.items()):
            vals.setdefault(r["cell"], {})[int(r["ship"])] = float(r["value"]) if r["value"] else math.nan
    assert len(vals) == 1, vals.keys()
    (v,) = vals.values()
    return np.array([v[b] for b in sorted(v)])


def test_ablation_cell_from_per_ship_csv():
    folder = RESEARCH / "ablations" / "results" / "i"
    k = {"controller.learner.fixed_gain": "20.0", "controller.tde_recursion": "own"}
    cell = _ablation_values(folder, "fixed-pd", "rmse_pos_all", **k)
    base = _ablation_values(folder, "tdc", "rmse_pos_all")
    assert cell.size == base.size == 32
    row = next(r for r in block(RESEARCH / "ablations" / "README.md", "ablation-i")
               if r["label"] == "fixed-pd" and all(r[c] == v for c, v in k.items()))
    assert_printed(row["rmse_pos_all"], t_interval(cell))
    assert_printed(row["Δ rmse_pos_all"], t_interval(cell - base))


def test_learning_cell_from_per_ship_csv():
    folder = RESEARCH / "learning"
    vals: dict = {}
    for r in csv.DictReader((folder / "results" / "per_ship.csv").open()):
        if r["condition"] == "case2" and r["metric"] == "rmse_pos_after" and r["ship"] != "":
            vals.setdefault(r["controller"], {})[int(r["ship"])] = float(r["value"])
    best = np.array([vals["tdc-best"][b] for b in sorted(vals["tdc-best"])])
    paper = np.array([vals["tdc-paper"][b] for b in sorted(vals["tdc-paper"])])
    assert best.size == paper.size == 32
    row = next(r for r in block(folder / "README.md", "4a") if (r["condition"], r["controller"]) ==
               ("case2", "tdc-best"))
    # 4 significant digits for the mean, 3 for the interval's ends (analyse.py's ci())
    m, lo, hi = t_interval(best)
    assert row["pos. RMSE t>=5 s (m)"] == f"{m:.4g} [{lo:.3g}, {hi:.3g}]"
    m, lo, hi = t_interval(best - paper)
    assert row["- tdc-paper (paired)"] == f"{m:.4g} [{lo:.3g}, {hi:.3g}]"


def test_learning_grid_cell_from_per_ship_csv():
    # 4a: the chosen cell of case 2's grid (grid_case2.csv, 5 significant digits) from its 16 ships
    folder = RESEARCH / "learning" / "results" / "a"
    chosen = next(r for r in csv.DictReader((folder / "grid_case2.csv").open()) if r["chosen"] == "1")
    ships = [r for r in csv.DictReader((folder / "per_ship_case2.csv").open())
             if (r["kp"], r["kd"], r["mbar_f"]) == (chosen["kp"], chosen["kd"], chosen["mbar_f"])]
    assert len(ships) == 16
    for m in ("rmse_pos_after", "rmse_psi_after"):
        mean = np.mean([float(r[m]) for r in ships])
        assert f"{mean:.5g}" == chosen[m], m
    mean = np.mean([float(r["effort_all"]) for r in ships])
    assert f"{mean:.6g}" == chosen["effort_all"]


def test_learning_4c_cell_from_per_ship_csv():
    # 4c: one policy's nominal row (case 1): its position RMSE, and its paired difference to the best TDC
    # with the percentage of the best TDC's mean, from its 32 held-out ships and the best TDC's
    folder = RESEARCH / "learning"
    name = "sac_best_case2_s0"
    vals: dict = {}
    for r in csv.DictReader((folder / "results" / "per_ship.csv").open()):
        if r["condition"] == "case1" and r["metric"] == "rmse_pos_after" and r["ship"] != "":
            vals.setdefault(r["controller"], {})[int(r["ship"])] = float(r["value"])
    pol = np.array([vals[name][b] for b in sorted(vals[name])])
    best = np.array([vals["tdc-best"][b] for b in sorted(vals["tdc-best"])])
    assert pol.size == best.size == 32
    row = next(r for r in block(folder / "README.md", "4c") if (r["condition"], r["controller"]) == ("case1", name))
    m, lo, hi = t_interval(pol)
    assert row["pos. RMSE t>=5 s (m)"] == f"{m:.4g} [{lo:.3g}, {hi:.3g}]"
    m, lo, hi = t_interval(pol - best)
    cell = row["pos. RMSE - best TDC (m)"]
    assert cell.startswith(f"{m:.4g} [{lo:.3g}, {hi:.3g}] ("), cell
    pct = printed(cell.split("(", 1)[1])[0]
    assert abs(pct[0] - 100 * m / best.mean()) <= pct[1]
    assert cell.endswith("lower)" if hi < 0 else "higher)" if lo > 0 else "unresolved)")


@pytest.mark.parametrize("run", ["ppo-residual-nodr-s0", "ppo-direct-nodr-s0", "apg-residual-dr-s0"])
def test_learning_at_sea_cell_from_per_ship_csv(run):
    """The transfer plan's table: a residual, a direct policy and a randomised run against the best classical
    controller on shifted-model, the best re-chosen from the CSV (lowest mean leaderboard cost) and the paired
    interval recomputed with scipy."""
    folder = RESEARCH / "learning_at_sea"
    vals: dict = {}
    classical = set()
    for r in csv.DictReader((folder / "results" / "per_ship.csv").open()):
        if r["scenario"] == "shifted-model":
            vals.setdefault((r["controller"], r["metric"]), {})[int(r["ship"])] = float(r["value"])
            if r["role"] == "classical":
                classical.add(r["controller"])
    assert {"mpc", "tdc-applied", "tdc-applied-tuned"} <= classical     # every classical entry of the leaderboard
    best = min(classical, key=lambda c: np.mean(list(vals[c, "cost"].values())))
    ships = sorted(vals[best, "rmse_pos_after"])
    assert len(ships) == 32
    diff = np.array([vals[run, "rmse_pos_after"][i] - vals[best, "rmse_pos_after"][i] for i in ships])
    text = (folder / "README.md").read_text()
    body = text.split("<!-- begin: transfer-tables -->", 1)[1].split("<!-- end: transfer-tables -->", 1)[0]
    section = body.split("### shifted-model", 1)[1].split("\n### ", 1)[0]
    assert f"**{best}**" in section
    table = [ln for ln in section.split("| learner |", 1)[1].splitlines() if ln.startswith("|")]
    row = next(ln for ln in table if ln.startswith(f"| {run} |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert_printed(cells[1], t_interval(diff))
