"""The README's Results section (docs/RESULTS.md) from a finished reproduction folder."""

from __future__ import annotations

import json
from pathlib import Path

from ...engine.metrics import AXES
from ...io.saved import load_run
from .plots import FIGURES
from .report import (
    CONTROLLERS,
    TABLE_NOTE,
    case_table,
    claims_section,
    divergence_lines,
    markdown_table,
    overview_lines,
    weights_sentences,
)

# --------------------------------------------------------------------------
# The README's Results section (docs/RESULTS.md)
# --------------------------------------------------------------------------

README_METRICS = ([f"rmse_{a}_after" for a in AXES] + [f"max_abs_{a}_after" for a in AXES]
                  + ["effort_all", "tv_all"])


def results_section(out: str | Path, images: dict, image_dir: str) -> str:
    """Markdown for the README from a finished reproduction folder ``out``.

    ``images``: case -> figure names (see acship.plots.FIGURES) copied to
    ``image_dir`` as ``{case}_{name}.png``.  Numbers and verdicts come from the
    folder, as in report.md.
    """
    out = Path(out)
    plan = json.loads((out / "reproduce.json").read_text())
    runs_by_case = {case: {c: load_run(out / case / c) for c in CONTROLLERS} for case in plan["cases"]}
    tables = {case: case_table(runs) for case, runs in runs_by_case.items()}
    claims_md, _ = claims_section(tables, runs_by_case)
    p = ["## Results\n\n",
         f"Made by `{plan['command']}` ({plan['ships']} ships per run, seed {plan['seed']}): "
         f"{plan['wall_total_s']:.0f} s in all on this project's 2-core CPU ("
         + ", ".join(f"{k} {v:.0f} s" for k, v in plan["wall_s"].items()) + "). "
         "Every ship is one Monte Carlo sample of the disturbance noise; TDC and AC-TDC see the same noise "
         "ship by ship, so the comparison is paired. The full report (all figures, the configs, every "
         "metric) is `report.md` in the output folder.\n\n",
         TABLE_NOTE + "\n"]
    for case, table in tables.items():
        t_after = runs_by_case[case]["tdc"].cfg.metrics.t_after
        p.append(f"\n### {case}\n\n{markdown_table(table, README_METRICS, t_after)}\n")
        for name in images.get(case, []):
            cap = next((c for n, c, _ in _figure_captions() if n == name), name)
            p.append(f"![{case}: {cap}]({image_dir}/{case}_{name}.png)\n\n")
    p.append("### What the numbers say about the paper's claims\n\n"
             "A claim that AC-TDC does better on a metric counts as supported when the 95% interval of the "
             "paired difference lies below 0, contradicted when it lies above 0, unresolved when it contains "
             "0.\n\n")
    p.append(claims_md + "\n" + overview_lines(tables, runs_by_case) + "\n")
    p.append("Weights:\n\n" + weights_sentences(runs_by_case) + "\n")
    p.append("Divergence:\n\n" + divergence_lines(runs_by_case))
    return "".join(p)


def _figure_captions():
    return FIGURES
