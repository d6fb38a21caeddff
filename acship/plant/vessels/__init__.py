"""Vessels: a registry of ship models behind one interface (:class:`Vessel`), batched over ships.

- ``cybership2``: CyberShip II, 3 DOF, fully actuated (the paper's model, both presets);
- ``otter``: Maritime Robotics' Otter USV, 6 DOF, two propellers, underactuated (PVS ``otter.py``);
- ``supply``: an offshore supply vessel, 3-DOF DP model, six thrusters, fully actuated (PVS ``supply.py``).

A run picks one with ``[vessel] kind = "..."`` and ``[vessel.params]``; see docs/VESSELS.md.
"""

from .base import (
                   VESSELS,
                   Actuation,
                   ActuatorModel,
                   Vessel,
                   build_vessel,
                   parse_params,
                   register_vessel,
                   require_full_actuation,
                   rk4,
                   step_actuated,
)
from .cybership2 import CyberShip2Vessel
from .kinematics import current_in_body
from .otter import Otter, OtterPropellers
from .supply import Supply, SupplyThrusters

__all__ = ["VESSELS", "Actuation", "ActuatorModel", "CyberShip2Vessel", "Otter", "OtterPropellers", "Supply",
           "SupplyThrusters", "Vessel", "build_vessel", "current_in_body", "parse_params", "register_vessel",
           "require_full_actuation", "rk4", "step_actuated"]
