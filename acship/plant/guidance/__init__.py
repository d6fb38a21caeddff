"""Guidance for underactuated vessels (Fossen 2021, Ch. 12): LOS / ILOS over waypoints, a heading autopilot and a
surge-speed controller, as registered parts, batched over ships; see docs/GUIDANCE.md."""

from .autopilot import HeadingPID, SurgePI
from .base import AUTOPILOTS, GUIDANCE, SPEED_CONTROLLERS, GuidanceLaw, Part, WaypointPath
from .heading import FixedHeading
from .los import ILOS, LOS
from .pilot import follow_path

__all__ = ["AUTOPILOTS", "GUIDANCE", "SPEED_CONTROLLERS", "FixedHeading", "GuidanceLaw", "HeadingPID", "ILOS", "LOS",
           "Part", "SurgePI", "WaypointPath", "follow_path"]
