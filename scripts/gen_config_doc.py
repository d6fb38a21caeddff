#!/usr/bin/env python3
"""Regenerate the generated key tables, every one from the field specs (acship.config.fields.opt):
docs/CONFIG.md's run-config table (between schema:begin / schema:end), its index of the parts' params
tables (params:begin / params:end) and its sweep and study file tables (files:begin / files:end), and
docs/RL.md's `[rl]` table (tests/test_config.py, tests/test_spec_docs.py and tests/test_rl_train.py check
that every row is there)."""

import re
from pathlib import Path

import acship  # noqa: F401  (the built-in parts register themselves: the params index reads the registries)
import acship.control  # noqa: F401
import acship.estimation  # noqa: F401
import acship.plant  # noqa: F401
from acship.config import schema_markdown
from acship.config.docs import files_markdown, params_markdown
from acship.rl.options import keys_markdown
from acship.studies.robustness.study import StudySpec
from acship.sweeps.spec_file import AxisSpec, CellSpec
from acship.sweeps.sweep_spec import SweepFile

#: the settings files whose key tables docs/CONFIG.md holds besides the run config's
FILES = [("A sweep file ([SWEEP.md](SWEEP.md)):", SweepFile),
         ("A `[[cells]]` entry of a sweep file:", CellSpec),
         ("A grid axis written as a table, `column = {values = [...], ...}` (in `[grid]` or a cell's `grid`):",
          AxisSpec),
         ("The robustness study file (`research/robustness/study.toml`):", StudySpec)]


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the block between ``<!-- name:begin ... -->`` and ``<!-- name:end -->`` set to ``body``."""
    return re.sub(rf"(<!-- {name}:begin[^>]*-->\n).*?(<!-- {name}:end)", lambda m: m.group(1) + body + m.group(2),
                  text, flags=re.S)


root = Path(__file__).resolve().parent.parent
doc = root / "docs" / "CONFIG.md"
text = doc.read_text()
new = replace_block(text, "schema", schema_markdown())
new = replace_block(new, "params", params_markdown())
new = replace_block(new, "files", files_markdown(FILES))
doc.write_text(new)
print("updated" if new != text else "unchanged", doc)

doc = root / "docs" / "RL.md"
text = doc.read_text()
new = re.sub(r"^\| key \| default \| meaning \|\n(?:\|.*\n)*", lambda m: keys_markdown(), text, count=1, flags=re.M)
doc.write_text(new)
print("updated" if new != text else "unchanged", doc)
