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
import typing
from dataclasses import field
from typing import Any, get_origin

from ..errors import ConfigError
from ..registry import registry


def opt(default, doc: str, decision: str = "", choices: tuple | None = None,
        lo: float | None = None, hi: float | None = None, lo_open: bool = False,
        length: int | None = None, registry: str | None = None, also: tuple = ()):
    """A documented config field.  ``lo``/``hi`` bound numbers (and every
    element of a list of numbers); ``lo_open`` makes the lower bound strict;
    ``length`` fixes a list's length (a scalar given for it is broadcast);
    ``registry`` names the registry whose names are the allowed values, with
    ``also`` extra allowed values (such as ``auto``)."""
    meta = dict(doc=doc, decision=decision, choices=choices, lo=lo, hi=hi,
                lo_open=lo_open, length=length, registry=registry, also=tuple(also))
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return field(default_factory=lambda d=default: copy.deepcopy(d), metadata=meta)
    return field(default=default, metadata=meta)


def sub(cls, doc: str):
    return field(default_factory=cls, metadata=dict(doc=doc))


def allowed_choices(meta, builtin_only: bool = False) -> tuple | None:
    """The allowed values of a string field: its static choices, or its registry's names
    (``builtin_only``: acship's own, for the generated docs)."""
    if meta.get("registry"):
        reg = registry(meta["registry"])
        return tuple(meta.get("also", ())) + (reg.builtin_names() if builtin_only else reg.names())
    return meta.get("choices")


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_number(path: str, value, meta) -> float:
    lo, hi, lo_open = meta.get("lo"), meta.get("hi"), meta.get("lo_open")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {value!r}")
    bad = (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi)
    if bad:
        lo_s = "-inf" if lo is None else repr(lo)
        hi_s = "inf" if hi is None else repr(hi)
        lb = "(" if lo_open or lo is None else "["
        raise ConfigError(f"{path}: {value!r} is out of range; allowed {lb}{lo_s}, {hi_s}]")
    return value


def _coerce(path: str, value, tp, meta) -> Any:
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
    return typing.get_type_hints(cls)


def build_section(cls, data: dict, prefix: str = ""):
    hints = hints_of(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    where = prefix or "top level"
    if unknown:
        raise ConfigError(f"unknown key {'.'.join(filter(None, [prefix, unknown[0]]))!r} in {where}; "
                          f"allowed keys: {', '.join(fields)}")
    obj = cls()
    for name, value in data.items():
        tp = hints[name]
        if get_origin(tp) is not None:
            tp = get_origin(tp)
        path = f"{prefix}.{name}" if prefix else name
        setattr(obj, name, _coerce(path, value, tp, fields[name].metadata))
    return obj




def is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
