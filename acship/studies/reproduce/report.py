"""The reproduction's numbers and words: metrics table, paired differences, report.md.

Everything here reads saved run folders (``trajectory.npz``, ``metrics.json``,
``config.toml``, written by :func:`acship.outputs.write_run`), so a report can
be rebuilt from a finished ``acship reproduce`` folder without re-running.

The comparison is paired (common random numbers): ship b of the TDC run and
ship b of the AC-TDC run see the same stochastic disturbance (D8), so the
per-ship difference d_b = m_b(AC-TDC) - m_b(TDC) removes the noise that both
share, and its 95% Student-t interval (D31) is the interval of the mean
difference.  Every sentence about the paper's claims is derived from the
sign and the interval of these differences, never written by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...analysis.tables import (  # noqa: F401  (re-exported: acship.studies.reproduce.report is the report's API)
    CONTROLLERS,
    CSV_FIELDS,
    DIFF,
    LABEL,
    MAIN_METRICS,
    METRICS,
    OTHER_METRICS,
    TABLE_NOTE,
    case_table,
    fmt,
    fmt_ci,
    markdown_table,
    metric_label,
    metrics_csv,
    metrics_markdown,
    paired_difference,
    read_metrics_csv,
    verdict,
)
from ...engine.metrics import AXES, summarize  # noqa: F401
from ...io.saved import RunData, load_config_toml, load_run  # noqa: F401  (re-exported)

# --------------------------------------------------------------------------
# Loading a run folder
# --------------------------------------------------------------------------

def tracking_error(run: RunData) -> np.ndarray:
    """e = eta_d - eta (eq. 5), yaw wrapped to [-pi, pi) (D15): (T+1, B, 3)."""
    return run.tracking_error()


# --------------------------------------------------------------------------
# The paper's claims, judged by the numbers
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Claim:
    """One claim of the paper, where it is made and the D31 metrics that test it."""

    case: str
    where: str        # the paper's section / figure
    text: str         # what the paper says, in our words
    metrics: tuple    # the D31 metrics that test it (lower = better)


CLAIMS = (
    Claim("case1", "Sect. 4.1, Fig. 6",
          "AC-TDC follows the circle path under the two-stage stochastic disturbance clearly better than TDC",
          ("rmse_x_after", "rmse_y_after", "rmse_psi_after")),
    Claim("case1", "Sect. 4.1, Fig. 7", "AC-TDC's control inputs are in an 'optimal effort status' compared "
          "with TDC's (read here: less control effort)", ("effort_all",)),
    Claim("case2", "Sect. 5.1, Fig. 12c", "with the mistuned Mbar, TDC cannot keep the yaw on its reference "
          "while AC-TDC can", ("rmse_psi_after", "max_abs_psi_after")),
    Claim("case2", "Sect. 5.1, Fig. 12", "AC-TDC follows surge, sway and yaw with much lower deviations than "
          "TDC under the deterministic plus stochastic disturbances", ("rmse_x_after", "rmse_y_after",
                                                                     "rmse_psi_after")),
    Claim("case2", "Sect. 5.1, Fig. 13", "AC-TDC's control inputs are the 'optimal control efforts' (read "
          "here: less control effort than TDC)", ("effort_all",)),
)


def claim_verdict(verdicts: list[str]) -> str:
    """Combine the per-metric verdicts of one claim (every metric: lower is better)."""
    lower, higher = verdicts.count("lower"), verdicts.count("higher")
    if not verdicts or all(v == "n/a" for v in verdicts):
        return "not testable (no finite pairs)"
    if lower == len(verdicts):
        return "supported"
    if higher and lower:
        return "mixed (AC-TDC lower on some metrics, higher on others)"
    if higher == len(verdicts):
        return "contradicted (AC-TDC is higher)"
    if higher:
        return "not supported (AC-TDC higher on some metrics, no metric lower)"
    if lower:
        return "partly supported (some metrics lower, the rest unresolved)"
    return "not supported (no difference resolved at the 95% level)"


def describe_difference(name: str, row: dict, t_after: float) -> str:
    """A sentence on the paired AC-TDC - TDC difference of metric ``name`` (resolved or not)."""
    d, base = row[DIFF], row["tdc"]
    v = verdict(d)
    rel = 100 * d["mean"] / base["mean"] if base["mean"] and math.isfinite(base["mean"]) else float("nan")
    rel_s = "" if not math.isfinite(rel) else f" ({rel:+.1f}% of TDC's mean)"
    words = {"lower": "AC-TDC is lower", "higher": "AC-TDC is higher",
             "unresolved": "the interval contains 0, so no difference is resolved",
             "n/a": "no interval (too few finite pairs)"}[v]
    share = "" if d["n"] == 0 else f"; AC-TDC lower on {d['n_better']} of {d['n']} ships"
    return (f"{metric_label(name, t_after)}: difference {fmt(d['mean'])}{rel_s}, 95% interval "
            f"[{fmt(d['ci_low'])}, {fmt(d['ci_high'])}]: {words}{share}")


def overview_lines(tables: dict, runs_by_case: dict) -> str:
    """Per case: how many main metrics are resolved lower / higher, and the largest relative change."""
    lines = []
    for case, table in tables.items():
        t_after = runs_by_case[case]["tdc"].cfg.metrics.t_after
        names = [m for m in MAIN_METRICS if m in table]
        vs = [verdict(table[m][DIFF]) for m in names]
        rel = {}
        for m in names:
            base = table[m]["tdc"]["mean"]
            if base and math.isfinite(base) and math.isfinite(table[m][DIFF]["mean"]):
                rel[m] = 100 * table[m][DIFF]["mean"] / base
        big = max(rel, key=lambda m: abs(rel[m])) if rel else None
        tail = (f"; the largest relative paired difference is {rel[big]:+.2f}% ({metric_label(big, t_after)})"
                if big else "")
        lines.append(f"- {case}: of {len(names)} main metrics, AC-TDC is resolved lower on {vs.count('lower')}, "
                     f"resolved higher on {vs.count('higher')}, unresolved on {vs.count('unresolved')}{tail}.")
    return "\n".join(lines) + "\n"


def claims_section(tables: dict, runs_by_case: dict) -> tuple[str, list[dict]]:
    """Markdown sentences and a machine-readable list, one per claim."""
    lines, records = [], []
    for c in CLAIMS:
        if c.case not in tables:
            continue
        table = tables[c.case]
        t_after = runs_by_case[c.case]["tdc"].cfg.metrics.t_after
        present = [m for m in c.metrics if m in table]
        vs = [verdict(table[m][DIFF]) for m in present]
        overall = claim_verdict(vs)
        lines.append(f"- **{c.case}, {c.where}**: the paper says {c.text}. Verdict: **{overall}**.")
        for m in present:
            lines.append(f"  - {describe_difference(m, table[m], t_after)}.")
        records.append({"case": c.case, "where": c.where, "claim": c.text, "verdict": overall,
                        "metrics": {m: verdict(table[m][DIFF]) for m in present}})
    return "\n".join(lines) + "\n", records


def weight_settling(run: RunData, window: float = 5.0) -> dict | None:
    """Mean |W(t_k) - W(t_{k-1})| over the recorded ships' output weights in the first and
    last ``window`` seconds, and max |W| over the run (Figs. 9, 10, 15, 16 in numbers)."""
    out = {}
    for key in ("W_a2_t", "W_c2_t"):
        if key not in run.arrays:
            return None
        w = np.asarray(run.arrays[key], dtype=np.float64)
        w = w.reshape(w.shape[0], -1)
        steps = w.shape[0]
        dur = run.cfg.sim.duration
        n = max(1, min(steps // 2, int(round(window / dur * steps))))
        dw = np.abs(np.diff(w, axis=0))
        with np.errstate(invalid="ignore"):
            first, last = float(np.nanmean(dw[:n])), float(np.nanmean(dw[-n:]))
        out[key] = {"first": first, "last": last, "ratio": last / first if first > 0 else float("nan"),
                    "max_abs": float(np.nanmax(np.abs(w))) if np.isfinite(w).any() else float("nan")}
    return out


def weights_sentences(runs_by_case: dict, window: float = 5.0) -> str:
    """The report's lines on whether the AC-TDC output weights settle (Figs. 9, 10, 15, 16)."""
    lines = []
    for case, runs in runs_by_case.items():
        s = weight_settling(runs["actdc"], window)
        if s is None:
            lines.append(f"- {case}: the AC-TDC run recorded no output weights (W_a2_t, W_c2_t); the "
                         "weight-convergence claims (Figs. 9, 10, 15, 16) are not tested.")
            continue
        a, c = s["W_a2_t"], s["W_c2_t"]

        def settle(x):
            if not math.isfinite(x["ratio"]):
                return "cannot be judged (no change in the first window)"
            if x["ratio"] < 0.1:
                return f"settles (last/first = {x['ratio']:.3g} < 0.1)"
            return f"does not settle (last/first = {x['ratio']:.3g} >= 0.1)"

        rec = ", ".join(str(i) for i in runs["actdc"].cfg.record.ships if i < runs["actdc"].cfg.batch)
        fig_a, fig_c = ("Fig. 9c", "Fig. 10b, c") if case == "case1" else ("Fig. 15c", "Fig. 16")
        lines.append(
            f"- {case} (recorded ships {rec}): actor output weights W_a2 stay within |w| <= "
            f"{fmt(a['max_abs'])} (bounded, as the paper's UUB claim has it, {fig_a}); their mean "
            f"step-to-step change is {fmt(a['first'])} in the first {window:g} s and {fmt(a['last'])} in the "
            f"last {window:g} s, so the actor {settle(a)}. Critic output weights W_c2 (max |w| = "
            f"{fmt(c['max_abs'])}): change {fmt(c['first'])} then {fmt(c['last'])}, so the critic {settle(c)}; "
            f"the paper claims exponential convergence ({fig_c})."
        )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------
# report.md
# --------------------------------------------------------------------------

def divergence_lines(runs_by_case: dict) -> str:
    """The report's lines naming the ships that diverged, per case and controller."""
    lines = []
    for case, runs in runs_by_case.items():
        for ctrl in CONTROLLERS:
            r = runs[ctrl]
            if r.diverged:
                ships = ", ".join(str(d["ship"]) for d in r.diverged[:10])
                lines.append(f"- {case} {LABEL[ctrl]}: {len(r.diverged)} of {r.cfg.batch} ships diverged "
                             f"(ships {ships}{', ...' if len(r.diverged) > 10 else ''}); they are left out of the "
                             "means and the pairs.")
    return "\n".join(lines) + "\n" if lines else "- No ship diverged in any run.\n"


def config_summary(run: RunData) -> str:
    """A one-line summary of a run's config (controller, gains, path, grid, disturbance)."""
    c = run.cfg
    d = c.disturbance
    parts = [f"controller `{c.controller.kind}`", f"Mbar {c.controller.mbar}", f"Kp {c.controller.kp}",
             f"Kd {c.controller.kd}", f"velocity `{c.controller.velocity}`",
             f"tde_recursion `{c.controller.tde_recursion}`", f"path `{c.path.kind}`",
             f"duration {c.sim.duration:g} s", f"dt {c.sim.dt:g} s", f"frame `{d.frame}`",
             f"stochastic windows {d.stochastic_windows} with Delta {d.stochastic_delta}",
             f"deterministic windows {d.deterministic_windows}", f"{c.batch} ships", f"seed {c.seed}"]
    if c.controller.kind == "actdc":
        ln = c.controller.learner
        parts += [f"learner rule `{ln.rule}`", f"critic_target `{ln.critic_target}`",
                  f"critic_step `{ln.critic_step}`", f"actor_step `{ln.actor_step}`",
                  f"actor_gradient `{ln.actor_gradient}`", f"gain `{ln.gain}`",
                  f"action_scale {ln.action_scale:g}", f"weight_renorm {ln.weight_renorm}",
                  f"implementation `{ln.implementation}`"]
    return "; ".join(parts)


#: what a --quick run says in place of every verdict: its numbers are not results
QUICK_VERDICT = "not judged: --quick is a smoke test of the code path, its numbers are not results"


def quick_claims() -> list[dict]:
    """The claims of a --quick run: each one named, none judged."""
    return [{"case": c.case, "where": c.where, "claim": c.text, "verdict": QUICK_VERDICT, "metrics": {}}
            for c in CLAIMS]


def build_report(out: str | Path, figures: dict, notes: dict, plan: dict, runs_by_case: dict | None = None,
                 summaries: dict | None = None) -> dict:
    """Write metrics.csv, metrics.md and report.md under ``out`` from its run folders.

    ``figures``: case -> [(caption, relative png path)]; ``notes``: case ->
    [str] (figures skipped and why); ``plan``: run facts (ships, seed,
    quick, overrides, presets, wall times) for the report's header;
    ``runs_by_case``: case -> {controller: RunData}, loaded from ``out`` when None;
    ``summaries``: case -> relative path of its paired-difference figure (the report opens with them).
    A --quick plan (``plan["quick"]``) gets no verdicts: its claims say :data:`QUICK_VERDICT`.
    """
    out = Path(out)
    from ...io.atomic import atomic_write_text

    if runs_by_case is None:
        runs_by_case = {case: {c: load_run(out / case / c) for c in CONTROLLERS} for case in plan["cases"]}
    tables = {case: case_table(runs) for case, runs in runs_by_case.items()}
    atomic_write_text(out / "metrics.csv", metrics_csv(tables))
    atomic_write_text(out / "metrics.md", metrics_markdown(tables, runs_by_case))
    if plan.get("quick"):
        claims_md, claims, weights_md = "", quick_claims(), ""
    else:
        claims_md, claims = claims_section(tables, runs_by_case)
        weights_md = weights_sentences(runs_by_case)
    text = report_markdown(plan, runs_by_case, tables, figures, notes, claims_md, weights_md, summaries)
    atomic_write_text(out / "report.md", text)
    return {"tables": tables, "claims": claims, "runs": runs_by_case, "claims_md": claims_md,
            "weights_md": weights_md}


def report_markdown(plan, runs_by_case, tables, figures, notes, claims_md, weights_md, summaries=None) -> str:
    """The whole reproduction report (report.md) as markdown."""
    n = plan["ships"]
    p = [f"# acship reproduce: TDC against AC-TDC ({n} ships per run, seed {plan['seed']})\n\n",
         "Reproduction of Esfahani and Szlapczynski (2021), Sect. 4-5, as this project reads the paper "
         "(docs/decisions.md, decisions D1-D31). Each ship is one Monte Carlo sample of the "
         "disturbance noise; TDC and AC-TDC are run with the same seed, so ship b sees the same noise "
         "under both (common random numbers) and the comparison is paired.\n\n",
         f"Command: `{plan['command']}`  \n",
         f"Wall time: {plan['wall_total_s']:.1f} s in all ("
         + ", ".join(f"{k} {v:.1f} s" for k, v in plan["wall_s"].items()) + f"); {plan['platform']}.\n\n"]
    quick = bool(plan.get("quick"))
    if quick:
        p.append(f"**Quick run** (`--quick`): a smoke test of the code path ({n} ships"
                 + (f", sim.duration = {plan['quick_duration']:g} s" if plan.get("quick_duration") else "")
                 + "). Its numbers are not results, and no claim of the paper is judged here: "
                 "`acship reproduce` without `--quick` runs the full study and states the verdicts.\n\n")
    if summaries:
        p.append("## Summary\n\n" + ("Paired differences AC-TDC minus TDC (ship by ship, same noise), as % of "
                                      "TDC's mean, with 95% intervals; left of the zero line AC-TDC is lower.\n\n"))
        for case, rel in summaries.items():
            p.append(f"![{case}: paired differences AC-TDC - TDC with 95% intervals]({rel})\n\n")
    if quick:
        p.append("Divergence:\n\n" + divergence_lines(runs_by_case) + "\n")
        return _report_tail(p, plan, runs_by_case, tables, figures, notes)
    p.append("## What the numbers say about the paper's claims\n\n")
    p.append("Rule: a claim that AC-TDC does better on a metric is supported when the 95% interval of the "
             "paired difference (AC-TDC minus TDC) lies below 0, contradicted when it lies above 0, and "
             "unresolved when it contains 0. The paper's words 'significantly' and 'much' are judged by "
             "this rule only; the relative size is given for the reader.\n\n")
    p.append(claims_md + "\nOverview:\n\n" + overview_lines(tables, runs_by_case) + "\n")
    p.append("Weights (descriptive; the rule: a weight set 'settles' when its mean step-to-step change in "
             "the last 5 s is under a tenth of that in the first 5 s):\n\n" + weights_md + "\n")
    p.append("Divergence:\n\n" + divergence_lines(runs_by_case) + "\n")
    return _report_tail(p, plan, runs_by_case, tables, figures, notes)


def _report_tail(p: list, plan, runs_by_case, tables, figures, notes) -> str:
    """The report after its verdicts: metrics, figures, configs."""
    p.append("## Metrics\n\n" + TABLE_NOTE + " Full table: `metrics.md`, `metrics.csv`.\n")
    for case, table in tables.items():
        t_after = runs_by_case[case]["tdc"].cfg.metrics.t_after
        p.append(f"\n### {case}\n\n{markdown_table(table, MAIN_METRICS, t_after)}")
    p.append("\n## Figures\n\n")
    p.append("Bands: 5-95% of the ships at each time (the x-y plot: of the cross-track offset); the "
             "representative ship is the median ship by position RMSE after t_after, averaged over both "
             "controllers. Shaded: the disturbance windows.\n")
    for case in runs_by_case:
        p.append(f"\n### {case}\n\n")
        for caption, rel in figures.get(case, []):
            p.append(f"**{caption}**\n\n![{caption}]({rel})\n\n")
        for note in notes.get(case, []):
            p.append(f"- Note: {note}\n")
    p.append("\n## Configs used\n\n")
    for case, runs in runs_by_case.items():
        for ctrl in CONTROLLERS:
            r = runs[ctrl]
            preset = plan["presets"][case][ctrl]
            ov = plan["overrides"][case][ctrl]
            p.append(f"- {case} {LABEL[ctrl]}: preset `{preset}`"
                     + (f", overrides `{' '.join(ov)}`" if ov else "")
                     + f"; resolved config `{case}/{ctrl}/config.toml`: {config_summary(r)}.\n")
    p.append("\nTensorBoard (every run, TDC and AC-TDC under the same tags): `tensorboard --logdir "
             f"{plan['out']}`.\n")
    return "".join(p)
