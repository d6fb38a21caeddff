"""User code imported before a config is validated (``plugins = [...]``, ``--plugin``).

A plugin is a Python file (``my_ctrl.py``, relative to the config file that names it, or
to the working directory for ``--plugin``) or an importable module name
(``mylab.controllers``).  Importing it runs its ``@register_*`` decorators, so its
controllers, paths, rules ... are allowed names from then on.  Each plugin is imported
once per process; sweeps pass the list to every worker (processes and Ray workers
import them again from the resolved absolute paths).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from ..errors import ConfigError

_LOADED: dict[str, object] = {}


def is_file_plugin(spec: str) -> bool:
    return spec.endswith(".py") or "/" in spec or "\\" in spec


def resolve_plugin(spec, base: str | Path | None = None) -> str:
    """A file plugin as an absolute path (relative to ``base``); a module name as it is."""
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"plugins: expected a file (.py) or module name, got {spec!r}")
    if not is_file_plugin(spec):
        return spec
    p = Path(spec).expanduser()
    if not p.is_absolute():
        p = Path(base or ".") / p
    return str(p.resolve())


def load_plugin(spec: str):
    """Import one plugin (once); a ConfigError naming it when it is missing or fails to import."""
    if spec in _LOADED:
        return _LOADED[spec]
    if is_file_plugin(spec):
        path = Path(spec)
        if not path.is_file():
            raise ConfigError(f"plugins: {spec!r} does not exist (a plugin is a .py file or a module name)")
        name = "acship_plugin_" + "".join(c if c.isalnum() else "_" for c in path.stem) + f"_{len(_LOADED)}"
        module_spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[name] = module
        try:
            module_spec.loader.exec_module(module)
        except ConfigError:
            raise
        except Exception as exc:
            sys.modules.pop(name, None)
            raise ConfigError(f"plugins: importing {spec!r} failed: {type(exc).__name__}: {exc}") from None
    else:
        try:
            module = importlib.import_module(spec)
        except ImportError as exc:
            raise ConfigError(f"plugins: cannot import module {spec!r} ({exc})") from None
    _LOADED[spec] = module
    return module


def load_plugins(specs) -> list:
    if not isinstance(specs, list):
        raise ConfigError(f"plugins: expected a list of files or module names, got {specs!r}")
    return [load_plugin(s) for s in specs]
