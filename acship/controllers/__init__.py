"""Controllers behind one interface; each is registered by name (STYLE: composition).

A controller is handed, at each control step k, an :class:`Observation` (what
it may see of the ship) and a :class:`Reference` (the path at t_k), and returns
the inertial-frame input U_k (D4) plus a dict of per-ship tensors to record.
"""

from . import actdc as _actdc  # noqa: F401  (registers "actdc")
from . import tdc as _tdc  # noqa: F401  (registers "tdc")
from .base import CONTROLLERS, Controller, Observation, Reference, build_controller, register_controller

__all__ = ["CONTROLLERS", "Controller", "Observation", "Reference", "build_controller",
           "register_controller"]
