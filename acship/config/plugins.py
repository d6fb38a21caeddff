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
    """True when ``spec`` names a file (``.py`` or a path) rather than a module."""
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


def plugin_files() -> set[str]:
    """The resolved source files of the plugins imported so far (a module plugin: its file)."""
    out = set()
    for m in _LOADED.values():
        f = getattr(m, "__file__", None)
        if f:
            out.add(str(Path(f).resolve()))
    return out


def plugin_frame(exc: BaseException, files: set[str] | None = None) -> tuple[str, int, str] | None:
    """(file, line, function) of the innermost traceback frame of ``exc`` inside a plugin's file,
    or None when its traceback passes through no plugin."""
    files = plugin_files() if files is None else files
    if not files:
        return None
    found, tb = None, exc.__traceback__
    while tb is not None:
        f = tb.tb_frame.f_code.co_filename
        try:
            f = str(Path(f).resolve())
        except OSError:
            pass
        if f in files:
            found = (f, tb.tb_lineno, tb.tb_frame.f_code.co_name)
        tb = tb.tb_next
    return found


def _where(exc: BaseException, path: str) -> str:
    found = plugin_frame(exc, {str(Path(path).resolve())})
    return f" at line {found[1]}" if found else ""


def load_plugin(spec: str):
    """Import one plugin (once); a ConfigError naming it when it is missing or fails to import."""
    if spec in _LOADED:
        return _LOADED[spec]
    if is_file_plugin(spec):
        path = Path(spec)
        if path.is_dir():
            raise ConfigError(f"plugins: {spec!r} is a folder; expected a .py file or a module name")
        if not path.is_file():
            raise ConfigError(f"plugins: {spec!r} does not exist (a plugin is a .py file or a module name)")
        name = "acship_plugin_" + "".join(c if c.isalnum() else "_" for c in path.stem) + f"_{len(_LOADED)}"
        module_spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[name] = module
        try:
            module_spec.loader.exec_module(module)
        except ConfigError:
            sys.modules.pop(name, None)
            raise
        except SystemExit as exc:   # a plugin must not end the run it is imported into
            sys.modules.pop(name, None)
            raise ConfigError(f"plugins: importing {spec!r} called sys.exit({exc.code!r}){_where(exc, spec)}; "
                              "a plugin registers parts and returns") from None
        except Exception as exc:
            sys.modules.pop(name, None)
            raise ConfigError(f"plugins: importing {spec!r} failed{_where(exc, spec)}: {type(exc).__name__}: "
                              f"{exc}") from None
    else:
        try:
            module = importlib.import_module(spec)
        except ImportError as exc:
            raise ConfigError(f"plugins: cannot import module {spec!r} ({exc})") from None
        except SystemExit as exc:
            raise ConfigError(f"plugins: importing module {spec!r} called sys.exit({exc.code!r}); a plugin "
                              "registers parts and returns") from None
    _LOADED[spec] = module
    return module


def load_plugins(specs) -> list:
    """Import every plugin of ``specs`` (a list); the modules."""
    if not isinstance(specs, list):
        raise ConfigError(f"plugins: expected a list of files or module names, got {specs!r}")
    return [load_plugin(s) for s in specs]
