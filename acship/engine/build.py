"""One builder from a config to the parts of a run (STYLE: composition over configuration).

:func:`build_parts` turns a validated :class:`~acship.config.RunConfig` into a
:class:`Parts`: the plant, the disturbance factory, the reference path, the
controller, the observer, and the actuator and sea models (``actuators``, ``sea``; None where
they are the defaults, ``ideal`` and ``paper``, so that a default run takes exactly the path it
took without them).  The runner (:mod:`acship.engine.runner`) is handed
the parts and knows none of their insides.  Global torch state (the number of
intra-op threads) is set only inside :func:`torch_threads`, which restores it.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Callable

import torch

from ..config.checks import register_check
from ..control.base import Controller, build_controller
from ..errors import ConfigError
from ..estimation import build_observer
from ..estimation.base import Observer
from ..plant.actuators import ACTUATORS, Actuator
from ..plant.cybership2 import CyberShip2, ShipParams
from ..plant.disturbance import Disturbance
from ..plant.paths import Path, build_path
from ..plant.randomise import randomised, randomised_plant
from ..plant.sea import SEA_MODELS, SeaModel
from ..plant.vessels import VESSELS, build_vessel, require_full_actuation
from ..plant.vessels.plant import VesselPlant, nominal_params

DTYPES = {"float64": torch.float64, "float32": torch.float32}


def resolve_device(name: str) -> torch.device:
    """The torch device ``name`` names; a ConfigError when CUDA is asked for and absent."""
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device: 'cuda' was asked for but torch sees no CUDA device; allowed here: 'cpu'")
    return torch.device(name)


def cpu_threads(cfg) -> int:
    """torch intra-op threads of an eager run of ``cfg``: ``cfg.threads``, one for 0 (the default:
    the eager runner is fastest on one thread), and 0 (leave torch's setting) on CUDA."""
    if cfg.device != "cpu":
        return 0
    return cfg.threads if cfg.threads > 0 else 1


@contextlib.contextmanager
def torch_threads(n: int):
    """torch intra-op threads = n inside the block (0: leave torch's default), restored after."""
    prev = torch.get_num_threads()
    if n > 0 and n != prev:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != prev:
            torch.set_num_threads(prev)


@dataclass
class Parts:
    """Everything a run is made of.  ``disturbance(dcfg, T, h, B, seed, dtype, device, episode)``
    is called once per episode (a study may share or reshape the noise across ships).  ``actuator`` and
    ``sea``: the models of ``[actuators]`` and ``[sea]``, or None for the defaults (``ideal``, ``paper``)."""

    params: ShipParams
    plant: CyberShip2
    disturbance: Callable[..., Any]
    path: Path
    controller: Controller
    observer: Observer
    dtype: torch.dtype
    device: torch.device
    actuator: Actuator | None = None
    sea: SeaModel | None = None


def build_actuator(cfg, vessel=None) -> Actuator | None:
    """The actuator model of ``cfg.actuators``, or None for ``ideal`` (the engine's exact path); ``vessel``: the
    run's vessel where it is not CyberShip II (``actuators.kind = "vessel"`` drives its own actuators)."""
    if cfg.actuators.kind == "ideal":
        return None
    if cfg.actuators.kind == "vessel":
        return ACTUATORS.get("vessel")(cfg.actuators.params, vessel=vessel)
    return ACTUATORS.get(cfg.actuators.kind)(cfg.actuators.params)


def build_sea(cfg) -> SeaModel | None:
    """The sea model of ``cfg.sea``, or None for ``paper`` (nothing beyond ``[disturbance]``)."""
    if cfg.sea.kind == "paper":
        return None
    cls = SEA_MODELS.get(cfg.sea.kind)
    return cls(cls.parse(cfg.sea.params, "sea.params"), vessel=cfg.vessel.kind)


def world_is_default(cfg) -> bool:
    """True when ``cfg`` has the ideal actuators and the paper's sea (the engine's exact default path)."""
    return cfg.actuators.kind == "ideal" and cfg.sea.kind == "paper"


def build_parts(cfg, controller: Controller | None = None, observer: Observer | None = None,
                disturbance=None) -> Parts:
    """The parts of a run of ``cfg``; any part given is used as it is."""
    dtype = DTYPES[cfg.dtype]
    device = resolve_device(cfg.device)
    if cfg.vessel.kind != "cybership2":
        return _vessel_parts(cfg, controller, observer, disturbance, dtype, device)
    params = ShipParams.from_config(cfg.plant, dtype, device)
    plant = CyberShip2(params, cfg.disturbance, cfg.sim.substeps)
    actuator = build_actuator(cfg)
    if randomised(cfg):   # per-ship parameters, drawn as each episode starts (docs/RANDOMISATION.md)
        plant = randomised_plant(cfg, params, actuator)
    path = build_path(cfg.path)
    if controller is None:
        controller = build_controller(cfg, params, cfg.seed)
    if observer is None:
        observer = build_observer(cfg, params)
    return Parts(params, plant, disturbance or Disturbance, path, controller, observer, dtype, device,
                 actuator, build_sea(cfg))


def vessel_plant(cfg, dtype, device) -> tuple[Any, ShipParams, VesselPlant]:
    """(vessel, nominal planar model, plant) of ``cfg.vessel`` where it is not CyberShip II: the registered vessel,
    ``nominal_params`` of it for a controller's model, and :class:`VesselPlant` stepping it ``cfg.sim.substeps``
    times per control step (shared by the runner's parts and the Gymnasium envs' batch)."""
    vessel = build_vessel(cfg.vessel.kind, cfg.vessel.params, dtype, device)
    return vessel, nominal_params(vessel), VesselPlant(vessel, cfg.sim.substeps)


def _vessel_parts(cfg, controller, observer, disturbance, dtype, device) -> Parts:
    """The parts of a run on a vessel other than CyberShip II (acship.plant.vessels.plant): the vessel as the plant,
    its nominal planar model for the controller and observer (``nominal_params``), its actuators."""
    vessel, params, plant = vessel_plant(cfg, dtype, device)
    if controller is None:
        controller = build_controller(cfg, params, cfg.seed)
    if observer is None:
        observer = build_observer(cfg, params)
    return Parts(params, plant, disturbance or Disturbance, build_path(cfg.path), controller, observer, dtype,
                 device, build_actuator(cfg, vessel), build_sea(cfg))


#: the vessels the closed-loop engine steps: CyberShip II's plant of eq. 1 (D1-D6) and the registered vessels
#: with their own integrators (acship.plant.vessels.plant.VesselPlant)
ENGINE_VESSELS = ("cybership2", "otter", "supply")
#: on a vessel other than CyberShip II: the actuator and sea models the engine runs there
VESSEL_ACTUATORS = ("ideal", "limits", "vessel")
VESSEL_SEAS = ("paper", "current", "wind", "waves", "composite")


@register_check("actuators-sea-vessel")
def _check_world(cfg) -> None:
    """``[actuators]``, ``[sea]`` and ``[vessel]`` at load: each kind registered, each params table parsed by
    the model's own Params (one line naming the key), a controller that needs full actuation on a fully
    actuated vessel, and a vessel the engine steps."""
    ACTUATORS.get(cfg.actuators.kind).parse(cfg.actuators.params, "actuators.params")
    if cfg.actuators.kind == "cybership2" and cfg.actuators.params.get("allocation") == "qp":
        from ..plant.actuators.allocation import _osqp

        _osqp()
    if cfg.sea.kind == "paper":
        if cfg.sea.params:
            raise ConfigError(f"unknown key 'sea.params.{next(iter(cfg.sea.params))}' for sea model 'paper', "
                              "which takes its settings from [disturbance]")
    else:
        _check_sea(cfg)
    cls = VESSELS.get(cfg.vessel.kind)
    from ..control.base import CONTROLLERS

    if getattr(CONTROLLERS.get(cfg.controller.kind), "needs_full_actuation", True):
        require_full_actuation(cfg.vessel.kind, cfg.controller.kind)
    if cfg.vessel.kind not in ENGINE_VESSELS:
        raise ConfigError(f"vessel.kind: {cfg.vessel.kind!r} ({cls.__name__}) is a registered vessel model, but the "
                          "closed-loop engine does not step it; allowed here: "
                          + ", ".join(repr(v) for v in ENGINE_VESSELS))
    if cfg.vessel.kind == "cybership2":
        if cfg.vessel.params:
            raise ConfigError(f"unknown key 'vessel.params.{next(iter(cfg.vessel.params))}' for vessel 'cybership2' "
                              "in the engine, whose parameters are the [plant] section's (plant.inertia, ...)")
        if cfg.actuators.kind == "vessel":
            raise ConfigError("actuators.kind: 'vessel' drives a vessel's own actuator model, and vessel.kind = "
                              "'cybership2' has none in the engine; use 'cybership2' (its propellers, rudders and "
                              "bow thruster), 'limits' or 'ideal'")
        return
    _check_other_vessel(cfg, cls)


def _sea_parts(kind: str, params, key: str):
    """(key, kind, params) of a sea model and, for a composite, of each of its parts (parsed, keys named)."""
    if kind != "composite":
        return [(key, kind, params)]
    out = []
    for i, part in enumerate(params.parts):
        k = f"{key}.parts[{i}].params"
        out.append((k, part["kind"], SEA_MODELS.get(part["kind"]).parse(part.get("params", {}), k)))
    return out


def _check_sea(cfg) -> None:
    """``[sea]`` at load (docs/SEA.md): the params parsed by the model's Params; a wind model's geometry resolved
    for ``vessel.kind`` (the vessel's own where ``sea.params`` leaves it out, acship.plant.sea.wind.VESSEL_WIND);
    waves on a vessel other than CyberShip II with Hs > 0 need the vessel's wave loads (``gain``, no default)."""
    vessel = cfg.vessel.kind
    params = SEA_MODELS.get(cfg.sea.kind).parse(cfg.sea.params, "sea.params")
    for key, kind, p in _sea_parts(cfg.sea.kind, params, "sea.params"):
        if kind == "wind":
            p.for_vessel(vessel, key)
        elif kind == "waves" and vessel != "cybership2" and p.Hs > 0 and not any(p.gain):
            raise ConfigError(f"{key}.gain: all zero with Hs = {p.Hs!r} > 0 on vessel.kind = {vessel!r}, so the "
                              "waves would exert no force; give the vessel's first-order wave load per metre of "
                              "elevation [N/m, N/m, N m/m] (no default for it: docs/SEA.md), or Hs = 0")


def _check_other_vessel(cfg, cls) -> None:
    """A run on a vessel other than CyberShip II: its params, and only the parts the engine runs there."""
    from ..plant.vessels import parse_params

    kind = cfg.vessel.kind
    if cls.Params is not None:
        parse_params(cls.Params, cfg.vessel.params, "vessel.params", f"vessel {kind!r}")
    if cfg.actuators.kind not in VESSEL_ACTUATORS:
        raise ConfigError(f"actuators.kind: {cfg.actuators.kind!r} is CyberShip II's actuator model; allowed for "
                          f"vessel.kind = {kind!r}: " + ", ".join(repr(a) for a in VESSEL_ACTUATORS))
    if cfg.sea.kind not in VESSEL_SEAS:
        raise ConfigError(f"sea.kind: {cfg.sea.kind!r} is not modelled on a vessel other than CyberShip II; allowed "
                          f"for vessel.kind = {kind!r}: " + ", ".join(repr(a) for a in VESSEL_SEAS))
    d = cfg.disturbance
    for key in ("deterministic_windows", "stochastic_windows"):
        if getattr(d, key):
            raise ConfigError(f"disturbance.{key}: the paper's disturbance (eq. 53, D7-D9) is CyberShip II's; for "
                              f"vessel.kind = {kind!r} leave it empty (allowed: []) and use [sea] (current, wind, "
                              "waves, composite)")
    if cfg.randomise.kind != "none":
        raise ConfigError(f"randomise.kind: {cfg.randomise.kind!r} draws CyberShip II's parameters; allowed for "
                          f"vessel.kind = {kind!r}: 'none'")
    if cfg.estimator.kind != "none":
        raise ConfigError(f"estimator.kind: {cfg.estimator.kind!r} models CyberShip II; allowed for vessel.kind = "
                          f"{kind!r}: 'none'")
