"""The generated docs come from the field specs: docs/CONFIG.md holds the parts' params index and the
sweep and study file tables as scripts/gen_config_doc.py renders them, docs/RL.md the `[rl]` table."""

from __future__ import annotations

from pathlib import Path

import acship  # noqa: F401
import acship.control  # noqa: F401
import acship.estimation  # noqa: F401
import acship.plant  # noqa: F401
from acship.config.docs import files_markdown, params_index, params_markdown, spec_rows
from acship.rl.options import EnvOptions, keys_markdown
from acship.studies.robustness.study import StudySpec
from acship.sweeps.sweep_spec import SweepFile

ROOT = Path(__file__).resolve().parents[1]


def test_config_md_holds_the_params_index():
    doc = (ROOT / "docs" / "CONFIG.md").read_text()
    missing = [row for row in params_markdown().splitlines() if row not in doc]
    assert not missing, "docs/CONFIG.md is out of date (python scripts/gen_config_doc.py); first: " + missing[0]


def test_params_index_covers_every_kind_of_part():
    tables = {t for t, _, _ in params_index()}
    assert {"controller.params", "path.params", "estimator.params", "sensors.params", "actuators.params",
            "sea.params", "vessel.params", "guidance.params"} <= tables
    rows = {(t, n): k for t, n, k in params_index()}
    assert rows[("sensors.params", "gaussian")] == "`rate_divisor`, `delay`, `dropout`, `heading_wrap`"


def test_config_md_holds_the_file_tables():
    doc = (ROOT / "docs" / "CONFIG.md").read_text()
    body = files_markdown([("", SweepFile), ("", StudySpec)])
    missing = [row for row in body.splitlines() if row.startswith("| `") and row not in doc]
    assert not missing, "docs/CONFIG.md is out of date (python scripts/gen_config_doc.py); first: " + missing[0]


def test_rl_md_rows_are_the_specs():
    doc = (ROOT / "docs" / "RL.md").read_text()
    assert all(row in doc for row in keys_markdown().splitlines())
    key, default, decision, text = [r for r in spec_rows(EnvOptions, "rl.env") if r[0] == "rl.env.w_e"][0]
    assert (default, decision) == ("0.1", "D22") and "Range [0.0, inf]." in text
    assert "| `rl.env.w_e` | `0.1` | " + text.replace("|", "\\|") + " (D22) |" in doc
