"""Learner implementations, a registry: the generic torch.optim + autograd path and the solvers
beside it (the closed-form ``fast`` path), each saying which rules it supports.

``controller.learner.implementation = "auto"`` takes the registered implementation with the
highest ``speed_rank`` that supports the config's rule (and device); a named one must support
it, which :func:`_check_implementation` checks at config load.  An implementation's settings, if any,
are its ``Params`` dataclass, read from ``controller.learner.params.implementation`` by the one parser
(:func:`acship.config.fields.entry_params`) and checked at load; the built-in ones take none.
"""

from __future__ import annotations

from ..config.checks import register_check
from ..config.fields import entry_params
from ..errors import ConfigError
from ..registry import Registry

LEARNERS = Registry("learner_implementation", "controller.learner.implementation",
                    params="controller.learner.params.implementation", what="learner implementation")


def register_learner(name: str, *, replace: bool = False):
    """Class decorator: a learner implementation.  The class has ``speed_rank`` (higher: preferred
    by ``auto``) and a classmethod ``supports(lc, device="cpu") -> (ok, why)``."""
    return LEARNERS.register(name, replace=replace)


def choose_implementation(lc, device="cpu") -> str:
    """The implementation a config gets: the named one, or under ``auto`` the fastest that supports it."""
    if lc.implementation != "auto":
        return lc.implementation
    ranked = sorted(LEARNERS.items(), key=lambda kv: -getattr(kv[1], "speed_rank", 0))
    for name, cls in ranked:
        if cls.supports(lc, device)[0]:
            return name
    raise ConfigError("controller.learner.implementation: no registered implementation supports this rule")


def implementation_params(lc, name: str | None = None, device="cpu"):
    """The ``Params`` of implementation ``name`` (default: the one ``lc`` gets on ``device``) from
    ``controller.learner.params.implementation``, each key checked (one-line ConfigError naming it)."""
    name = name or choose_implementation(lc, device)
    return entry_params(LEARNERS, name, (lc.params or {}).get("implementation"))


def build_learner(lc, batch, seed, dtype, device):
    """The learner for ``controller.learner`` (B ships' actors and critics, per-ship weights)."""
    cls = LEARNERS.get(choose_implementation(lc, getattr(device, "type", str(device))))
    return cls(lc, batch, seed, dtype, device)


@register_check("learner_implementation")
def _check_implementation(cfg) -> None:
    lc = cfg.controller.learner
    implementation_params(lc, device=cfg.device)
    if lc.implementation == "auto":
        return
    ok, why = LEARNERS.get(lc.implementation).supports(lc, cfg.device)
    if not ok:
        raise ConfigError(f"controller.learner.implementation: {lc.implementation!r} is not possible here "
                          f"({why}); use 'auto' or 'generic'")
