"""The generated key tables of the docs, from the field specs (:func:`acship.config.fields.opt`).

One renderer serves every settings file: the run config (docs/CONFIG.md), the ``[rl]`` table
(docs/RL.md, :func:`acship.rl.options.keys_markdown`), the sweep and study files, and the index
of the parts' ``params`` tables (from the registries).
"""

from __future__ import annotations

import dataclasses
import re

from .fields import allowed_choices, hints_of, plain_type, range_text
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


def field_doc(meta, builtin_only: bool = True) -> str:
    """A field's doc line with its allowed values (``One of: ...``), range and list length appended."""
    doc = meta.get("doc", "")
    ch = allowed_choices(meta, builtin_only=builtin_only)
    if ch:
        doc += " One of: " + ", ".join(f"`{c}`" for c in ch) + "."
    if meta.get("lo") is not None or meta.get("hi") is not None:  # the notation of the range errors
        doc += f" Range {range_text(meta)}."
    if meta.get("length"):
        doc += f" {meta['length']} values (a single number is used for all)."
    if meta.get("required"):
        doc += " Required."
    if meta.get("nonempty"):
        doc += " Not empty."
    return doc


def _default(f: dataclasses.Field):
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def spec_rows(cls, prefix: str = "", tables: bool = True) -> list[tuple[str, str, str, str]]:
    """(key, default, decision, doc) rows of the spec dataclass ``cls``, nested sections flattened
    (``sim.dt``); ``tables=False`` leaves out the fields that hold a raw table."""
    rows = []
    hints = hints_of(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.extend(spec_rows(tp, key, tables))
            continue
        if not tables and plain_type(tp) is dict:
            continue
        rows.append((key, repr(_default(f)), decision_refs(f.metadata.get("decision", "")), field_doc(f.metadata)))
    return rows


def describe_schema(cls=RunConfig, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, default, decision, doc) rows of the config reference table (docs/CONFIG.md)."""
    return spec_rows(cls, prefix)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def rows_markdown(rows, decision_column: bool = True) -> str:
    """A markdown key table of :func:`spec_rows` rows: key, default, decision, meaning (or key, default,
    meaning with the decisions in parentheses)."""
    if decision_column:
        lines = ["| key | default | decision | meaning |", "|---|---|---|---|"]
        lines += [f"| `{k}` | `{_cell(d)}` | {_cell(dec)} | {_cell(doc)} |" for k, d, dec, doc in rows]
    else:
        lines = ["| key | default | meaning |", "|---|---|---|"]
        lines += [f"| `{k}` | `{d}` | {_cell(doc + (f' ({dec})' if dec else ''))} |" for k, d, dec, doc in rows]
    return "\n".join(lines) + "\n"


def schema_markdown() -> str:
    """The config reference table (key, default, decision, meaning), from :func:`describe_schema`.

    docs/CONFIG.md holds its output; tests/test_config.py checks that every row is there.
    """
    return rows_markdown(describe_schema())


def params_index() -> list[tuple[str, str, str]]:
    """(params table, registry entry, its keys) of every built-in registry entry that declares ``Params``,
    from the registries (the parts' modules must have been imported)."""
    from ..registry import REGISTRIES

    out = []
    for reg in REGISTRIES.values():
        for name in reg.builtin_names():
            if name in getattr(reg, "_lazy", {}) and name not in getattr(reg, "_items", {}):
                continue                                   # an optional extra's part: not imported for the docs
            cls = reg.get(name)
            params = getattr(cls, "Params", None)
            if params is None and dataclasses.is_dataclass(cls) and reg.params_key == "path.params":
                params = cls                               # a path's own fields are its parameters
            if params is not None and dataclasses.is_dataclass(params):
                keys = ", ".join(f"`{f.name}`" for f in dataclasses.fields(params)) or "none"
                out.append((getattr(cls, "table", reg.params_key), name, keys))
    return sorted(out)


def params_markdown() -> str:
    """The index of the parts' ``params`` tables (docs/CONFIG.md): which built-in part takes which keys."""
    lines = ["| table | part | keys |", "|---|---|---|"]
    lines += [f"| `{t}` | `{n}` | {k} |" for t, n, k in params_index()]
    return "\n".join(lines) + "\n"


def files_markdown(specs) -> str:
    """The key tables of other settings files: ``specs`` is [(heading line, spec dataclass), ...] (a sweep
    file, the robustness study file), each table from its field specs."""
    return "\n".join(f"{title}\n\n" + rows_markdown(spec_rows(cls)) for title, cls in specs)
