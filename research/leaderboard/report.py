"""The generated parts of docs/leaderboard.md, from a leaderboard folder (default research/leaderboard/results).

Writes, between ``<!-- begin: KEY -->`` / ``<!-- end: KEY -->`` markers of docs/leaderboard.md:

- ``leaders``: per scenario, the entries of rank 1 in cost, the paired cost difference of the next entry
  to the leader (mean [95 % interval], resolved or not), the rank-1 entries in position RMSE alone and
  the input total variation of both leaders;
- ``sensitivity``: per scenario, the rank-1 entries when the cost's total-variation weight is 0, 1e-5,
  1e-4 (the cost every entry was tuned for) or 1e-3, recomputed per ship from ``per_ship.csv``
  (position RMSE after t_a + 1e-6 effort + w TV), ranks resolved-only as in the tables;
- ``result``: the leaderboard's own ``leaderboard.md`` (its command, compute time and every table);

and between ``<!-- begin: tuned -->`` / ``<!-- end: tuned -->`` of docs/TUNING.md, one row per folder of
research/leaderboard/tuned/ (its tuning.json): the budget spent, the wall time, the best cost and
parameters, each parameter that ended within 2 % of its range's width (log width on a log scale) of an
edge flagged, since the range may have cut off a better value.

    python research/leaderboard/report.py [research/leaderboard/results]
"""

from __future__ import annotations

import csv
import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from acship.analysis.tables import paired_difference, verdict  # noqa: E402
from acship.leaderboard.board import METRICS, rank  # noqa: E402

DOC = ROOT / "docs/leaderboard.md"
TUNING_DOC = ROOT / "docs/TUNING.md"
TUNED = ROOT / "research/leaderboard/tuned"
TV_WEIGHTS = (0.0, 1e-5, 1e-4, 1e-3)


def _f(x: float) -> str:
    return f"{x:.4g}"


def _ci(d: dict) -> str:
    return f"{_f(d['mean'])} [{_f(d['ci_low'])}, {_f(d['ci_high'])}]"


def per_ship(folder: Path) -> dict:
    """{entry: {metric: (B,)}} from a scenario's per_ship.csv."""
    out: dict = {}
    with open(folder / "per_ship.csv") as f:
        for r in csv.DictReader(f):
            d = out.setdefault(r["controller"], {m: [] for m, _, _ in METRICS})
            for m in d:
                d[m].append(float(r[m]))
    return {n: {m: np.asarray(v) for m, v in d.items()} for n, d in out.items()}


def leaders_table(board: dict, results: Path) -> str:
    head = ["scenario", "leader(s) in cost", "next entry - leader: cost", "leader(s) in position RMSE alone",
            "position RMSE of the cost leader (m)", "TV: cost leader / RMSE leader"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in board["scenarios"].items():
        rows = s["rows"]
        v = per_ship(results / name)
        first = [r["name"] for r in rows if r["rank"] == 1]
        best = s["best"]
        nxt = min((r for r in rows if r["name"] != best), key=lambda r: r["summary"]["cost"]["mean"])
        d = paired_difference(v[nxt["name"]]["cost"], v[best]["cost"])
        pos_first = [r["name"] for r in rows if r.get("rank_pos") == 1]
        pos_best = min(rows, key=lambda r: r["summary"]["rmse_pos_after"]["mean"])
        cost_leader = next(r for r in rows if r["name"] == best)
        lines.append("| " + " | ".join([
            name, ", ".join(first), f"{nxt['name']}: {_ci(d)} {verdict(d)}", ", ".join(pos_first),
            _ci(cost_leader["summary"]["rmse_pos_after"]),
            f"{_f(cost_leader['summary']['tv_all']['mean'])} / {_f(pos_best['summary']['tv_all']['mean'])}"]) + " |")
    return "\n".join(lines) + "\n"


def sensitivity_table(board: dict, results: Path) -> str:
    head = ["scenario", *(f"rank 1 at TV weight {w:g}" for w in TV_WEIGHTS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in board["scenarios"]:
        v = per_ship(results / name)
        cells = [name]
        for w in TV_WEIGHTS:
            runs = {}
            for n, m in v.items():
                vals = dict(m)
                vals["cost"] = m["rmse_pos_after"] + 1e-6 * m["effort_all"] + w * m["tv_all"]
                runs[n] = {"values": vals, "tuned": True, "diverged": 0, "kind": ""}
            ranked = rank(runs)
            top = [r["name"] for r in ranked["rows"] if r["rank"] == 1]
            cells.append(", ".join(top))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _at_edge(value: float, spec: dict) -> str:
    import math

    lo, hi = float(spec["low"]), float(spec["high"])
    f = (lambda x: math.log(x)) if spec.get("log") else (lambda x: x)
    w = f(hi) - f(lo)
    if f(value) - f(lo) <= 0.02 * w:
        return " (low edge)"
    if f(hi) - f(value) <= 0.02 * w:
        return " (high edge)"
    return ""


def tuned_table() -> str:
    """One row per tuned folder: budget, time, best cost and parameters, edges flagged."""
    from acship.config.load import read_toml

    head = ["folder", "controller", "trials (complete / pruned)", "ship-episodes run / budget", "tuning wall time (s)",
            "best cost (tuning ships)", "best parameters"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for f in sorted(TUNED.glob("*/tuning.json")):
        t = json.loads(f.read_text())
        space, _ = read_toml(ROOT / t["space"], "space")
        params = ", ".join(f"{k.replace('controller.params.', '').replace('controller.', '')} {v:.3g}"
                           + _at_edge(v, space["params"][k]) for k, v in t["best_params"].items())
        lines.append("| " + " | ".join([
            f.parent.name, t["controller"], f"{t['trials']} ({t.get('complete', '-')} / {t.get('pruned', '-')})",
            f"{t['ship_episodes']} / {t['budget_ship_episodes']}", f"{t['wall_s']:.0f}", _f(t["best_value"]),
            params]) + " |")
    return "\n".join(lines) + "\n"


def replace(doc: str, key: str, text: str) -> str:
    pat = re.compile(rf"(<!-- begin: {key} -->\n).*?(<!-- end: {key} -->)", re.S)
    if not pat.search(doc):
        raise SystemExit(f"the doc has no <!-- begin: {key} --> / <!-- end: {key} --> markers")
    tag = "<!-- generated by research/leaderboard/report.py -->\n"
    return pat.sub(lambda m: m.group(1) + tag + text + m.group(2), doc)


def main(argv: list[str]) -> int:
    results = Path(argv[0]) if argv else ROOT / "research/leaderboard/results"
    board = json.loads((results / "leaderboard.json").read_text())
    rel = "../" + str(results.resolve().relative_to(ROOT))
    result_md = (results / "leaderboard.md").read_text().split("\n", 2)[2]      # drop its "# Leaderboard" title
    result_md = re.sub(r"\]\(([\w.-]+/figure\.png)\)", lambda m: f"]({rel}/{m.group(1)})", result_md)
    result_md = result_md.replace("### ", "### Scenario ")
    doc = DOC.read_text()
    doc = replace(doc, "leaders", leaders_table(board, results))
    doc = replace(doc, "sensitivity", sensitivity_table(board, results))
    doc = replace(doc, "result", result_md.strip() + "\n")
    DOC.write_text(doc)
    TUNING_DOC.write_text(replace(TUNING_DOC.read_text(), "tuned", tuned_table()))
    print(f"report: wrote the leaders, sensitivity and result sections of {DOC} and the tuned table of {TUNING_DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
