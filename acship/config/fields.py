"""Documented config fields and their per-field validation (types, ranges, choices).

:func:`opt` declares a field with its doc, the decision it implements (D1-D31,
``docs/decisions.md``) and its allowed values; a field whose allowed names
come from a registry says so with ``registry=`` (the names are asked of
:mod:`acship.registry` when a value is checked, so a plugin's class is
allowed as soon as it is registered).  :func:`build_section` turns a raw dict
into a dataclass, rejecting unknown keys (naming them and the allowed keys),
wrong types and out-of-range values (naming the field and what is allowed).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import types
import typing
from dataclasses import field
from typing import Any, get_origin

from ..errors import ConfigError
from ..registry import registry


def opt(default, doc: str, decision: str = "", choices: tuple | None = None,
        lo: float | None = None, hi: float | None = None, lo_open: bool = False,
        length: int | None = None, registry: str | None = None, also: tuple = (), hi_open: bool = False,
        check=None, item=None, nonempty: bool = False, required: bool = False):
    """A documented config field: the one field spec of the run config, the ``[rl]`` table, sweep and
    study specs and every part's ``Params``.  ``lo``/``hi`` bound numbers (and every element of a list
    of numbers); ``lo_open`` / ``hi_open`` make a bound strict; ``length`` fixes a list's length (a
    scalar given for it is broadcast); ``registry`` names the registry whose names are the allowed
    values, with ``also`` extra allowed values (such as ``auto``).  A tuple default is a fixed-length
    tuple of numbers.  ``check(path, value, meta) -> value`` checks a value that is not of one plain
    type (a number or ``'lin_<x>'``); it raises :class:`ConfigError` naming ``path``.

    Structure: ``item`` is the type of every element of a list (``dict``: a table, ``float``: a number, a
    spec dataclass: an array of tables each checked by :func:`build_section`, ``[[cells]]``); ``nonempty``
    refuses an empty string, list or table; ``required`` makes :func:`build_section` refuse a table that
    leaves the field out."""
    meta = dict(doc=doc, decision=decision, choices=choices, lo=lo, hi=hi,
                lo_open=lo_open, length=length, registry=registry, also=tuple(also))
    if hi_open:
        meta["hi_open"] = True
    if check is not None:
        meta["check"] = check
    for name, value in (("item", item), ("nonempty", nonempty), ("required", required)):
        if value:
            meta[name] = value
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return field(default_factory=lambda d=default: copy.deepcopy(d), metadata=meta)
    return field(default=default, metadata=meta)


def sub(cls, doc: str):
    """A documented sub-table field (a nested section, ``cls`` a dataclass of :func:`opt` fields)."""
    return field(default_factory=cls, metadata=dict(doc=doc))


def allowed_choices(meta, builtin_only: bool = False) -> tuple | None:
    """The allowed values of a string field: its static choices, or its registry's names
    (``builtin_only``: acship's own, for the generated docs)."""
    if meta.get("registry"):
        reg = registry(meta["registry"])
        return tuple(meta.get("also", ())) + (reg.builtin_names() if builtin_only else reg.names())
    return meta.get("choices")


def range_text(meta) -> str:
    """The allowed range of a numeric field in interval notation, e.g. ``(0.0, inf]``, ``[0.0, 1.0)``."""
    lo, hi = meta.get("lo"), meta.get("hi")
    lb = "(" if meta.get("lo_open") or lo is None else "["
    rb = ")" if meta.get("hi_open") else "]"
    return f"{lb}{'-inf' if lo is None else repr(lo)}, {'inf' if hi is None else repr(hi)}{rb}"


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_number(path: str, value, meta) -> float:
    lo, hi, lo_open, hi_open = meta.get("lo"), meta.get("hi"), meta.get("lo_open"), meta.get("hi_open")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {value!r}")
    bad = ((lo is not None and (value <= lo if lo_open else value < lo))
           or (hi is not None and (value >= hi if hi_open else value > hi)))
    if bad:
        raise ConfigError(f"{path}: {value!r} is out of range; allowed {range_text(meta)}")
    return value


def plain_type(tp):
    """The runtime type a field's hint stands for: ``list[int]`` -> list, ``float | None`` -> float."""
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return plain_type(args[0]) if len(args) == 1 else object
    return origin or tp


def check_field(cls, name: str, path: str, value):
    """``value`` checked (and typed) against field ``name`` of the spec dataclass ``cls``, errors naming
    ``path`` (a command-line flag that sets the field, say ``--steps``)."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return _coerce(path, value, plain_type(hints_of(cls)[name]), f.metadata)


def number(path: str, value, meta, integer: bool = False):
    """A number (an integer with ``integer``) in the range ``meta`` gives (``lo``, ``hi``, ...)."""
    return _coerce(path, value, int if integer else float, {**meta, "check": None})


def _empty(path: str, value, meta) -> None:
    """A ``nonempty`` field given an empty string, list or table: one line naming ``path``."""
    if meta.get("nonempty") and isinstance(value, (str, list, dict)) and not value:
        what = {str: "string", list: "list", dict: "table"}[type(value)]
        raise ConfigError(f"{path}: expected a non-empty {what}")


def _coerce(path: str, value, tp, meta) -> Any:
    if meta.get("check") is not None:
        return meta["check"](path, value, meta)
    _empty(path, value, meta)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        return build_section(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return int(_check_number(path, value, meta))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        return float(_check_number(path, float(value), meta))
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        choices = allowed_choices(meta)
        if choices and value not in choices:
            hint = (" (a name a plugin registers needs the plugin: --plugin FILE, or plugins = [...] in the config)"
                    if meta.get("registry") else "")
            raise ConfigError(f"{path}: {value!r} is not allowed; allowed values: "
                              + ", ".join(repr(c) for c in choices) + hint)
        return value
    if tp is list:
        length = meta.get("length")
        if isinstance(value, (int, float)) and not isinstance(value, bool) and length:
            value = [value] * length
        if not isinstance(value, list):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if length is not None and len(value) != length:
            raise ConfigError(f"{path}: expected {length} values, got {len(value)}")
        if meta.get("item") is not None:    # every element of one declared type (a table, a number, a spec)
            return [_coerce(f"{path}[{i}]", v, meta["item"], {}) for i, v in enumerate(value)]
        # a list with a fixed length or a range is a list of numbers
        numeric = length is not None or meta.get("lo") is not None or meta.get("hi") is not None
        out = []
        for i, v in enumerate(value):
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                out.append(_check_number(f"{path}[{i}]", v, meta))
            elif numeric:
                raise ConfigError(f"{path}[{i}]: expected a number, got {v!r}")
            else:
                out.append(v)
        return out
    if tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {value!r}")
        return dict(value)
    raise ConfigError(f"{path}: unsupported type {_type_name(tp)}")  # pragma: no cover


def hints_of(cls):
    """The resolved type hints of a dataclass (``from __future__ import annotations`` strings evaluated)."""
    return typing.get_type_hints(cls)


def build_section(cls, data: dict, prefix: str = ""):
    """A config section ``cls`` (a dataclass of :func:`opt` fields) from its raw table ``data``.

    ``prefix`` is the section's dotted key (for messages).  An unknown key names itself and the
    allowed keys (and ``cls.unknown_hint``, where the class gives one); a ``required`` field left out
    names itself and its doc; a bad value names ``prefix.field`` and what is allowed (:class:`ConfigError`)."""
    hints = hints_of(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    where = prefix or "top level"
    if unknown:
        raise ConfigError(f"unknown key {'.'.join(filter(None, [prefix, unknown[0]]))!r} in {where}; "
                          f"allowed keys: {', '.join(fields)}{getattr(cls, 'unknown_hint', '')}")
    for name, f in fields.items():
        if f.metadata.get("required") and name not in data:
            raise ConfigError(f"{'.'.join(filter(None, [prefix, name]))}: required ({f.metadata['doc'].rstrip('.')})")
    out = {}
    for name, value in data.items():
        path = f"{prefix}.{name}" if prefix else name
        out[name] = _coerce(path, value, plain_type(hints[name]), fields[name].metadata)
    return cls(**out)


# ------------------------------------------------------------------ Params tables of registered parts

def _default_of(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _finite(path: str, v, meta) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{path}: expected a finite number, got {v!r}")
    return _check_number(path, v, meta)


def _declared(path: str, v, tp, meta, default):
    """A value of a field declared with :func:`opt` (its type hint and its metadata decide)."""
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{path}: expected a finite number, got {v!r}")
        return _check_number(path, float(v), meta)
    if tp is tuple:   # a fixed-length tuple of numbers, the length of the default
        n = len(default) if isinstance(default, tuple) else None
        if not isinstance(v, (list, tuple)) or (n is not None and len(v) != n):
            raise ConfigError(f"{path}: expected a list of {n} numbers, got {v!r}")
        return tuple(float(_finite(f"{path}[{i}]", x, meta)) for i, x in enumerate(v))
    return _coerce(path, v, tp, meta)


def _undeclared(path: str, v, default):
    """A value of a plain dataclass field (no :func:`opt` metadata): its default's type decides;
    numbers finite, a list of numbers as long as its default (a single number is used for all)."""
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise ConfigError(f"{path}: expected true or false, got {v!r}")
        return v
    if isinstance(default, (int, float)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{path}: expected a finite number, got {v!r}")
        return type(default)(v) if isinstance(default, float) or float(v).is_integer() else v
    if isinstance(default, str):
        if not isinstance(v, str):
            raise ConfigError(f"{path}: expected a string, got {v!r}")
        return v
    if isinstance(default, (list, tuple)):
        if (default and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in default)
                and isinstance(v, (int, float)) and not isinstance(v, bool)):
            v = [type(default[0])(v) if isinstance(default[0], float) else v] * len(default)
        if not isinstance(v, list):
            raise ConfigError(f"{path}: expected a list, got {v!r}")
        for i, x in enumerate(v):
            if isinstance(x, float) and not math.isfinite(x):
                raise ConfigError(f"{path}[{i}]: expected a finite number, got {x!r}")
        if default and len(v) != len(default):
            raise ConfigError(f"{path}: expected {len(default)} values, got {len(v)}")
        return list(v)
    return v


def is_declared(f: dataclasses.Field) -> bool:
    """True for a field declared with :func:`opt` (it carries a doc line and its allowed values)."""
    return "doc" in f.metadata


def parse_params(cls, data, key: str, owner: str):
    """The one parser of a part's ``Params`` dataclass from its raw ``params`` table.

    ``cls``: the dataclass (fields declared with :func:`opt`, or plain fields whose default gives the
    type); ``data``: a dict (a TOML table), None (every default) or an instance of ``cls`` (returned as
    it is); ``key``: the table's dotted config key (``controller.params``); ``owner``: the part in
    messages (``controller 'pid'``).  Each key must be a field (else one line naming the key and the
    allowed keys); each value is checked for its type, range and choices (one line naming
    ``key.field``).  A cross-field check is the dataclass's ``check(key)`` method, run last.
    Every error is a :class:`ConfigError` (exit status 2 at the CLI)."""
    if data is None:
        data = {}
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ConfigError(f"{key}: expected a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = None
    out = {}
    for name, value in data.items():
        if name not in fields:
            raise ConfigError(f"unknown key '{key}.{name}' for {owner}; allowed keys: {', '.join(fields) or 'none'}")
        f, path = fields[name], f"{key}.{name}"
        if is_declared(f):
            hints = hints_of(cls) if hints is None else hints
            tp = plain_type(hints[name])
            out[name] = _declared(path, value, tp, f.metadata, _default_of(f))
        else:
            out[name] = _undeclared(path, value, _default_of(f))
    try:
        obj = cls(**out)
    except TypeError as exc:  # a field without a default left out
        raise ConfigError(f"{key}: {exc}") from None
    check = getattr(obj, "check", None)
    if callable(check):
        check(key)
    return obj


def part_params(part, data, key: str, what: str):
    """A registered part's ``part.Params`` from its ``params`` table ``data`` (:func:`parse_params`);
    a part that declares no ``Params`` takes no keys.  ``what`` names the kind of part in messages
    (``controller``, ``actuator``, ``sea model``)."""
    if getattr(part, "Params", None) is None:
        if data:
            raise ConfigError(f"unknown key '{key}.{next(iter(data))}' for {what} {part.kind!r}, "
                              "which takes no parameters")
        return None
    return parse_params(part.Params, data, key, f"{what} {part.kind!r}")


def entry_params(reg, name: str, data, key: str | None = None):
    """The ``Params`` of registry ``reg``'s entry ``name`` (a :class:`~acship.registry.Registry` or its
    name) from ``data``, read from the registry's ``params`` table key unless ``key`` is given."""
    reg = registry(reg) if isinstance(reg, str) else reg
    return part_params(reg.get(name), data, key or reg.params_key, reg.what)


def params_class(name: str, section, names) -> type:
    """A ``Params`` dataclass called ``name`` with the fields ``names`` of the config section class
    ``section`` (the same types, defaults and specs): a built-in part whose keys live in its section
    (``[estimator]``'s EKF keys) declares them once, there, and reads them the way a plugin does."""
    hints = hints_of(section)
    by_name = {f.name: f for f in dataclasses.fields(section)}
    spec = []
    for n in names:
        f = by_name[n]
        kw = {"metadata": f.metadata}
        if f.default is not dataclasses.MISSING:
            kw["default"] = f.default
        else:
            kw["default_factory"] = f.default_factory
        spec.append((n, hints[n], field(**kw)))
    return dataclasses.make_dataclass(name, spec)


def section_params(cls, section, key: str, owner: str):
    """``cls`` (a part's ``Params``) from a config section: each of its fields that the section also
    has (today's keys, e.g. ``estimator.bias``), overridden by the section's ``params`` table
    (``estimator.params.bias``).  A key set in both places (the section's value not its default) is
    one line naming both."""
    table = getattr(section, "params", None) or {}
    parse_params(cls, table, f"{key}.params", owner)          # each table key checked, named as written
    own = {f.name: f for f in dataclasses.fields(type(section))}
    merged = {}
    for f in dataclasses.fields(cls):
        if f.name not in own:
            continue
        v = getattr(section, f.name)
        if f.name in table and v != _default_of(own[f.name]):
            raise ConfigError(f"{key}.params.{f.name}: {key}.{f.name} is set too; set it in one place")
        merged[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
    merged.update(table)
    return parse_params(cls, merged, key, owner)


def params_rows(cls, prefix: str) -> list[tuple[str, str, str, str]]:
    """(key, default, decision, doc) rows of a ``Params`` dataclass's declared fields (the docs)."""
    rows = []
    for f in dataclasses.fields(cls):
        default = _default_of(f)
        rows.append((f"{prefix}.{f.name}", repr(default), f.metadata.get("decision", ""),
                     f.metadata.get("doc", "")))
    return rows


def is_number(x) -> bool:
    """True for a finite int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
