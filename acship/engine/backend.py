"""Which backend runs a config: the eager engine or the fused kernel, decided here only.

The top-level key ``engine`` names it (docs/ENGINE.md):

- ``"eager"``: the engine's :class:`~acship.engine.step.ClosedLoop` in torch, every part built from the
  config (any device, dtype, controller, observer; per-step TensorBoard live).
- ``"fused"``: the whole episode in the compiled kernel (acship.fused): CPU, float64 or float32, TDC or
  AC-TDC over the truth, the learner's ``fast`` closed forms.  Where it cannot run, the run is refused
  with one line naming ``engine`` and the reason.
- ``"auto"``: the kernel where it applies, else the eager engine.  A kernel that cannot be built (no
  compiler, a failed build) gives one warning naming why, and the eager engine runs; so does a config
  whose actuators or sea the kernel does not model (:func:`kernel_supports`).

:func:`choose_backend` is the only function that decides; the runner, run folders, training episodes,
sweeps and the benchmark ask it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

from ..config.checks import register_check
from ..errors import ConfigError

ENGINES = ("auto", "eager", "fused")


@dataclass(frozen=True)
class Backend:
    """The backend chosen for a run: ``name`` 'eager' or 'fused', the loaded kernel (``lib``, fused
    only) and, for the eager engine, why the kernel does not run it (``why``)."""

    name: str
    lib: Any = None
    why: str = ""

    @property
    def fused(self) -> bool:
        """True when the kernel runs the episode."""
        return self.name == "fused"


#: the actuator and sea models the kernel computes (docs/ENGINE.md's step table; cybership2 with its
#: 'pinv' allocation, acship.fused.actuation)
KERNEL_ACTUATORS = ("ideal", "limits", "cybership2")
KERNEL_SEAS = ("paper",)


def kernel_supports(cfg) -> tuple[bool, str]:
    """(True, "") when the kernel models ``cfg``'s actuators and sea (``actuators.kind`` in
    :data:`KERNEL_ACTUATORS`, ``sea.kind`` in :data:`KERNEL_SEAS`, CyberShip II the vessel); else (False, why).
    The one predicate of the world around the ship that the backend choice asks."""
    if cfg.vessel.kind != "cybership2":
        return False, (f"vessel.kind = {cfg.vessel.kind!r} runs on the eager engine (the kernel models CyberShip II, "
                       "vessel.kind = 'cybership2')")
    if cfg.actuators.kind not in KERNEL_ACTUATORS:
        return False, (f"actuators.kind = {cfg.actuators.kind!r} runs on the eager engine (the kernel models "
                       f"{', '.join(repr(a) for a in KERNEL_ACTUATORS)})")
    if cfg.actuators.kind == "cybership2" and cfg.actuators.params.get("allocation", "pinv") != "pinv":
        return False, ("actuators.params.allocation = 'qp' (the OSQP box-constrained QP) runs on the eager engine "
                       "(the kernel allocates with 'pinv')")
    if cfg.sea.kind not in KERNEL_SEAS:
        return False, (f"sea.kind = {cfg.sea.kind!r} runs on the eager engine (the kernel models "
                       f"{', '.join(repr(a) for a in KERNEL_SEAS)})")
    return True, ""


_WARNED_WORLD: set[str] = set()


def kernel_applies(cfg) -> tuple[bool, str]:
    """(True, "") when the fused kernel computes what the eager engine computes for ``cfg``;
    else (False, why).  Static: it does not build the kernel."""
    from .fused_backend import fused_supported

    if cfg.randomise.kind != "none":
        return False, (f"randomise.kind = {cfg.randomise.kind!r} gives every ship its own plant parameters; "
                       "the kernel has one ship model for the batch")
    ok, why = kernel_supports(cfg)
    if not ok:
        return False, why
    if cfg.controller.kind == "actdc" and cfg.controller.learner.implementation == "generic":
        return False, ("controller.learner.implementation = 'generic' (torch.optim + autograd) has no kernel; "
                       "the kernel computes the 'fast' closed forms")
    return fused_supported(cfg)


def _load_kernel(quiet: bool):
    """(lib or None, why): the built kernel; ``quiet``: its build warning is taken as the reason
    instead of being shown."""
    from ..fused.build import build

    if not quiet:
        return build(), "the fused kernel could not be built (see the warning)"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        lib = build()
    why = "; ".join(str(w.message) for w in caught) or "the fused kernel could not be built"
    return lib, why.replace("; the eager fast path runs instead", "")


def choose_backend(cfg, handed_in: str = "") -> Backend:
    """The backend that runs ``cfg`` (module docstring): the one place the choice is made.

    ``handed_in`` names parts a caller built in Python ('a controller', ...): those run on the eager
    engine.  ``engine = "auto"`` with a named learner implementation (``fast``, ``generic``) runs that
    Python learner on the eager engine.  Raises ConfigError (one line naming ``engine``) where
    ``engine = "fused"`` cannot run."""
    want = cfg.engine
    if want == "eager":
        return Backend("eager", why="engine = 'eager'")
    if want == "fused" and handed_in:
        raise ConfigError(f"engine: 'fused' cannot run {handed_in} handed in from Python (the kernel builds "
                          "every part from the config); use engine = 'auto' or 'eager'")
    if handed_in:
        return Backend("eager", why=f"{handed_in} handed in from Python")
    impl = cfg.controller.learner.implementation
    if want == "auto" and impl != "auto":
        return Backend("eager", why=f"controller.learner.implementation = {impl!r} names a Python learner")
    ok, why = kernel_applies(cfg)
    if not ok:
        if want == "fused":
            raise ConfigError(f"engine: 'fused' is not possible here ({why}); use 'auto' or 'eager'")
        if not kernel_supports(cfg)[0] and why not in _WARNED_WORLD:
            _WARNED_WORLD.add(why)
            warnings.warn(f"engine = 'auto': {why}", stacklevel=2)
        return Backend("eager", why=why)
    return _kernel_backend(want)


def _kernel_backend(want: str) -> Backend:
    """The kernel once the config qualifies for it: built, or (``auto``) the eager engine with the
    build's reason, or (``fused``) a one-line refusal."""
    lib, why = _load_kernel(quiet=want == "fused")
    if lib is None:
        if want == "fused":
            raise ConfigError(f"engine: 'fused' cannot run here ({why}); use 'auto' or 'eager'")
        return Backend("eager", why=why)
    return Backend("fused", lib=lib)


def choose_env_backend(cfg, opts) -> Backend:
    """The backend that steps the Gymnasium vector env's ships (acship.rl.core.ShipBatch) for ``cfg``
    and the env options ``opts``: the kernel's per-step entry point (``fused_env_step``) where it
    applies and builds, else the eager engine; ``engine`` decides as for a run (module docstring)."""
    from .fused_env import env_kernel_supported

    want = cfg.engine
    if want == "eager":
        return Backend("eager", why="engine = 'eager'")
    ok, why = env_kernel_supported(cfg, opts)
    if not ok:
        if want == "fused":
            raise ConfigError(f"engine: 'fused' is not possible for the vector env ({why}); use 'auto' or 'eager'")
        return Backend("eager", why=why)
    return _kernel_backend(want)


def runs_eagerly(cfg) -> bool:
    """True when ``cfg`` runs on the eager engine for a reason found in the config alone (no build):
    a sweep's estimate of which cells are slow."""
    if cfg.engine == "eager" or (cfg.engine == "auto" and cfg.controller.learner.implementation != "auto"):
        return True
    return not kernel_applies(cfg)[0]


@register_check("engine")
def _check_engine(cfg) -> None:
    """engine = 'fused' where the config asks for something the kernel lacks: one line at load."""
    if cfg.engine == "fused":
        ok, why = kernel_applies(cfg)
        if not ok:
            raise ConfigError(f"engine: 'fused' is not possible here ({why}); use 'auto' or 'eager'")
