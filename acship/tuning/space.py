"""A tuning search space (``acship tune --space SPACE.toml``): ranges, log scales, the cost, the tuning ships.

    controller = "stsmc"          # must be the config's controller.kind (a space belongs to one controller)
    ships = 8                     # tuning ships per trial (ship-episodes per trial)
    seed = 1000                   # seed of the tuning ships; never the config's (evaluation) seed
    sampler_seed = 0              # Optuna's TPE seed
    chunks = 2                    # the ships run in this many batches, each a pruning checkpoint

    [params."controller.params.k1"]   # any config key the controller reads
    low = 0.1
    high = 10.0
    log = true                    # sample log-uniformly (low > 0)
    per_axis = false              # a 3-vector key: one value for x, y, psi (false) or one each (true)
    int = false                   # whole numbers (e.g. controller.params.horizon)

    [cost]                        # per ship, then the mean over the tuning ships
    t_after = 5.0                 # s: the transient left out (metrics.t_after)
    effort = 1e-6                 # weight on h sum ||U||^2 after t_after (per N^2 s)
    tv = 1e-5                     # weight on sum ||U_k - U_(k-1)|| after t_after (per N)

cost = sqrt(rmse_x_after^2 + rmse_y_after^2) + effort * effort_after + tv * tv_after (D31 metrics),
so a controller cannot buy accuracy with input chatter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError

TOP_KEYS = ("controller", "ships", "seed", "sampler_seed", "chunks", "params", "cost", "description")
PARAM_KEYS = ("low", "high", "log", "per_axis", "int")
COST_KEYS = ("t_after", "effort", "tv")


@dataclass(frozen=True)
class ParamRange:
    """One searched config key: [low, high], log-uniform or uniform, per axis or shared, whole or real."""

    key: str
    low: float
    high: float
    log: bool = False
    per_axis: bool = False
    int: bool = False


@dataclass(frozen=True)
class Cost:
    """Weights of the tuning cost (module docstring)."""

    t_after: float = 5.0
    effort: float = 1e-6
    tv: float = 1e-5


@dataclass(frozen=True)
class Space:
    """A parsed space file."""

    path: str
    controller: str
    params: tuple
    cost: Cost = field(default_factory=Cost)
    ships: int = 8
    seed: int = 1000
    sampler_seed: int = 0
    chunks: int = 2


def _num(where: str, v, whole: bool = False, lo: float | None = None, lo_open: bool = False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}: expected a finite number, got {v!r}")
    if whole and not float(v).is_integer():
        raise ConfigError(f"{where}: expected a whole number, got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ConfigError(f"{where}: {v!r} is out of range; allowed {'>' if lo_open else '>='} {lo:g}")
    return int(v) if whole else float(v)


def _bool(where: str, v) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(f"{where}: expected true or false, got {v!r}")
    return v


def load_space(path: str | Path) -> Space:
    """Read and check a space file; every error is one line naming the file and the key."""
    import tomllib

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"--space: {str(p)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    name = p.name
    for k in data:
        if k not in TOP_KEYS:
            raise ConfigError(f"{name}: unknown key {k!r}; allowed keys: {', '.join(TOP_KEYS)}")
    ctl = data.get("controller")
    if not isinstance(ctl, str) or not ctl:
        raise ConfigError(f"{name}: controller: expected the controller.kind this space tunes, got {ctl!r}")
    table = data.get("params")
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{name}: params: expected at least one [params.\"KEY\"] table")
    params = []
    for key, spec in table.items():
        where = f"{name}: params.{key!r}"
        if not isinstance(spec, dict):
            raise ConfigError(f"{where}: expected a table with low, high")
        for k in spec:
            if k not in PARAM_KEYS:
                raise ConfigError(f"{where}: unknown key {k!r}; allowed keys: {', '.join(PARAM_KEYS)}")
        if "low" not in spec or "high" not in spec:
            raise ConfigError(f"{where}: needs low and high")
        whole = _bool(f"{where}.int", spec.get("int", False))
        low, high = _num(f"{where}.low", spec["low"], whole), _num(f"{where}.high", spec["high"], whole)
        if not low < high:
            raise ConfigError(f"{where}: low = {low!r} >= high = {high!r}; allowed: low < high (an empty or "
                              "inverted range)")
        log = _bool(f"{where}.log", spec.get("log", False))
        if log and low <= 0:
            raise ConfigError(f"{where}: log = true needs low > 0, got low = {low!r}")
        params.append(ParamRange(key, low, high, log, _bool(f"{where}.per_axis", spec.get("per_axis", False)),
                                 whole))
    cost = data.get("cost", {})
    if not isinstance(cost, dict):
        raise ConfigError(f"{name}: cost: expected a table")
    for k in cost:
        if k not in COST_KEYS:
            raise ConfigError(f"{name}: unknown key 'cost.{k}'; allowed keys: {', '.join(COST_KEYS)}")
    c = Cost(**{k: _num(f"{name}: cost.{k}", v, lo=0.0) for k, v in cost.items()})
    ships = _num(f"{name}: ships", data.get("ships", 8), True, 1)
    chunks = _num(f"{name}: chunks", data.get("chunks", 2), True, 1)
    if ships % chunks:
        raise ConfigError(f"{name}: chunks = {chunks} does not divide ships = {ships}")
    return Space(str(p), ctl, tuple(params), c, ships, _num(f"{name}: seed", data.get("seed", 1000), True, 0),
                 _num(f"{name}: sampler_seed", data.get("sampler_seed", 0), True, 0), chunks)
