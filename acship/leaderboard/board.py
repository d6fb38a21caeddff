"""Score every entry on every scenario on held-out ships, paired, and write the tables.

Each (scenario, entry) is one batched episode of ``ships`` ships on seed :data:`EVAL_SEED` through
the public API (a trained learner: :func:`acship.training.episodes.run_episode`).  Every random
stream is drawn per (seed, stream, episode, ship) (D8,
:mod:`acship.seeding`), so ship b meets the same disturbance and sensor noise under every
controller: common random numbers, and each comparison is paired per ship
(:func:`acship.analysis.tables.paired_difference`).

Per ship (D31, t_after = metrics.t_after): position RMSE sqrt(rmse_x^2 + rmse_y^2) and yaw RMSE
after the transient, the maximum position error max_k ||(e_x, e_y)_k|| after it, effort
h sum ||U||^2 and input total variation sum ||U_k - U_(k-1)|| over the run, time in saturation
(the run's ``saturated`` array where an actuator model records one, else 0 s: ideal actuation),
and the solve time per control step (the batched run's wall time / steps, one value per run).
The cost is the default tuning cost (:data:`acship.tuning.DEFAULT_COST`: position RMSE after
t_a + 1e-6 effort + 1e-4 total variation), the quantity every entry was tuned for.  The rank of an
entry is 1 + the number of entries whose paired cost difference to it is resolved lower (95 %
interval excluding 0): unresolved differences share a rank.  Beside it, the same resolved-only rank in
position RMSE alone, with the input total variation in its own column, so that an entry that buys
accuracy with input chatter shows as first in RMSE and not in cost.

An entry with starting weights (a learner trained by ``acship train``) runs from that checkpoint,
learning online through the episode, on the same seed and episode as every other entry.
"""

from __future__ import annotations

import csv
import io
import math
import time

import numpy as np

from ..analysis.tables import paired_difference, summarize, verdict
from .spec import EVAL_SEED

#: (column, label, unit) of the table, in order; the first is the ranking metric
METRICS = (
    ("cost", "cost", "-"),
    ("rmse_pos_after", "position RMSE after t_a", "m"),
    ("rmse_psi_after", "yaw RMSE after t_a", "rad"),
    ("max_pos_after", "max position error after t_a", "m"),
    ("effort_all", "effort h sum U^2", "-"),
    ("tv_all", "input total variation", "-"),
    ("saturation_s", "time in saturation", "s"),
    ("solve_ms", "solve time per step", "ms"),
)
RANK_METRIC = METRICS[0][0]
#: the second paired difference shown: to the same best entry, in position RMSE
POS_METRIC = "rmse_pos_after"


def build_config(scenario, entry, ships: int, seed: int = EVAL_SEED):
    """The run config of an entry on a scenario: base, scenario overrides, entry kind and overrides,
    then its tuned overrides, its per-case overrides for the scenario's case and its per-scenario
    overrides for the scenario; returns (cfg, status),
    status 'tuned', 'trained' or 'untuned' (:meth:`acship.leaderboard.spec.Entry.status`)."""
    from ..config import load_config
    from ..rl import policy as _policy  # noqa: F401  (registers controller.kind = "policy": an RL residual)

    case = scenario.tuned_on
    tuned_set, _ = entry.tuned_overrides(case)
    over = [*scenario.set, f'controller.kind="{entry.kind}"', *entry.set, *tuned_set,
            *entry.case_set.get(case, []), *entry.scenario_set.get(scenario.name, []), "record.trajectories=false"]
    cfg = load_config(scenario.base, over, plugins=entry.plugins or None, batch=ships, seed=seed)
    cfg.name = f"{scenario.name}-{entry.name}"
    entry.start_weights(case)          # a missing checkpoint is refused before anything runs
    return cfg, entry.status(case)


def run_entry(scenario, entry, cfg):
    """One batched episode of ``cfg`` (seed EVAL_SEED, episode 0, as every other entry): through the public
    API, or, for an entry with starting weights, a learning controller built from that checkpoint and run
    learning online (the paper's setting) by :func:`acship.training.episodes.run_episode`."""
    from ..engine.runner import simulate

    ck = entry.start_weights(scenario.tuned_on)
    if ck is None:
        return simulate(cfg)
    from ..config.load import validate_config
    from ..training import episodes as ep

    cfg = validate_config(cfg)
    ep.require_learning_controller(cfg, f"entry {entry.name!r}: weights")
    controller = ep.controller_from_checkpoint(cfg, ep.load_checkpoint(ck), frozen=False)
    return ep.run_episode(cfg, controller, episode=0, learning=True)


def per_ship(result) -> dict:
    """The table's per-ship (B,) values of one run (NaN for a diverged ship)."""
    m = result.per_ship
    out = {"rmse_pos_after": np.hypot(m["rmse_x_after"], m["rmse_y_after"]),
           "rmse_psi_after": np.asarray(m["rmse_psi_after"], dtype=np.float64),
           "effort_all": np.asarray(m["effort_all"], dtype=np.float64),
           "tv_all": np.asarray(m["tv_all"], dtype=np.float64)}
    cfg = result.config
    a = result.arrays
    B = cfg.batch
    t = np.asarray(a["t"]) if "t" in a else None
    if t is not None and "eta" in a and "eta_d" in a:
        e = np.asarray(a["eta_d"])[..., :2] - np.asarray(a["eta"])[..., :2]
        after = t >= cfg.metrics.t_after - 1e-9 * cfg.sim.dt
        with np.errstate(invalid="ignore"):
            out["max_pos_after"] = np.nanmax(np.hypot(e[after, :, 0], e[after, :, 1]), axis=0)
    else:
        out["max_pos_after"] = np.full(B, np.nan)
    if "saturated" in a:
        sat = np.asarray(a["saturated"]).reshape(a["saturated"].shape[0], B, -1).any(-1)
        out["saturation_s"] = sat.sum(0) * cfg.sim.dt
    else:
        out["saturation_s"] = np.zeros(B)
    steps = max(int(round(cfg.sim.duration / cfg.sim.dt)), 1)
    out["solve_ms"] = np.full(B, 1e3 * result.wall_time / steps)
    from ..tuning.objective import cost_of, per_ship_metrics
    from ..tuning.space import DEFAULT_COST

    out["cost"] = cost_of(per_ship_metrics(result), DEFAULT_COST)
    bad = np.isnan(out["rmse_pos_after"])
    for k in ("max_pos_after", "saturation_s"):
        out[k] = np.where(bad, np.nan, out[k])
    return out


def score_entry(scenario, entry, ships: int, progress=None) -> dict:
    """One entry on one scenario: {"values": {metric: (B,)}, "tuned", "status", "tuned_on", "diverged",
    "wall_s", "kind"}, what :func:`rank` takes."""
    cfg, status = build_config(scenario, entry, ships)
    t0 = time.perf_counter()
    res = run_entry(scenario, entry, cfg)
    run = {"values": per_ship(res), "tuned": status == "tuned", "status": status,
           "tuned_on": entry.tuned_elsewhere(scenario.tuned_on),
           "diverged": len(res.diverged), "wall_s": time.perf_counter() - t0, "kind": entry.kind}
    if progress:
        progress(f"{scenario.name}: {entry.name} ({run['wall_s']:.1f} s)")
    return run


def score(scenario, entries, ships: int, progress=None) -> dict:
    """Run every entry on one scenario; returns {"rows": [...], "per_ship": {entry: {metric: (B,)}}}."""
    return rank({entry.name: score_entry(scenario, entry, ships, progress) for entry in entries})


def rank(runs: dict) -> dict:
    """Summaries, the paired difference to the best (lowest mean of the rank metric) and the
    resolved-only rank of each entry in ``runs`` ({name: {"values": {metric: (B,)}, ...}})."""
    names = list(runs)
    means = {n: summarize(runs[n]["values"][RANK_METRIC])["mean"] for n in names}
    finite = [n for n in names if math.isfinite(means[n])]
    best = min(finite, key=lambda n: means[n]) if finite else None
    rows = []
    for n in names:
        v = runs[n]["values"]
        better = {RANK_METRIC: 0, POS_METRIC: 0}
        for o in names:
            if o == n:
                continue
            for m in better:
                if verdict(paired_difference(v[m], runs[o]["values"][m])) == "higher":   # n - o resolved > 0
                    better[m] += 1
        diff = (paired_difference(v[RANK_METRIC], runs[best]["values"][RANK_METRIC])
                if best is not None and n != best else None)
        diff_pos = (paired_difference(v[POS_METRIC], runs[best]["values"][POS_METRIC])
                    if best is not None and n != best else None)
        status = runs[n].get("status", "tuned" if runs[n]["tuned"] else "untuned")
        rows.append({"name": n, "kind": runs[n]["kind"], "tuned": runs[n]["tuned"], "status": status,
                     "tuned_on": runs[n].get("tuned_on", ""),
                     "diverged": runs[n]["diverged"], "rank": 1 + better[RANK_METRIC],
                     "rank_pos": 1 + better[POS_METRIC],
                     "summary": {m: summarize(v[m]) for m, _, _ in METRICS},
                     "diff_to_best": diff, "diff_pos_to_best": diff_pos, "wall_s": runs[n].get("wall_s", float("nan"))})
    rows.sort(key=lambda r: (r["rank"], r["summary"][RANK_METRIC]["mean"]
                             if math.isfinite(r["summary"][RANK_METRIC]["mean"]) else math.inf))
    return {"rows": rows, "best": best, "per_ship": {n: runs[n]["values"] for n in names}}


def _f(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.4g}"


def _ci(s: dict) -> str:
    if s["n"] == 0:
        return "n/a"
    if not math.isfinite(s["ci_low"]) or s["ci_low"] == s["ci_high"]:
        return _f(s["mean"])
    return f"{_f(s['mean'])} [{_f(s['ci_low'])}, {_f(s['ci_high'])}]"


def cost_text(weights: dict | None = None) -> str:
    """The cost as a formula, from its weights (default: :data:`acship.tuning.space.DEFAULT_COST`)."""
    from ..tuning.space import DEFAULT_COST

    names = {"rmse_pos_after": "position RMSE after t_a", "effort_all": "effort", "tv_all": "total variation"}
    parts = [(f"{w:g} " if w != 1 else "") + names.get(m, m) for m, w in (weights or DEFAULT_COST).items()]
    return " + ".join(parts)


#: how an entry's status shows after its name
STATUS_LABEL = {"tuned": "", "trained": " (trained)", "untuned": " (untuned)"}


def markdown(scenario, board: dict, ships: int, not_run=()) -> str:
    """The scenario's table: one row an entry, each metric mean [95 % interval], the paired
    difference to the best on the rank metric, the resolved-only ranks in cost and in position RMSE;
    then one "not run" row for each name in ``not_run`` (entries that do not run on the scenario,
    outside the rank)."""
    head = ["rank", "controller", *(f"{lab} ({u})" for _, lab, u in METRICS),
            "diff. to best: cost", "diff. to best: position RMSE (m)", "rank in position RMSE", "diverged"]
    lines = [f"### {scenario.name}", "", scenario.description, "",
             f"{ships} held-out ships, seed {EVAL_SEED}; mean [95 % interval]; t_a = metrics.t_after; cost = "
             f"{cost_text()} (the tuning cost, docs/TUNING.md); "
             "rank = 1 + the entries resolved lower in cost (rank in position RMSE: the same in position RMSE "
             "alone); diff. = entry - best, paired per ship.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in board["rows"]:
        dtxt = ["(best)" if d is None else f"{_ci(d)} {verdict(d)}"
                for d in (r["diff_to_best"], r["diff_pos_to_best"])]
        status = r.get("status", "tuned" if r["tuned"] else "untuned")
        name = r["name"] + STATUS_LABEL[status] + (f" (gains tuned for {r['tuned_on']})" if r.get("tuned_on") else "")
        cells = [str(r["rank"]), name, *(_ci(r["summary"][m]) for m, _, _ in METRICS), *dtxt,
                 str(r["rank_pos"]), f"{r['diverged']}/{ships}"]
        lines.append("| " + " | ".join(cells) + " |")
    for name in not_run:
        lines.append("| " + " | ".join(["-", f"{name} (not run)", *(["not run"] * (len(head) - 2))]) + " |")
    return "\n".join(lines) + "\n"


def per_ship_csv(board: dict) -> str:
    """CSV of every entry's per-ship values: controller, ship, metric columns."""
    buf = io.StringIO()
    w = csv.writer(buf)
    cols = [m for m, _, _ in METRICS]
    w.writerow(["controller", "ship", *cols])
    for name, vals in board["per_ship"].items():
        for b in range(len(vals[RANK_METRIC])):
            w.writerow([name, b, *(f"{float(vals[c][b]):.9g}" for c in cols)])
    return buf.getvalue()


def figure(scenario, board: dict, path) -> None:
    """One figure per scenario: cost and position RMSE after t_a (mean and 95 % interval), by rank."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = board["rows"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 0.5 * len(rows) + 1.6))
    for ax, (m, lab, unit) in zip(axes, (METRICS[0], METRICS[1])):
        y = np.arange(len(rows))[::-1]
        mean = [r["summary"][m]["mean"] for r in rows]
        lo = [r["summary"][m]["mean"] - r["summary"][m]["ci_low"] for r in rows]
        hi = [r["summary"][m]["ci_high"] - r["summary"][m]["mean"] for r in rows]
        ax.barh(y, mean, xerr=[lo, hi], color="C0", alpha=0.7, capsize=3)
        ax.set_yticks(y, [f"{r['rank']}. {r['name']}" for r in rows])
        ax.set_xlabel(f"{lab} ({unit})")
    axes[1].set_yticklabels([])
    fig.suptitle(f"{scenario.name}: mean and 95 % interval over held-out ships")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
