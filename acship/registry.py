"""One generic registry of named classes (leaf layer: imports nothing of acship).

Every pluggable part (controllers, reference paths, observers, sensors,
learner layer rules, critic targets, step rules, learner implementations,
disturbance frames) is a :class:`Registry` created next to its base class.
Config validation asks the registry for the allowed names, so no choice list
is kept by hand anywhere:

    CONTROLLERS = Registry("controller", "controller.kind")

    @CONTROLLERS.register("pid")
    class PID(Controller): ...

Every registry is also listed in :data:`REGISTRIES` by name, which is how the
config layer finds the names without importing the layers above it.

A registered class may declare ``Params``, a dataclass of
:func:`acship.config.fields.opt` fields read from its section's ``params``
table (the registry's ``params_key``) by the one parser,
:func:`acship.config.fields.parse_params`.  Every part is registered the same
way: the registry's ``register`` decorator on the class (``register_controller``,
``register_sensor``, ... are that decorator under the name the API exports).
"""

from __future__ import annotations

from typing import Callable, Iterator, TypeVar

from .errors import ConfigError

T = TypeVar("T")

#: registry name -> Registry (filled as the registries are created)
REGISTRIES: dict[str, "Registry"] = {}


class Registry:
    """Named classes of one kind.  ``key`` is the config key that picks one (for messages)."""

    def __init__(self, name: str, key: str = "", base: type | None = None, params: str = "", what: str = ""):
        if name in REGISTRIES:
            raise ValueError(f"a registry named {name!r} exists already")
        self.name, self.key, self.base = name, key or name, base
        #: the config table an entry's ``Params`` are read from (``controller.kind`` -> ``controller.params``)
        self.params_key = params or (self.key[:-len(".kind")] + ".params" if self.key.endswith(".kind")
                                     else self.key.rsplit(".", 1)[0] + ".params")
        #: the kind of part in messages (``controller 'pid'``, ``sea model 'waves'``)
        self.what = what or name.replace("_", " ")
        self._items: dict[str, type] = {}
        self._lazy: dict[str, str] = {}   # name -> module that registers it when imported
        REGISTRIES[name] = self

    def register_lazy(self, name: str, module: str) -> None:
        """Name ``name`` now, import ``module`` (which registers it) only when it is first looked up:
        an optional part (a trained SB3 policy) is allowed in configs without importing its extra."""
        if name not in self._items:
            self._lazy[name] = module

    def _resolve(self, name: str) -> None:
        module = self._lazy.get(name)
        if module is not None and name not in self._items:
            import importlib

            importlib.import_module(module)

    def register(self, name: str, *, replace: bool = False) -> Callable[[T], T]:
        """Class decorator: register under ``name`` (sets ``cls.kind``, the config's word for it).  A second class under
        the same name is an error unless ``replace`` (a plugin may shadow a built-in on purpose)."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"{self.name} registry: a name must be a non-empty string, got {name!r}")

        def deco(cls):
            if self.base is not None and isinstance(cls, type) and not issubclass(cls, self.base):
                raise TypeError(f"{self.name} {name!r}: {cls.__name__} must subclass {self.base.__name__}")
            old = self._items.get(name)
            if old is not None and old is not cls and not replace and _qualname(old) != _qualname(cls):
                raise ValueError(f"{self.name} {name!r} is registered already (by {_qualname(old)}); "
                                 "pass replace=True to shadow it")
            self._items[name] = cls
            try:
                cls.kind = name
            except (AttributeError, TypeError):  # pragma: no cover - a function, say
                pass
            return cls
        return deco

    def get(self, name: str):
        """The class registered as ``name``; a :class:`ConfigError` naming the key and the allowed
        names otherwise."""
        try:
            if name in self._lazy:
                self._resolve(name)
            return self._items[name]
        except (KeyError, TypeError):
            raise ConfigError(f"{self.key}: {name!r} is not allowed; allowed values: "
                              + ", ".join(repr(k) for k in self._items)) from None

    def names(self) -> tuple[str, ...]:
        """Every allowed name, the lazily registered ones included (last, in the order they were named, whether
        imported yet or not: the order does not depend on what ran before)."""
        return tuple(n for n in self._items if n not in self._lazy) + tuple(self._lazy)

    def builtin_names(self) -> tuple[str, ...]:
        """The names acship itself registers (not a plugin's): what the generated docs list."""
        return (tuple(n for n, c in self._items.items()
                      if n not in self._lazy and getattr(c, "__module__", "").startswith("acship."))
                + tuple(n for n, m in self._lazy.items() if m.startswith("acship.")))

    def __contains__(self, name) -> bool:
        return name in self._items or name in self._lazy

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def __getitem__(self, name: str):
        return self.get(name)

    def items(self):
        """(name, class) pairs; a lazily registered part is imported here."""
        for name in list(self._lazy):
            self._resolve(name)
        return self._items.items()

    def __repr__(self) -> str:
        return f"Registry({self.name!r}: {', '.join(self._items)})"


def _qualname(cls) -> str:
    return f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', cls)}"


def registry(name: str) -> Registry:
    """The registry called ``name`` (for the config layer, which must not import the layers above)."""
    try:
        return REGISTRIES[name]
    except KeyError:
        raise ConfigError(f"no registry named {name!r}; known: {', '.join(REGISTRIES)}") from None
