"""Controllers behind one interface (:class:`Controller`, an ABC), each registered by name.

- :mod:`base`: Controller, Observation, Reference, the registry and ``register_controller``;
- :mod:`tdc`: time-delay control (eq. 5-19, D12-D16);
- :mod:`actdc`: AC-TDC, U = u_TDC + G u_AC (eq. 23, D17) with the HDP learner of :mod:`acship.learning`.
"""

from . import actdc as _actdc  # noqa: F401  (registers "actdc")
from . import tdc as _tdc  # noqa: F401  (registers "tdc")
from .base import CONTROLLERS, Controller, Observation, Reference, build_controller, register_controller

__all__ = ["CONTROLLERS", "Controller", "Observation", "Reference", "build_controller",
           "register_controller"]
