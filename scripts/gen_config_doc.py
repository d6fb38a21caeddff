#!/usr/bin/env python3
"""Regenerate the generated key tables: docs/CONFIG.md (between schema:begin / schema:end) and docs/RL.md's
`[rl]` table (tests/test_config.py and tests/test_rl_train.py check that every row is there)."""

import re
from pathlib import Path

from acship.config import schema_markdown
from acship.rl.options import keys_markdown

root = Path(__file__).resolve().parent.parent
doc = root / "docs" / "CONFIG.md"
text = doc.read_text()
new = re.sub(r"(<!-- schema:begin[^>]*-->\n).*?(<!-- schema:end)",
             lambda m: m.group(1) + schema_markdown() + m.group(2), text, flags=re.S)
doc.write_text(new)
print("updated" if new != text else "unchanged", doc)

doc = root / "docs" / "RL.md"
text = doc.read_text()
new = re.sub(r"^\| key \| default \| meaning \|\n(?:\|.*\n)*", lambda m: keys_markdown(), text, count=1, flags=re.M)
doc.write_text(new)
print("updated" if new != text else "unchanged", doc)
