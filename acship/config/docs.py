"""The config reference table (docs/CONFIG.md), generated from the schema."""

from __future__ import annotations

import dataclasses
import re

from .fields import allowed_choices, hints_of
from .schema import RunConfig


def decision_refs(text: str) -> str:
    """The citations of a field's ``decision`` metadata that a reader can look up: decisions (Dn),
    paper equations and sections; project-history references ("issue N") are left out of the docs."""
    out, after_issue = [], False
    for part in (p.strip() for p in text.split(",")):
        if re.fullmatch(r"issues? \d+.*", part):
            after_issue = True
        elif not (after_issue and part.isdigit()) and part:
            after_issue = False
            out.append(part)
    return ", ".join(out)


def describe_schema(cls=RunConfig, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, default, decision, doc) rows of the config reference table (docs/CONFIG.md)."""
    rows = []
    hints = hints_of(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.extend(describe_schema(tp, key))
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        doc = f.metadata.get("doc", "")
        ch = allowed_choices(f.metadata, builtin_only=True)
        if ch:
            doc += " One of: " + ", ".join(f"`{c}`" for c in ch) + "."
        lo, hi, length = f.metadata.get("lo"), f.metadata.get("hi"), f.metadata.get("length")
        if lo is not None or hi is not None:  # the notation of the range errors (_check_number)
            lb = "(" if f.metadata.get("lo_open") or lo is None else "["
            doc += f" Range {lb}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]."
        if length:
            doc += f" {length} values (a single number is used for all)."
        rows.append((key, repr(default), decision_refs(f.metadata.get("decision", "")), doc))
    return rows


def schema_markdown() -> str:
    """The config reference table (key, default, decision, meaning), from :func:`describe_schema`.

    docs/CONFIG.md holds its output; tests/test_config.py checks that every row is there.
    """
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    lines = ["| key | default | decision | meaning |", "|---|---|---|---|"]
    for key, default, decision, doc in describe_schema():
        lines.append(f"| `{key}` | `{cell(default)}` | {cell(decision)} | {cell(doc)} |")
    return "\n".join(lines) + "\n"
