"""Loading configs: TOML files with ``base =`` inheritance, ``--set`` overrides, presets.

:func:`load_config` rejects unknown keys (naming the key and the keys allowed
there), wrong types and out-of-range values (naming the field and the allowed
values); ``--set a.b=VALUE`` overrides get the same validation.
:func:`config_to_toml` writes the resolved config back; a run's config.toml
loads again as the config that produced it.  The presets (the paper's two case
studies, TDC and AC-TDC) are package data, found with :mod:`importlib.resources`.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..logs import get_logger
from .checks import check_config, check_size
from .fields import build_section
from .plugins import load_plugins, resolve_plugin
from .schema import RunConfig

PRESETS = ("case1_tdc", "case1_actdc", "case2_tdc", "case2_actdc")


def preset_path(name: str) -> Path:
    """The packaged preset ``name`` (e.g. ``case1_tdc``), usable as a config path from anywhere."""
    stem = name[:-5] if name.endswith(".toml") else name
    p = resources.files("acship.config") / "presets" / f"{stem}.toml"
    path = Path(str(p))
    if not path.is_file():
        raise ConfigError(f"preset {name!r} does not exist; allowed: {', '.join(PRESETS)}")
    return path


def preset_names() -> list[str]:
    """The names of the packaged presets, sorted."""
    root = Path(str(resources.files("acship.config") / "presets"))
    return sorted(p.stem for p in root.glob("*.toml"))


def _plain(value, key: str = ""):
    """``value`` with NumPy scalars as Python numbers (np.int64(2) is the integer 2); a ConfigError
    naming the key of a table key that is not a string."""
    if isinstance(value, dict):
        for k in value:
            if not isinstance(k, str):
                where = f" in {key}" if key else ""
                raise ConfigError(f"config key {k!r}{where}: keys must be strings (TOML names)")
        return {k: _plain(v, f"{key}.{k}" if key else k) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, key) for v in value] if isinstance(value, list) else value
    if type(value).__module__ == "numpy" and hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        return value.item()
    return value


def config_from_dict(data: dict) -> RunConfig:
    """Build and check a config from a raw dict (what a TOML file holds)."""
    if not isinstance(data, dict):
        raise ConfigError(f"a config must be a table (dict), got {type(data).__name__}")
    data = _plain(data)
    load_plugins(data.get("plugins", []))  # their registrations first: they add allowed names
    data = legacy_engine(data)
    cfg = build_section(RunConfig, data)
    check_config(cfg)
    mark_validated(cfg)
    return cfg


#: the attribute a validated config carries: its content (``repr(config_to_dict(cfg))``) when it was validated
_VALIDATED = "_acship_validated_as"


def mark_validated(cfg) -> None:
    """Remember that ``cfg``, as it is now, passed every check (the loader's own mark)."""
    object.__setattr__(cfg, _VALIDATED, repr(config_to_dict(cfg)))   # repr: 1 and 1.0, True and 1 differ


def is_validated(cfg) -> bool:
    """True when ``cfg`` passed the loader's checks and has not changed since: a run validates its
    config once, however many layers (simulate, the runner, the parts) ask."""
    seen = getattr(cfg, _VALIDATED, None)
    return seen is not None and seen == repr(config_to_dict(cfg))


def legacy_engine(data: dict) -> dict:
    """``controller.learner.implementation = "fused"`` read as ``engine = "fused"`` with the learner's
    ``fast`` closed forms (the kernel computes those), with one warning line per process."""
    lc = data.get("controller", {}).get("learner", {}) if isinstance(data.get("controller"), dict) else {}
    if not isinstance(lc, dict) or lc.get("implementation") != "fused":
        return data
    if data.get("engine", "fused") != "fused":
        raise ConfigError(f"controller.learner.implementation: 'fused' means engine = 'fused', but engine = "
                          f"{data['engine']!r} is set too; name the backend with engine alone")
    data = copy.deepcopy(data)
    data["controller"]["learner"]["implementation"] = "fast"
    data["engine"] = "fused"
    msg = ("acship: warning: controller.learner.implementation = 'fused' now means engine = 'fused' "
           "(with implementation = 'fast'); write engine = 'fused'")
    if msg not in _LEGACY_WARNED:
        _LEGACY_WARNED.add(msg)
        get_logger("acship.config").warning(msg)
    return data


_LEGACY_WARNED: set[str] = set()


def validate_config(cfg: RunConfig) -> RunConfig:
    """The loader's checks on a config built or changed in Python: the dataclass is
    turned back into its dict and loaded again, so the messages are the CLI's."""
    if not isinstance(cfg, RunConfig):
        raise ConfigError(f"expected an acship RunConfig, got {type(cfg).__name__}")
    if is_validated(cfg):          # checked already and unchanged since: a copy, as a new load would give
        return copy.deepcopy(cfg)
    cfg = config_from_dict(config_to_dict(cfg))
    check_size(cfg)   # a run is about to start: refuse one that cannot fit before anything is allocated
    return cfg


def parse_value(text: str) -> Any:
    """A --set value: TOML syntax (3, 2.5, true, [1, 2], "s"), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``KEY=VALUE`` overrides (dotted keys) to a raw config dict."""
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. controller.kp=3")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {p!r} is not a table")
        node[parts[-1]] = parse_value(text.strip())
    return data


def read_toml(path: str | Path, what: str = "config file") -> tuple[dict, str]:
    """(data, text) of a TOML file; a ConfigError naming the file and what is wrong with it
    (missing, a folder, unreadable, not UTF-8, not TOML) otherwise."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {str(path)!r} is a folder; expected a TOML file")
    if not path.is_file():
        raise ConfigError(f"{what} {str(path)!r} does not exist")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {str(path)!r} is not UTF-8 text (byte {exc.start}); expected a TOML file "
                          "in UTF-8") from None
    except OSError as exc:
        raise ConfigError(f"{what} {str(path)!r} cannot be read ({exc.strerror})") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


#: the longest ``base =`` chain a config may have
MAX_BASE_DEPTH = 64


def load_raw(path: str | Path, _chain: tuple = ()) -> dict:
    """The raw dict of a config file with its ``base =`` chain merged in (plugins resolved, ``[meta]`` dropped)."""
    path = Path(path)
    here = path.resolve()
    if len(_chain) >= MAX_BASE_DEPTH:  # deeper than any real chain, and Python's stack
        raise ConfigError(f"{path}: base = ... chains more than {MAX_BASE_DEPTH} config files (from "
                          f"{_chain[0].name}); allowed: at most {MAX_BASE_DEPTH}")
    if here in _chain:  # a base = cycle would recurse for ever
        names = " -> ".join(p.name for p in (*_chain, here))
        raise ConfigError(f"{path}: base = ... forms a cycle ({names}); a config may not extend itself")
    data, _ = read_toml(path, "config file" if not _chain else f"base config (of {_chain[-1].name})")
    if not isinstance(data.get("base", ""), str):
        raise ConfigError(f"{path}: base: expected a path (string) to a config file, got {data['base']!r}")
    # the [meta] table that config_to_toml writes (seed, versions) is information, not config:
    # a run's config.toml loads back as the config that produced it.
    data.pop("meta", None)
    if isinstance(data.get("plugins"), list):  # files relative to the config that names them
        data["plugins"] = [resolve_plugin(p, path.parent) for p in data["plugins"]]
    c = data.get("controller")
    ck = c.get("params") if isinstance(c, dict) and c.get("kind") == "apg" else None
    if isinstance(ck, dict) and isinstance(ck.get("checkpoint"), str) and ck["checkpoint"] \
            and not Path(ck["checkpoint"]).is_absolute():   # an APG policy file, relative to the config naming it
        ck["checkpoint"] = str(path.parent / ck["checkpoint"])
    base = data.pop("base", None)
    if base is not None:  # a config may extend another (path relative to itself)
        parent = load_raw(path.parent / base, (*_chain, here))
        data = merge(parent, data)
    return data


def split_table(raw: dict, name: str) -> tuple[dict, dict]:
    """(run-config part, the ``[name]`` table) of a raw training config: a training command's own table
    (``[rl]``, ``[apg]``) is taken off before the run config is validated; a ``name`` that is not a table
    is a one-line :class:`ConfigError`."""
    raw = dict(raw)
    table = raw.pop(name, {})
    if not isinstance(table, dict):
        raise ConfigError(f"{name}: expected a table, got {table!r}")
    return raw, table


def merge(a: dict, b: dict) -> dict:
    """``b`` merged over ``a`` table by table (``params`` and ``damping_coefficients`` replaced whole, plugins kept)."""
    out = copy.deepcopy(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in ("params", "damping_coefficients"):
            out[k] = merge(out[k], v)
        elif k == "plugins" and isinstance(v, list) and isinstance(out.get(k), list):  # a base's plugins stay
            out[k] = out[k] + [p for p in v if p not in out[k]]
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_config(path: str | Path | dict | None = None, overrides: list[str] | None = None,
                plugins: list[str] | None = None, **top: Any) -> RunConfig:
    """Load and validate a config: a TOML file, a raw dict (what a file holds) or None (the
    defaults).  ``overrides`` are ``KEY=VALUE`` strings; ``plugins`` are files (relative to the
    working directory) or module names added to the config's ``plugins``; ``top`` sets top-level
    keys (batch, seed, device) when not None."""
    if path is not None and not isinstance(path, (str, Path, dict)):
        raise ConfigError(f"config: expected a TOML file (str or Path), a dict or None, got {type(path).__name__} "
                          f"{path!r}")
    if overrides is not None and (isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides)):
        raise ConfigError(f"overrides: expected a list of 'KEY=VALUE' strings, got {overrides!r}")
    if plugins is not None and (isinstance(plugins, str) or not all(isinstance(p, str) for p in plugins)):
        raise ConfigError(f"plugins: expected a list of files or module names, got {plugins!r}")
    if isinstance(path, dict):
        data = copy.deepcopy(path)
        data.pop("meta", None)
    else:
        data = load_raw(path) if path is not None else {}
    if plugins:
        extra = [resolve_plugin(p) for p in plugins]
        have = data.get("plugins", []) if isinstance(data.get("plugins"), list) else []
        data["plugins"] = have + [p for p in extra if p not in have]
    data = apply_overrides(data, overrides or [])
    for k, v in top.items():
        if v is not None:
            data[k] = v
    cfg = config_from_dict(data)
    check_size(cfg)
    return cfg


def config_to_dict(cfg) -> dict:
    """The config as the raw nested dict a TOML file holds (every key, defaults included)."""
    return dataclasses.asdict(cfg)


def config_to_toml(cfg: RunConfig, extra: dict | None = None) -> str:
    """The config as TOML text (every key), with ``extra`` as its ``[meta]`` table."""
    import tomli_w

    data = config_to_dict(cfg)
    if extra:
        data = {"meta": extra, **data}
    return tomli_w.dumps(data)
