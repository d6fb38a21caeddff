"""Study 4: every paired table and figure of research/learning/README.md, from the run folders.

    python research/learning/analyse.py [--eval /tmp/learning/eval] [--b /tmp/learning/b] [--rl /tmp/learning/rl]
                                        [--readme research/learning/README.md]

Reads the held-out runs of evaluate.py (OUT/<condition>/<controller>/metrics.json: per-ship D31 metrics
of 32 ships, seed 1000, episode 10000), the grids' picks (results/a/grid_case*.csv, tune_tdc.py), the
training logs (`acship train` episodes.json and times.txt; `acship rl train` episodes.csv and times.txt)
and writes results/verdict.md (who beats the best TDC on both cases at no more effort, and the closest
contender), results/heldout.csv (every controller, condition, metric: mean and 95% interval, and the
paired difference against tdc-best and tdc-paper), results/tables.md (the Markdown tables of the
write-up), results/compute.csv and the figures results/fig_*.png.  Paired differences: per ship b,
d_b = controller_b - baseline_b, mean and 95% Student-t interval (acship.analysis.tables.paired_difference,
D31); ships that diverged in either run are left out of the pair.  The README's tables are the blocks
between its <!-- begin: KEY --> / <!-- end: KEY --> markers, rewritten here on every run (--readme '' skips).

    python research/learning/analyse.py --from-per-ship [--merge-eval /tmp/learning/eval --rl /tmp/learning/rl]

--from-per-ship computes every block from results/per_ship.csv alone; --merge-eval first replaces the
4c (PPO, SAC) runs of per_ship.csv by the held-out runs of that evaluate.py folder (the other parts'
rows stay, and the folder's baseline runs are checked against them), writes per_ship.csv back and
records the 4c runs' versions and CPU in results/environment_4c.json.  results/c_earlier.csv holds the
4c rows of an earlier run of the study (means and intervals only, no per-ship values); the "4c-earlier"
block sets each policy's paired differences against them.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from acship.analysis.tables import paired_difference  # noqa: E402
from acship.engine.metrics import summarize  # noqa: E402

HERE = Path(__file__).resolve().parent
RES = HERE / "results"
CONDS = ["case1", "case2", "case1-shifted", "case2-shifted"]
METRICS = [("rmse_pos_after", "pos. RMSE t>=5 s (m)"), ("rmse_psi_after", "psi RMSE t>=5 s (rad)"),
           ("effort_all", "effort h sum|U|^2 (N^2 s)"), ("tv_all", "TV of U (N)")]


def load(eval_root: Path) -> dict:
    runs = {}
    for m in sorted(eval_root.glob("*/*/metrics.json")):
        d = json.loads(m.read_text())
        ps = {k: np.array([np.nan if v is None else v for v in vals], float) for k, vals in d["per_ship"].items()}
        if "rmse_pos_after" not in ps:
            ps["rmse_pos_after"] = np.hypot(ps["rmse_x_after"], ps["rmse_y_after"])
            ps["rmse_pos_all"] = np.hypot(ps["rmse_x_all"], ps["rmse_y_all"])
        ps["_diverged"] = d["n_diverged"]
        ps["_wall"] = d["meta"].get("eval_wall_s", d.get("wall_time_s", float("nan")))
        runs[(m.parent.parent.name, m.parent.name)] = ps
    return runs


#: the per-ship metrics kept in results/per_ship.csv (every table is computed from these)
PER_SHIP = ("rmse_pos_after", "rmse_psi_after", "effort_all", "tv_all", "rmse_pos_all")


def write_per_ship(runs: dict, path: Path) -> Path:
    """results/per_ship.csv: one row per (condition, controller, ship, metric) of the held-out runs,
    the value as ``repr`` (full precision; empty for a diverged ship), and one row per run with
    ship = "" for its diverged count (``n_diverged``) and evaluation wall time (``eval_wall_s``)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["condition", "controller", "ship", "metric", "value"])
        for (cond, name), ps in sorted(runs.items()):
            w.writerow([cond, name, "", "n_diverged", ps["_diverged"]])
            w.writerow([cond, name, "", "eval_wall_s", repr(float(ps["_wall"]))])
            for met in PER_SHIP:
                for b, v in enumerate(ps[met]):
                    w.writerow([cond, name, b, met, "" if not np.isfinite(v) else repr(float(v))])
    return path


def load_per_ship(path: Path) -> dict:
    """The runs of :func:`load` back from results/per_ship.csv (what :func:`write_per_ship` wrote)."""
    acc: dict = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            run = acc.setdefault((r["condition"], r["controller"]), {})
            if r["ship"] == "":
                run["_diverged" if r["metric"] == "n_diverged" else "_wall"] = (
                    int(r["value"]) if r["metric"] == "n_diverged" else float(r["value"]))
            else:
                run.setdefault(r["metric"], {})[int(r["ship"])] = float(r["value"]) if r["value"] else np.nan
    return {k: {m: (v if m.startswith("_") else np.array([v[b] for b in sorted(v)])) for m, v in run.items()}
            for k, run in acc.items()}


def is_rl(name: str) -> bool:
    """A 4c policy's run name (<algo>_<paper|best|direct>_<case>_s<seed>)."""
    return name.split("_")[0] in ("ppo", "sac")


def merge_eval(runs: dict, eval_root: Path) -> dict:
    """``runs`` with its 4c runs replaced by the PPO/SAC held-out runs under ``eval_root``; every other
    run of ``eval_root`` (the TDC baselines) must equal the one in ``runs`` ship by ship, bit for bit (the
    same held-out ships and noise, D8, on the same code), else the merge is refused (SystemExit, status 2)."""
    new = load(eval_root)
    out = {k: v for k, v in runs.items() if not is_rl(k[1])}
    for key, ps in new.items():
        if is_rl(key[1]):
            out[key] = ps
            continue
        old = runs.get(key)
        if old is None:
            continue
        for met in PER_SHIP:
            a, b = np.asarray(ps[met]), np.asarray(old[met])
            if not np.array_equal(a, b, equal_nan=True):
                print(f"analyse.py: --merge-eval {eval_root}: {key[0]}/{key[1]} {met} differs from "
                      f"per_ship.csv (not the same baseline)", file=sys.stderr)
                raise SystemExit(2)
    return out


def write_environment(eval_root: Path, rl_root: Path | None, path: Path) -> Path:
    """results/environment_4c.json: the versions and CPU (acship._version.environment(), recorded in every
    run folder's [meta]) of the 4c training runs (``rl_root``/*/config.toml) and held-out runs
    (``eval_root``/*/<policy>/config.toml); one environment when they agree, the commits listed."""
    import tomllib

    envs = []
    folders = sorted(p for p in eval_root.glob("*/*") if is_rl(p.name) and (p / "config.toml").exists())
    if rl_root is not None:
        folders += sorted(p for p in rl_root.glob("*_*_*_s*") if (p / "model_final.zip").exists())
    for f in folders:
        env = tomllib.loads((f / "config.toml").read_text()).get("meta", {}).get("environment")
        if env:
            envs.append(env)
    commits = sorted({e.get("acship_commit", "") for e in envs})
    common = [dict(e, acship_commit="") for e in envs]
    same = all(c == common[0] for c in common)
    doc = {"environment": {**common[0], "acship_commit": commits[-1] if len(commits) == 1 else commits}
           if envs and same else sorted(common, key=json.dumps),
           "runs": {"training": sum(1 for f in folders if f.parent == rl_root),
                    "held_out": sum(1 for f in folders if f.parent != rl_root)},
           "torch_threads": 1,
           "commands": ["bash research/learning/c_train_rl.sh /tmp/learning/rl (through the one-core slot, "
                        "OMP/MKL threads 1, nice 5)",
                        "python research/learning/evaluate.py tdc rl --out /tmp/learning/eval --rl /tmp/learning/rl",
                        "python research/learning/analyse.py --from-per-ship --merge-eval /tmp/learning/eval "
                        "--rl /tmp/learning/rl"]}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def load_earlier(path: Path) -> dict:
    """The earlier run's 4c rows (results/c_earlier.csv: heldout.csv's columns), by (condition,
    controller, metric)."""
    if not path.is_file():
        return {}
    with open(path, newline="") as f:
        return {(r["condition"], r["controller"], r["metric"]): r for r in csv.DictReader(f)}


def earlier_md(runs: dict, earlier: dict) -> str:
    """The "4c-earlier" block: per policy, the paired difference to the best TDC (mean, % of the best
    TDC's mean, and whether its interval resolves it) on both nominal cases in the earlier run
    (results/c_earlier.csv) and in this one, and the rule's verdict in each; a policy without
    per-ship values here is marked "not rerun"."""
    names = sorted({k[1] for k in earlier} | {n for _, n in runs if is_rl(n)})
    if not names:
        return ""

    def cell(mean, lo, hi, base):
        v = "lower" if hi < 0 else "higher" if lo > 0 else "unresolved"
        return f"{rel({'mean': mean}, base)} {v}"

    head = ("| policy | case1: pos. - best TDC, earlier | case1: now | case2: pos. - best TDC, earlier | case2: now "
            "| case1: effort, earlier | case1: now | case2: effort, earlier | case2: now "
            "| beats the best TDC on both: earlier | now |")
    lines = ["<!-- generated by research/learning/analyse.py -->",
             "#### 4c: each policy against the best TDC, the earlier run (results/c_earlier.csv) and this one", "",
             head, "|" + "---|" * 11]
    for n in names:
        pos, eff, both_old, both_new = [], [], [], []
        for cond in ("case1", "case2"):
            base_e = summarize(runs[(cond, "tdc-best")]["rmse_pos_after"])["mean"]
            base_u = summarize(runs[(cond, "tdc-best")]["effort_all"])["mean"]
            for met, base, acc in (("rmse_pos_after", base_e, pos), ("effort_all", base_u, eff)):
                r = earlier.get((cond, n, met))
                acc.append("-" if r is None else cell(float(r["d_tdc-best_mean"]), float(r["d_tdc-best_ci_low"]),
                                                      float(r["d_tdc-best_ci_high"]), base))
                now = rel_cell(runs, n, cond, met)
                acc.append("not rerun" if now is None else cell(now[0]["mean"], now[0]["ci_low"], now[0]["ci_high"],
                                                                base))
            re_, ru = earlier.get((cond, n, "rmse_pos_after")), earlier.get((cond, n, "effort_all"))
            both_old.append(re_ is not None and float(re_["d_tdc-best_ci_high"]) < 0
                            and float(ru["d_tdc-best_ci_low"]) <= 0 and int(re_["diverged"]) == 0)
            both_new.append(beats(runs, n)[cond] == "yes")
        old = "-" if not any((c, n, "rmse_pos_after") in earlier for c in ("case1", "case2")) else \
            ("yes" if all(both_old) else "no")
        new = "not rerun" if (("case1", n) not in runs) else ("yes" if all(both_new) else "no")
        lines.append(f"| {n} | " + " | ".join(pos + eff) + f" | {old} | {new} |")
    return "\n".join(lines) + "\n"


def earlier_rows(runs: dict, earlier: dict, conds) -> list[str]:
    """Rows in :func:`compact`'s format (against the best, then the paper TDC) for the 4c policies of
    ``earlier`` (results/c_earlier.csv) that ``runs`` does not hold, the name marked "(earlier run, not
    rerun)": their means and intervals as that run printed them, no per-ship values behind them."""
    out = []
    names = sorted({k[1] for k in earlier if not any((c, k[1]) in runs for c in CONDS)})
    for cond in conds:
        for name in names:
            e, u = earlier.get((cond, name, "rmse_pos_after")), earlier.get((cond, name, "effort_all"))
            if e is None or u is None:
                continue
            f = {k: float(v) for k, v in e.items() if k not in ("condition", "controller", "metric", "source")}
            fu = {k: float(v) for k, v in u.items() if k not in ("condition", "controller", "metric", "source")}
            div = int(f["diverged"])
            line = (f"| {cond} | {name} (earlier run, not rerun) | {ci(f)} | {g(fu['mean'], 5)}"
                    f"{' (' + str(div) + '/32 diverged)' if div else ''} |")
            for base in ("tdc-best", "tdc-paper"):
                bm = summarize(runs[(cond, base)]["rmse_pos_after"])["mean"]
                bu = summarize(runs[(cond, base)]["effort_all"])["mean"]
                de = {k: f[f"d_{base}_{k}"] for k in ("mean", "ci_low", "ci_high")}
                du = {k: fu[f"d_{base}_{k}"] for k in ("mean", "ci_low", "ci_high")}
                line += f" {ci(de)} ({rel(de, bm)} {verdict(de)}) | {ci(du)} ({rel(du, bu)} {verdict(du)}) |"
            out.append(line)
    return out


def g(x, n=4):
    return "n/a" if not np.isfinite(x) else f"{x:.{n}g}"


def ci(s, n=4):
    return f"{g(s['mean'], n)} [{g(s['ci_low'], 3)}, {g(s['ci_high'], 3)}]"


def rel(d, base):
    if not (np.isfinite(d["mean"]) and base):
        return ""
    pct = 100 * d["mean"] / base
    return f"{pct:+.{2 if abs(pct) < 1 else 1 if abs(pct) < 10 else 0}f}%"


def verdict(d):
    if not (np.isfinite(d["ci_low"]) and np.isfinite(d["ci_high"])):
        return "n/a"
    return "lower" if d["ci_high"] < 0 else "higher" if d["ci_low"] > 0 else "unresolved"


def heldout_csv(runs, keep_others: bool = False):
    """results/heldout.csv from ``runs``; ``keep_others``: the file's rows of controllers that are
    and conditions not in ``runs`` stay (source = "earlier run, no per-ship values"); the 4c policies of
    results/c_earlier.csv that ``runs`` does not hold keep their earlier rows (source says so)."""
    rows = []
    for (cond, name), ps in sorted(runs.items()):
        for met, _ in METRICS:
            s = summarize(ps[met])
            row = {"condition": cond, "controller": name, "metric": met,
                   **{k: s[k] for k in ("mean", "ci_low", "ci_high", "n")},
                   "diverged": ps["_diverged"]}
            for base in ("tdc-best", "tdc-paper"):
                b = runs.get((cond, base))
                if b is not None and base != name:
                    d = paired_difference(ps[met], b[met])
                    row.update({f"d_{base}_mean": d["mean"], f"d_{base}_ci_low": d["ci_low"],
                                f"d_{base}_ci_high": d["ci_high"], f"d_{base}_n": d["n"]})
            row["source"] = "per_ship.csv"
            rows.append(row)
    old = []
    if keep_others and (RES / "heldout.csv").is_file():
        with open(RES / "heldout.csv", newline="") as f:
            old = [dict(r, source=r.get("source") or "earlier run, no per-ship values")
                   for r in csv.DictReader(f) if (r["condition"], r["controller"]) not in runs]
    have = {(r["condition"], r["controller"]) for r in old} | set(runs)
    old += [r for k, r in load_earlier(RES / "c_earlier.csv").items() if k[:2] not in have]   # 4c not rerun
    keys = sorted({k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k) if k in rows[0] else 99)
    rows = sorted(rows + old, key=lambda r: (r["condition"], r["controller"]))
    with open(RES / "heldout.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def beats(runs, name, base="tdc-best"):
    """Per nominal case: pos. RMSE resolved lower than base and effort not resolved higher."""
    out = {}
    for cond in ("case1", "case2"):
        a, b = runs.get((cond, name)), runs.get((cond, base))
        if a is None or b is None:
            out[cond] = "not run"
            continue
        de = paired_difference(a["rmse_pos_after"], b["rmse_pos_after"])
        du = paired_difference(a["effort_all"], b["effort_all"])
        out[cond] = "yes" if (de["ci_high"] < 0 and du["ci_low"] <= 0 and a["_diverged"] == 0) else "no"
    return out


def table(runs, conds, names, base, title):
    lines = [f"#### {title}", "",
             f"| condition | controller | pos. RMSE t>=5 s (m) | - {base} (paired) | | effort (N^2 s) "
             f"| - {base} (paired) "
             f"| | psi RMSE t>=5 s (rad) | TV of U (N) | diverged |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for cond in conds:
        b = runs.get((cond, base))
        for name in names:
            a = runs.get((cond, name))
            if a is None:
                continue
            s_e, s_u = summarize(a["rmse_pos_after"]), summarize(a["effort_all"])
            if name != base and b is None:
                continue  # no pair on this condition
            if name == base:
                de = du = None
            else:
                de = paired_difference(a["rmse_pos_after"], b["rmse_pos_after"])
                du = paired_difference(a["effort_all"], b["effort_all"])
            bm = summarize(b["rmse_pos_after"])["mean"] if b is not None else np.nan
            bu = summarize(b["effort_all"])["mean"] if b is not None else np.nan
            lines.append(
                f"| {cond} | {name} | {ci(s_e)} | {ci(de) if de else '(baseline)'} | {rel(de, bm) if de else ''} "
                f"{verdict(de) if de else ''} | {g(s_u['mean'], 5)} | {ci(du, 4) if du else '(baseline)'} | "
                f"{rel(du, bu) if du else ''} {verdict(du) if du else ''} "
                f"| {g(summarize(a['rmse_psi_after'])['mean'])} "
                f"| {g(summarize(a['tv_all'])['mean'], 5)} | {a['_diverged']}/32 |")
    return "\n".join(lines) + "\n"


def headline(runs, names):
    """One row per controller: paired differences to the best TDC on both nominal cases."""
    head = ["| controller | " + " | ".join(f"{c}: pos. RMSE - best TDC (m) | {c}: effort - best TDC (N^2 s)"
                                           for c in ("case1", "case2")) + " | beats best TDC on both |",
            "|---|---|---|---|---|---|"]
    for n in names:
        if n == "tdc-best":
            continue
        cells = []
        for cond in ("case1", "case2"):
            a, b = runs.get((cond, n)), runs.get((cond, "tdc-best"))
            if a is None or b is None:
                cells += ["not run", "not run"]
                continue
            bm = summarize(b["rmse_pos_after"])["mean"]
            bu = summarize(b["effort_all"])["mean"]
            de = paired_difference(a["rmse_pos_after"], b["rmse_pos_after"])
            du = paired_difference(a["effort_all"], b["effort_all"])
            cells += [f"{ci(de)} ({rel(de, bm)})", f"{ci(du)} ({rel(du, bu)})"]
        v = beats(runs, n)
        cells.append("yes" if v["case1"] == v["case2"] == "yes" else "no")
        head.append(f"| {n} | " + " | ".join(cells) + " |")
    b1, b2 = (summarize(runs[(c, "tdc-best")]["rmse_pos_after"]) if (c, "tdc-best") in runs else None
              for c in ("case1", "case2"))
    lines = ["<!-- generated by research/learning/analyse.py -->",
             f"Best TDC (the baseline): case1 {ci(b1)} m, case2 {ci(b2)} m position RMSE after 5 s "
             "(held-out seed 1000, 32 ships).", "", *head]
    return "\n".join(lines) + "\n"


def rel_cell(runs, name, cond, met="rmse_pos_after", base="tdc-best"):
    a, b = runs.get((cond, name)), runs.get((cond, base))
    if a is None or b is None:
        return None
    return paired_difference(a[met], b[met]), summarize(b[met])["mean"]


def verdict_md(runs, names):
    """The README's verdict table: every learner against the best TDC on both nominal cases, and the
    closest contender (the smallest worse-case relative position-RMSE difference) with its intervals."""
    lines = ["<!-- generated by research/learning/analyse.py -->",
             "| learner | case1: pos. RMSE - best TDC | case1: effort - best TDC | case2: pos. RMSE - best TDC "
             "| case2: effort - best TDC | beats the best TDC on both at no more effort |", "|---|---|---|---|---|---|"]
    scores = []
    for n in names:
        if n.startswith("tdc"):
            continue
        cells, worst = [], -np.inf
        for cond in ("case1", "case2"):
            e, u = rel_cell(runs, n, cond), rel_cell(runs, n, cond, "effort_all")
            if e is None:
                cells += ["not run", "not run"]
                worst = np.inf
                continue
            cells += [f"{ci(e[0])} ({rel(e[0], e[1])}, {verdict(e[0])})",
                      f"{ci(u[0])} ({rel(u[0], u[1])}, {verdict(u[0])})"]
            worst = max(worst, e[0]["mean"] / e[1])
        v = beats(runs, n)
        both = "yes" if v["case1"] == v["case2"] == "yes" else "no"
        lines.append(f"| {n} | " + " | ".join(cells) + f" | **{both}** |")
        scores.append((worst, n))
    winners = [n for _, n in scores if beats(runs, n)["case1"] == beats(runs, n)["case2"] == "yes"]

    def intervals(n):
        parts = []
        for cond in ("case1", "case2"):
            e, u = rel_cell(runs, n, cond), rel_cell(runs, n, cond, "effort_all")
            parts.append(f"{cond} position RMSE {ci(e[0])} m ({rel(e[0], e[1])}), effort {ci(u[0])} N^2 s "
                         f"({rel(u[0], u[1])})")
        return "; ".join(parts)

    lines += ["", f"Learners that beat the best TDC on both cases at no more effort: "
              f"{', '.join(winners) if winners else 'none'}."]
    for n in winners:
        lines.append(f"- **{n}**: {intervals(n)}.")
    finite = sorted(x for x in scores if np.isfinite(x[0]) and x[1] not in winners)
    if finite:
        lines.append(f"Closest contender that does not (smallest worse-case relative position-RMSE difference): "
                     f"**{finite[0][1]}**: {intervals(finite[0][1])}.")
    return "\n".join(lines) + "\n"


def seeds_md(runs, names):
    """Training-seed spread of the RL runs trained with more than one seed: each seed's paired difference
    (mean) against the best TDC, and min..max over the seeds."""
    groups = {}
    for n in names:
        if n.split("_")[0] in ("ppo", "sac") and "_s" in n:
            groups.setdefault(n.rsplit("_s", 1)[0], []).append(n)
    groups = {k: sorted(v) for k, v in groups.items() if len(v) > 1}
    if not groups:
        return ""
    lines = ["#### 4c: training-seed spread (paired difference to the best TDC, mean over 32 held-out ships; "
             "per seed, then min..max)", "",
             "| run | condition | pos. RMSE - best TDC per seed (m) | min..max (% of best TDC) | "
             "effort - best TDC per seed (N^2 s) | seeds beating the best TDC at no more effort |",
             "|---|---|---|---|---|---|"]
    for k, ns in sorted(groups.items()):
        for cond in CONDS:
            cells = [rel_cell(runs, n, cond) for n in ns]
            effs = [rel_cell(runs, n, cond, "effort_all") for n in ns]
            if any(c is None for c in cells):
                continue
            m = [c[0]["mean"] for c in cells]
            base = cells[0][1]
            wins = sum(1 for n in ns if beats(runs, n).get(cond) == "yes") if cond in ("case1", "case2") else "-"
            lines.append(f"| {k} | {cond} | " + ", ".join(f"{ns[i].rsplit('_', 1)[1]}: {g(x)}" for i, x in enumerate(m))
                         + f" | {100 * min(m) / base:+.1f}% .. {100 * max(m) / base:+.1f}% | "
                         + ", ".join(g(e[0]["mean"]) for e in effs) + f" | {wins} |")
    return "\n".join(lines) + "\n"


def fig_grid():
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for ax, case in zip(axs, (1, 2)):
        p = RES / "a" / f"grid_case{case}.csv"
        if not p.exists():
            continue
        rows = list(csv.DictReader(open(p)))
        fs = sorted({float(r["mbar_f"]) for r in rows})
        for i, f in enumerate(fs):   # diverged cells (NaN) are not drawn
            rr = [r for r in rows if float(r["mbar_f"]) == f and float(r["diverged_frac"]) == 0]
            if rr:
                ax.scatter([float(r["effort_all"]) for r in rr], [float(r["rmse_pos_after"]) for r in rr],
                           marker="v^os<>Dph"[i % 9], color=plt.cm.viridis(i / max(1, len(fs) - 1)), s=18, alpha=0.7,
                           label=f"Mbar = {f:g} x preset ({len(rr)} cells)")
        for key, c, lab in (("paper", "k", "paper TDC (2, 2, 1)"), ("chosen", "r", "best TDC (chosen)")):
            r = next(r for r in rows if r[key] == "1")
            ax.scatter(float(r["effort_all"]), float(r["rmse_pos_after"]), s=90, facecolors="none", edgecolors=c,
                       linewidths=2, label=lab)
        paper = next(r for r in rows if r["paper"] == "1")
        ax.axvline(float(paper["effort_all"]), color="k", ls=":", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("effort h sum |U|^2 (N^2 s), mean of 16 ships; no ship diverged")
        ax.set_ylabel("position RMSE t >= 5 s (m)")
        ax.set_title(f"case {case}: TDC grid Kp x Kd x Mbar (tuning seed 0)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RES / "fig_a_grid.png", dpi=80)
    plt.close(fig)


def fig_forest(runs, names):
    fig, axs = plt.subplots(1, 4, figsize=(14, 0.35 * len(names) + 1.6), sharey=True)
    lo, hi = -10.0, 10.0
    for ax, cond in zip(axs, CONDS):
        b = runs.get((cond, "tdc-best"))
        for i, name in enumerate(names):
            a = runs.get((cond, name))
            if a is None or b is None or name == "tdc-best":
                continue
            bm = summarize(b["rmse_pos_after"])["mean"]
            d = paired_difference(a["rmse_pos_after"], b["rmse_pos_after"])
            ax.errorbar([100 * d["mean"] / bm], [i], xerr=[[100 * (d["mean"] - d["ci_low"]) / bm],
                        [100 * (d["ci_high"] - d["mean"]) / bm]], fmt="o", color="C0" if d["ci_high"] < 0 else "C3")
            lo, hi = min(lo, 100 * d["ci_low"] / bm), max(hi, 100 * d["ci_high"] / bm)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xscale("symlog", linthresh=10)
        ax.set_title(cond, fontsize=9)
        ax.set_xlabel("pos. RMSE - best TDC (% of best TDC)")
    for ax in axs:
        ax.set_xlim(1.5 * lo, 1.5 * hi)
    axs[0].set_yticks(range(len(names)))
    axs[0].set_yticklabels(names, fontsize=7)
    fig.suptitle("held-out seed 1000, 32 ships: paired difference to the best TDC, 95% interval (blue: resolved lower)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(RES / "fig_heldout_vs_best.png", dpi=80)
    plt.close(fig)


def fig_training(b_root: Path, rl_root: Path):
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.6))
    for p in sorted(b_root.glob("case*_*_*/episodes.json")):
        h = json.loads(p.read_text())
        axs[0].plot([e["episode"] for e in h], [np.hypot(e["rmse_x_all"], e["rmse_y_all"]) for e in h], "o-", ms=3,
                    label=p.parent.name)
    axs[0].set_xlabel("training episode (30 s, 32 ships, seed 0)")
    axs[0].set_ylabel("position RMSE, whole run (m)")
    axs[0].set_title("4b: AC-TDC under acship train")
    axs[0].legend(fontsize=7)
    for p in sorted(rl_root.glob("*_*_*_s0/episodes.csv")):
        rows = list(csv.DictReader(open(p)))
        if not rows:
            continue
        t = np.array([float(r["timesteps"]) for r in rows])
        y = np.array([float(r["rmse_pos"]) for r in rows])
        axs[1].plot(t, y, ".", ms=3, label=p.parent.name)
    axs[1].set_yscale("log")
    axs[1].set_xlabel("environment steps (all ships)")
    axs[1].set_ylabel("episode position RMSE (m)")
    axs[1].set_title("4c: RL training episodes (seed 0)")
    axs[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(RES / "fig_training.png", dpi=80)
    plt.close(fig)


def compute_csv(b_root, rl_root, eval_root):
    rows = []
    for case in (1, 2):
        p = eval_root.parent / f"a_case{case}" / "results.csv"
        if p.exists():
            walls = {r["cell"]: float(r["wall_time"]) for r in csv.DictReader(open(p)) if r["wall_time"]}
            rows.append(("acship sweep", f"a_tdc_grid_case{case}: {len(walls)} cells x 16 ships, "
                                         f"{sum(walls.values()):.0f} s (sum of the cells' wall times)"))
    for root, kind in ((b_root, "acship train"), (rl_root, "acship rl train")):
        t = root / "times.txt"
        if t.exists():
            for line in t.read_text().splitlines():
                rows.append((kind, line))
    t = eval_root / "times.csv"
    if t.exists():
        tot = sum(float(x.split(",")[2]) for x in t.read_text().splitlines() if x)
        rows.append(("evaluate.py", f"{len(t.read_text().splitlines())} held-out runs of 32 ships x 1500 steps, "
                                    f"{tot:.0f} s simulate time in all"))
    with open(RES / "compute.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["command", "run and wall time"])
        w.writerows(rows)


def rl_compute_rows(rl_root: Path, eval_root: Path, b_root: Path | None = None) -> None:
    """results/compute.csv with its `acship rl train` rows replaced by ``rl_root``/times.txt (and its
    `acship train` rows by ``b_root``/times.txt when given) and an evaluate.py row for the 4c held-out
    runs of ``eval_root``/times.csv; the other rows stay, an earlier 4c run's not retrained here
    marked "(earlier run)"."""
    path = RES / "compute.csv"
    keep = [r for r in csv.reader(open(path, newline=""))][1:] if path.exists() else []
    b_times = b_root / "times.txt" if b_root is not None else None
    drop = {"acship rl train"} | ({"acship train"} if b_times is not None and b_times.exists() else set())
    rerun = {line.split()[0] for line in (rl_root / "times.txt").read_text().splitlines() if line} \
        if (rl_root / "times.txt").exists() else set()
    earlier = [(r[0], r[1] if r[1].endswith("(earlier run)") else r[1] + " (earlier run)") for r in keep
               if r[0] == "acship rl train" and r[1].split()[0] not in rerun]   # 4c runs not retrained
    keep = [r for r in keep if r[0] not in drop and not r[1].startswith("4c:")]
    rows = []
    for root, kind in ((b_root, "acship train"), (rl_root, "acship rl train")):
        t = root / "times.txt" if root is not None else None
        if t is not None and t.exists():
            rows += [(kind, line) for line in t.read_text().splitlines() if line]
    t = eval_root / "times.csv"
    if t.exists():
        walls = [float(x.split(",")[2]) for x in t.read_text().splitlines() if x and is_rl(x.split(",")[1])]
        rows.append(("evaluate.py", f"4c: {len(walls)} held-out policy runs of 32 ships x 1500 steps, "
                                    f"{sum(walls):.0f} s simulate time in all"))
    ev = [r for r in keep if r[0] == "evaluate.py"]
    rest = [r for r in keep if r[0] != "evaluate.py"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["command", "run and wall time"])
        w.writerows(rest + rows + earlier + ev)


def compact(runs, rows, bases, title):
    """One line per (condition, controller): pos. RMSE and effort, and the paired difference of each
    against every base in ``bases`` (a base may be a callable of the controller's name)."""
    head = ["| condition | controller | pos. RMSE t>=5 s (m) | effort (N^2 s) |"]
    sep = "|---|---|---|---|"
    for label, _ in bases:
        head[0] += f" pos. RMSE - {label} (m) | effort - {label} (N^2 s) |"
        sep += "---|---|"
    lines = [f"#### {title}", "", head[0], sep]
    for cond, name in rows:
        a = runs.get((cond, name))
        if a is None:
            continue
        line = (f"| {cond} | {name} | {ci(summarize(a['rmse_pos_after']))} | {g(summarize(a['effort_all'])['mean'], 5)}"
                f"{' (' + str(a['_diverged']) + '/32 diverged)' if a['_diverged'] else ''} |")
        for _, base in bases:
            bname = base(name) if callable(base) else base
            e, u = rel_cell(runs, name, cond, base=bname), rel_cell(runs, name, cond, "effort_all", base=bname)
            if e is None or bname == name:
                line += " - | - |"
            else:
                line += (f" {ci(e[0])} ({rel(e[0], e[1])} {verdict(e[0])}) |"
                         f" {ci(u[0])} ({rel(u[0], u[1])} {verdict(u[0])}) |")
        lines.append(line)
    return "\n".join(lines) + "\n"


def splice(readme: Path, blocks: dict) -> None:
    """Replace each <!-- begin: KEY --> ... <!-- end: KEY --> block of the README with its generated text."""
    text = readme.read_text()
    for key, body in blocks.items():
        b, e = f"<!-- begin: {key} -->", f"<!-- end: {key} -->"
        if b in text and e in text:
            i, j = text.index(b) + len(b), text.index(e)
            text = text[:i] + "\n" + body.rstrip("\n") + "\n" + text[j:]
    readme.write_text(text)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--eval", default="/tmp/learning/eval")
    ap.add_argument("--b", default="/tmp/learning/b")
    ap.add_argument("--rl", default="/tmp/learning/rl")
    ap.add_argument("--readme", default=str(HERE / "README.md"),
                    help="splice the generated blocks into this file's <!-- begin: KEY --> markers ('' = none)")
    ap.add_argument("--per-ship", default=str(RES / "per_ship.csv"),
                    help="the held-out per-ship values: written from --eval's run folders, or, with "
                         "--from-per-ship, the only input (no run folders needed)")
    ap.add_argument("--from-per-ship", action="store_true",
                    help="compute every table from --per-ship instead of the run folders")
    ap.add_argument("--merge-eval", default="",
                    help="with --from-per-ship: replace the 4c runs of --per-ship by this evaluate.py folder's "
                         "PPO/SAC runs, write --per-ship back and record their versions (environment_4c.json)")
    a = ap.parse_args()
    RES.mkdir(exist_ok=True)
    if a.merge_eval and not a.from_per_ship:
        ap.error("--merge-eval needs --from-per-ship")
    if a.from_per_ship:
        runs = load_per_ship(Path(a.per_ship))
        if a.merge_eval:
            runs = merge_eval(runs, Path(a.merge_eval))
            write_per_ship(runs, Path(a.per_ship))
            write_environment(Path(a.merge_eval), Path(a.rl) if Path(a.rl).is_dir() else None,
                              RES / "environment_4c.json")
    else:
        runs = load(Path(a.eval))
        write_per_ship(runs, Path(a.per_ship))
    names = sorted({n for _, n in runs}, key=lambda n: (not n.startswith("tdc"), n))
    # without the 4c policies' held-out runs (4c not rerun), what depends on them is left as it is:
    # the 4c, seed, verdict and headline blocks, tables.md, the forest and training figures and
    # compute.csv; heldout.csv keeps its rows of the controllers not rerun, marked so
    partial = not (any(n.split("_")[0] in ("ppo", "sac") for n in names) and any("tracking" in n for n in names))
    heldout_csv(runs, keep_others=partial)
    fig_grid()
    if not partial:
        fig_forest(runs, names)
    if not (partial or a.from_per_ship):   # the training logs live in the run folders
        fig_training(Path(a.b), Path(a.rl))
        compute_csv(Path(a.b), Path(a.rl), Path(a.eval))
    elif a.merge_eval and Path(a.rl).is_dir():   # the 4c training logs are here; 4b's where --b has them
        rl_compute_rows(Path(a.rl), Path(a.merge_eval), Path(a.b) if Path(a.b).is_dir() else None)
        if Path(a.b).is_dir():
            fig_training(Path(a.b), Path(a.rl))
    blocks = {}
    blocks["4a"] = table(runs, CONDS, ["tdc-paper", "tdc-best"], "tdc-paper", "4a: best TDC against the paper's TDC")
    b_names = [n for n in names if n.startswith("actdc") and "tracking" not in n]
    b_rows = [(c, n) for c in CONDS for n in b_names]
    blocks["4b"] = compact(runs, b_rows, [("fresh", lambda n: n.rsplit("-", 1)[0].replace("-trained", "") + "-fresh"),
                                          ("best TDC", "tdc-best"), ("paper TDC", "tdc-paper")],
                           "4b: AC-TDC trained (20 episodes) frozen / still learning, and fresh (one online episode), "
                           "against the same config fresh, the best TDC and the paper TDC")
    d_rows = [(c, n) for c in CONDS for n in ("actdc-applied-mbar-fresh", "actdc-applied-mbar-tracking-fresh")]
    blocks["4d"] = compact(runs, d_rows, [("paper critic (hdp)", "actdc-applied-mbar-fresh"),
                                          ("best TDC", "tdc-best")],
                           "4d: the HDP critic on the tracking cost only against the paper's critic (same config, "
                           "one online episode) and the best TDC")
    rl_names = [n for n in names if n.split("_")[0] in ("ppo", "sac")]
    blocks["4c"] = compact(runs, [(c, n) for c in CONDS[:2] for n in rl_names],
                           [("best TDC", "tdc-best"), ("paper TDC", "tdc-paper")],
                           "4c: PPO and SAC on the nominal cases against the best and the paper TDC")
    blocks["4c-shifted"] = compact(runs, [(c, n) for c in CONDS[2:] for n in rl_names],
                                   [("best TDC", "tdc-best"), ("paper TDC", "tdc-paper")],
                                   "4c: PPO and SAC on the shifted cases against the best and the paper TDC")
    earlier = load_earlier(RES / "c_earlier.csv")
    if rl_names:   # the 4c policies not retrained here keep the earlier run's rows, marked so
        blocks["4c"] += "\n".join(earlier_rows(runs, earlier, CONDS[:2])) + "\n"
        blocks["4c-shifted"] += "\n".join(earlier_rows(runs, earlier, CONDS[2:])) + "\n"
    blocks["4c-seeds"] = seeds_md(runs, rl_names) or "(one training seed per run)\n"
    blocks["4c-earlier"] = earlier_md(runs, earlier)
    blocks["headline"] = headline(runs, names)
    blocks["verdict"] = verdict_md(runs, names)
    md = ["<!-- generated by research/learning/analyse.py; do not edit by hand -->", ""]
    md.append(blocks["4a"])
    md.append(table(runs, CONDS, ["tdc-best", "tdc-paper", *[n for n in names if n.startswith("actdc")]], "tdc-best",
                    "4b, 4d: AC-TDC (trained, fresh) and the 4d variant against the best TDC"))
    md += [blocks["4b"], blocks["4d"]]
    md.append(table(runs, CONDS, ["tdc-best", "tdc-paper", *rl_names], "tdc-best",
                    "4c: PPO and SAC against the best TDC (with yaw RMSE and TV of U)"))
    md += [blocks["4c"], blocks["4c-shifted"], blocks["4c-seeds"], blocks["4c-earlier"]]
    md += ["#### Who beats the best TDC on both cases at no more effort", "",
           "yes = position RMSE after 5 s resolved lower (95% interval of the paired difference below 0) and effort "
           "not resolved higher (the interval's lower end <= 0), no ship diverged; held-out seed 1000, 32 ships.", "",
           blocks["verdict"]]
    d_expected = {(f"case{c}", n) for c in (1, 2) for n in ("actdc-applied-mbar-fresh",
                                                          "actdc-applied-mbar-tracking-fresh")}
    if not d_expected <= set(runs):   # 4d not (wholly) rerun: its block stays as it is
        blocks.pop("4d")
    b_expected = {(f"case{c}{sh}", f"actdc-{t}-{gn}-{kind}") for c in (1, 2) for sh in ("", "-shifted")
                  for t in ("own", "applied") for gn in ("inverse", "mbar")
                  for kind in ("trained-frozen", "trained-learning", "fresh")}
    if not b_expected <= set(runs):   # 4b not wholly re-evaluated: its block stays as it is
        blocks.pop("4b")
        partial = True
    if partial:
        for k in ("4c", "4c-shifted", "4c-seeds", "4c-earlier", "headline", "verdict"):
            blocks.pop(k, None)
        print("analyse.py: not every part's held-out runs are here: the blocks of the missing parts, the 4c, "
              "seed, verdict and headline blocks, tables.md and verdict.md are left as they are", file=sys.stderr)
    else:
        (RES / "tables.md").write_text("\n".join(md) + "\n")
        (RES / "headline.md").write_text(blocks["headline"])
        (RES / "verdict.md").write_text(blocks["verdict"])
    if a.readme:
        splice(Path(a.readme), blocks)
    print(blocks.get("verdict", ""))


if __name__ == "__main__":
    main()
