"""Typed, validated parameter tables for the plant's registered parts (actuators, sea models).

A part declares a frozen ``Params`` dataclass whose fields are :func:`acship.config.fields.opt`
fields (doc, allowed range); the one parser, :func:`acship.config.fields.parse_params`, builds it
from a raw table (a TOML table, a dict) with the config loader's one-line errors: an unknown key
names the key and the allowed keys, a value of the wrong type or out of range names the key and
what is allowed (:class:`acship.errors.ConfigError`, exit status 2 at the CLI).  Cross-field checks
are the dataclass's ``check(key)`` method.
"""

from __future__ import annotations

import math

from ...config.fields import parse_params, part_params
from ...errors import ConfigError

#: the default of a limit that is not set: no limit (a user-given limit must be finite)
NO_LIMIT = math.inf

#: a registered part's ``Params`` from its table (:func:`acship.config.fields.part_params`)
parse_part_params = part_params

__all__ = ["NO_LIMIT", "check_limits", "parse_params", "parse_part_params"]


def check_limits(key: str, name: str, values, allow_zero: bool = False) -> None:
    """Each of ``values`` > 0 (>= 0 with ``allow_zero``); inf (the default: no limit) allowed."""
    for i, v in enumerate(values):
        if not (v > 0 or (allow_zero and v == 0)) or math.isnan(v):
            rng = "[0, inf)" if allow_zero else "(0, inf)"
            raise ConfigError(f"{key}.{name}[{i}]: {v!r} is out of range; allowed {rng}")
