"""A tuning search space (TOML) and the cost it declares, checked against a run config.

    controller = "tdc"                 # optional: the controller.kind the space is for
    [tuning]
    seeds = [0, 1, 2, 3]               # tuning seeds, all below EVAL_SEED; ships split evenly over them
    ships = 32                         # ship-episodes per trial
    sampler_seed = 0                   # Optuna TPE seed
    [cost]                             # cost = sum_m weight_m * mean over ships of metric m (D31)
    rmse_pos_after = 1.0
    effort_all = 1e-6
    tv_all = 1e-4
    [params."controller.kp"]           # any config key; a list key takes one value for every element,
    low = 0.5                          # "controller.kp[2]" sets one element; "controller.params.<k>"
    high = 16.0                        # a key of the controller's declared Params
    log = true

Tuning seeds are a declared set below 1000; seed 1000 and above are the evaluation (held-out)
ships of the leaderboard, so no ship a tuner sees is ever scored (the rule of the learning study).
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..config.load import config_to_dict, read_toml
from ..control.base import CONTROLLERS
from ..errors import ConfigError
from ..sweeps.sweep_spec import get_dotted, set_dotted  # the --set rule for dotted keys, written once

#: the first seed reserved for evaluation: tuning seeds must lie below it
EVAL_SEED = 1000

#: the default cost: position RMSE after the transient plus a stated weight on effort and on input
#: total variation (D31 metrics; U mixes N and N m), so accuracy cannot be bought with input chatter
DEFAULT_COST = {"rmse_pos_after": 1.0, "effort_all": 1e-6, "tv_all": 1e-4}

#: metrics the cost may name beyond a run's per-ship D31 metrics
DERIVED = ("rmse_pos_all", "rmse_pos_after")

_INDEXED = re.compile(r"^(?P<key>[A-Za-z_][\w.]*)\[(?P<i>\d+)\]$")


@dataclass(frozen=True)
class Param:
    """One searched parameter: ``name`` as written, the config ``key`` it sets and, for one element
    of a list key, its ``index``; the range [low, high], log scale, integer."""

    name: str
    key: str
    index: int | None
    low: float
    high: float
    log: bool = False
    integer: bool = False


@dataclass
class Space:
    """A checked search space: parameters, cost weights, tuning seeds and ships per trial."""

    params: list
    cost: dict = field(default_factory=lambda: dict(DEFAULT_COST))
    seeds: list = field(default_factory=lambda: [0, 1, 2, 3])
    ships: int = 32
    sampler_seed: int = 0
    controller: str | None = None
    source: str = ""

    def ships_per_seed(self) -> list[int]:
        """Ships run on each tuning seed: ``ships`` split as evenly as possible, earlier seeds first."""
        n, r = divmod(self.ships, len(self.seeds))
        return [n + (i < r) for i in range(len(self.seeds))]


_MISSING = object()


def current_value(cfg_dict: dict, key: str, where: str):
    """The value ``key`` holds in a config dict (a ``controller.params.<k>`` key not set: the declared
    default of the controller's Params); a ConfigError naming ``where`` if the key does not exist."""
    v = get_dotted(cfg_dict, key, _MISSING)
    if v is not _MISSING:
        return v
    if key.startswith("controller.params."):
        kind = cfg_dict["controller"]["kind"]
        cls = CONTROLLERS.get(kind)
        k = key[len("controller.params."):]
        fields = {f.name: f for f in dataclasses.fields(cls.Params)} if cls.Params is not None else {}
        if k not in fields:
            allowed = ", ".join(fields) or "none"
            raise ConfigError(f"{where}: controller {kind!r} does not declare parameter {k!r} "
                              f"(its Params: {allowed})")
        f = fields[k]
        return f.default if f.default is not dataclasses.MISSING else f.default_factory()
    raise ConfigError(f"{where}: {key!r} is not a config key")


def apply_values(cfg_dict: dict, space: Space, values: dict) -> dict:
    """A copy of a config dict with each searched parameter set (``values``: name -> number)."""
    import copy

    out = copy.deepcopy(cfg_dict)
    for p in space.params:
        v = values[p.name]
        v = int(round(v)) if p.integer else float(v)
        cur = current_value(out, p.key, p.name)
        if isinstance(cur, list):
            cur = list(cur)
            if p.index is None:
                cur = [v] * len(cur)
            else:
                cur[p.index] = v
            v = cur
        set_dotted(out, p.key, v)
    return out


def _num(path: str, x) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise ConfigError(f"{path}: expected a finite number, got {x!r}")
    return float(x)


def load_space(path: str | Path, cfg) -> Space:
    """Read and check a search space against the run config it tunes (``cfg``: a RunConfig).
    Every error is one line naming the file and the entry."""
    data, _ = read_toml(path, "search space")
    src = str(path)
    allowed = {"controller", "tuning", "cost", "params"}
    for k in data:
        if k not in allowed:
            raise ConfigError(f"{src}: unknown key {k!r}; allowed: {', '.join(sorted(allowed))}")
    kind = data.get("controller")
    if kind is not None and kind != cfg.controller.kind:
        raise ConfigError(f"{src}: controller = {kind!r}, but the config's controller.kind is "
                          f"{cfg.controller.kind!r}")
    tun = data.get("tuning", {})
    known_t = {"seeds", "ships", "sampler_seed"}
    for k in tun:
        if k not in known_t:
            raise ConfigError(f"{src}: unknown key 'tuning.{k}'; allowed: {', '.join(sorted(known_t))}")
    seeds = tun.get("seeds", [0, 1, 2, 3])
    if (not isinstance(seeds, list) or not seeds
            or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds)):
        raise ConfigError(f"{src}: tuning.seeds: expected a non-empty list of integers >= 0, got {seeds!r}")
    if max(seeds) >= EVAL_SEED:
        raise ConfigError(f"{src}: tuning.seeds: {max(seeds)} is an evaluation seed; tuning seeds must be "
                          f"below {EVAL_SEED}")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"{src}: tuning.seeds: repeated seed in {seeds!r}")
    ships = tun.get("ships", 32)
    if isinstance(ships, bool) or not isinstance(ships, int) or ships < len(seeds):
        raise ConfigError(f"{src}: tuning.ships: expected an integer >= len(tuning.seeds) = {len(seeds)}, "
                          f"got {ships!r}")
    sampler_seed = tun.get("sampler_seed", 0)
    if isinstance(sampler_seed, bool) or not isinstance(sampler_seed, int):
        raise ConfigError(f"{src}: tuning.sampler_seed: expected an integer, got {sampler_seed!r}")

    cost = data.get("cost", DEFAULT_COST)
    if not isinstance(cost, dict) or not cost:
        raise ConfigError(f"{src}: [cost]: expected a table of metric = weight, got {cost!r}")
    from ..engine.metrics import AXES  # the D31 metric names
    metrics = {f"{m}_{ax}_{w}" for m in ("rmse", "max_abs", "iae") for ax in AXES for w in ("all", "after")}
    metrics |= {f"{m}_{w}" for m in ("effort", "tv") for w in ("all", "after")} | set(DERIVED)
    for m, w in cost.items():
        if m not in metrics:
            raise ConfigError(f"{src}: cost.{m}: not a metric; allowed: {', '.join(sorted(metrics))}")
        if _num(f"{src}: cost.{m}", w) < 0:
            raise ConfigError(f"{src}: cost.{m}: weight must be >= 0, got {w!r}")

    raw = data.get("params")
    if not isinstance(raw, dict) or not raw:
        raise ConfigError(f"{src}: [params]: expected at least one parameter table, e.g. "
                          "[params.\"controller.kp\"] low = 0.5, high = 16")
    cfg_dict = config_to_dict(cfg)
    params = []
    for name, spec in raw.items():
        where = f"{src}: params.{name!r}"
        if not isinstance(spec, dict):
            raise ConfigError(f"{where}: expected a table with low, high (and log, int)")
        for k in spec:
            if k not in ("low", "high", "log", "int"):
                raise ConfigError(f"{where}: unknown key {k!r}; allowed: low, high, log, int")
        if "low" not in spec or "high" not in spec:
            raise ConfigError(f"{where}: needs both low and high")
        low, high = _num(f"{where}.low", spec["low"]), _num(f"{where}.high", spec["high"])
        if not low < high:
            raise ConfigError(f"{where}: empty or inverted range [{low:g}, {high:g}]; need low < high")
        log, integer = spec.get("log", False), spec.get("int", False)
        if not isinstance(log, bool) or not isinstance(integer, bool):
            raise ConfigError(f"{where}: log and int must be true or false")
        if log and low <= 0:
            raise ConfigError(f"{where}: a log scale needs low > 0, got {low:g}")
        m = _INDEXED.match(name)
        key, index = (m["key"], int(m["i"])) if m else (name, None)
        cur = current_value(cfg_dict, key, where)
        if index is not None and (not isinstance(cur, list) or index >= len(cur)):
            raise ConfigError(f"{where}: {key!r} is not a list with an element {index}")
        if isinstance(cur, bool) or not isinstance(cur if not isinstance(cur, list) else (cur or [0.0])[0],
                                                    (int, float)):
            raise ConfigError(f"{where}: {key!r} is not a number or a list of numbers")
        params.append(Param(name, key, index, low, high, log, integer))
    space = Space(params, dict(cost), list(seeds), ships, sampler_seed, kind, src)
    # the midpoint must give a valid config: a range the config rejects fails here, not in trial 40
    mid = {p.name: (math.sqrt(p.low * p.high) if p.log else 0.5 * (p.low + p.high)) for p in params}
    from ..config.load import load_config

    try:
        load_config(apply_values(cfg_dict, space, mid))
    except ConfigError as exc:
        raise ConfigError(f"{src}: the middle of the search space is not a valid config: {exc}") from None
    return space
