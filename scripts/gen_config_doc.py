#!/usr/bin/env python3
"""Regenerate the config-key table of docs/CONFIG.md and README.md (between schema:begin / schema:end markers)."""

import re
from pathlib import Path

from acship.config import schema_markdown

root = Path(__file__).resolve().parent.parent
for doc in (root / "docs" / "CONFIG.md", root / "README.md"):
    text = doc.read_text()
    new = re.sub(r"(<!-- schema:begin[^>]*-->\n).*?(<!-- schema:end)",
                 lambda m: m.group(1) + schema_markdown() + m.group(2), text, flags=re.S)
    doc.write_text(new)
    print("updated" if new != text else "unchanged", doc)
