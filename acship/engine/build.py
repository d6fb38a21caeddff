"""One builder from a config to the parts of a run (STYLE: composition over configuration).

:func:`build_parts` turns a validated :class:`~acship.config.RunConfig` into a
:class:`Parts`: the plant, the disturbance factory, the reference path, the
controller and the observer.  The runner (:mod:`acship.engine.runner`) is handed
the parts and knows none of their insides.  Global torch state (the number of
intra-op threads) is set only inside :func:`torch_threads`, which restores it.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Callable

import torch

from ..control.base import Controller, build_controller
from ..errors import ConfigError
from ..estimation import build_observer
from ..estimation.base import Observer
from ..plant.cybership2 import CyberShip2, ShipParams
from ..plant.disturbance import Disturbance
from ..plant.paths import Path, build_path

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
    is called once per episode (a study may share or reshape the noise across ships)."""

    params: ShipParams
    plant: CyberShip2
    disturbance: Callable[..., Any]
    path: Path
    controller: Controller
    observer: Observer
    dtype: torch.dtype
    device: torch.device


def build_parts(cfg, controller: Controller | None = None, observer: Observer | None = None,
                disturbance=None) -> Parts:
    """The parts of a run of ``cfg``; any part given is used as it is."""
    dtype = DTYPES[cfg.dtype]
    device = resolve_device(cfg.device)
    params = ShipParams.from_config(cfg.plant, dtype, device)
    plant = CyberShip2(params, cfg.disturbance.frame, cfg.sim.substeps)
    path = build_path(cfg.path)
    if controller is None:
        controller = build_controller(cfg, params, cfg.seed)
    if observer is None:
        observer = build_observer(cfg, params)
    return Parts(params, plant, disturbance or Disturbance, path, controller, observer, dtype, device)
