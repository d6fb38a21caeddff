"""Typed, validated parameter tables for the plant's registered parts (actuators, sea models).

A part declares a frozen ``Params`` dataclass whose fields are :func:`acship.config.fields.opt`
fields (doc, allowed range); :func:`parse_params` builds it from a raw table (a TOML table, a dict)
with the config loader's one-line errors: an unknown key names the key and the allowed keys, a
value of the wrong type or out of range names the key and what is allowed
(:class:`acship.errors.ConfigError`, exit status 2 at the CLI).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import get_origin

from ...config.fields import _coerce
from ...errors import ConfigError

#: the default of a limit that is not set: no limit (a user-given limit must be finite)
NO_LIMIT = math.inf


def parse_params(cls, data: dict | None, key: str, owner: str):
    """``cls`` (a dataclass of ``opt`` fields) from ``data``, each key known, each value checked.

    ``key``: the config key of the table (e.g. ``actuators.params``); ``owner``: the part's name
    for messages (e.g. ``actuator 'limits'``).  Cross-field checks are the dataclass's
    ``__post_init__`` (raising :class:`ConfigError` naming the key)."""
    if data is None:
        data = {}
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ConfigError(f"{key}: expected a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    out = {}
    for name, value in data.items():
        if name not in fields:
            raise ConfigError(f"unknown key '{key}.{name}' for {owner}; allowed keys: {', '.join(fields) or 'none'}")
        tp = hints[name]
        tp = get_origin(tp) or tp
        out[name] = _coerce(f"{key}.{name}", value, tp, fields[name].metadata)
    obj = cls(**out)
    check = getattr(obj, "check", None)
    if check is not None:
        check(key)
    return obj


def parse_part_params(cls, data, key: str, what: str):
    """A registered part's ``cls.Params`` from ``data`` (:func:`parse_params`); a part that declares no
    ``Params`` takes no keys.  ``what`` names the kind of part in messages (``actuator``, ``sea model``)."""
    if cls.Params is None:
        if data:
            raise ConfigError(f"unknown key '{key}.{next(iter(data))}' for {what} {cls.kind!r}, "
                              "which takes no parameters")
        return None
    return parse_params(cls.Params, data, key, f"{what} {cls.kind!r}")


def check_limits(key: str, name: str, values, allow_zero: bool = False) -> None:
    """Each of ``values`` > 0 (>= 0 with ``allow_zero``); inf (the default: no limit) allowed."""
    for i, v in enumerate(values):
        if not (v > 0 or (allow_zero and v == 0)) or math.isnan(v):
            rng = "[0, inf)" if allow_zero else "(0, inf)"
            raise ConfigError(f"{key}.{name}[{i}]: {v!r} is out of range; allowed {rng}")
