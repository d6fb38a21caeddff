"""The ship and its world: CyberShip II (D1-D6), the disturbance (D5, D7-D9), reference paths (D10).

- :mod:`gnc`: the shared GNC helpers: ``ssa``/``wrap_angle`` (D15), R(psi) and its use;
- :mod:`frames`: how Gamma enters the plant (D5), a registry;
- :mod:`cybership2`: parameters, eq. 1 and its RK4 step, batched over ships;
- :mod:`disturbance`: Gamma = Gamma_bar + Gamma_tilde per ship, seeded (D7-D9);
- :mod:`paths`: registered reference paths with analytic derivatives (D10);
- :mod:`actuators`: actuator models and thrust allocation (docs/ACTUATORS.md), a registry;
- :mod:`sea`: current, wind, waves and the paper's disturbance as sea models (docs/SEA.md), a registry.
"""

from . import actuators, guidance, randomise, sea, vessels  # noqa: F401  (their registries)
from .cybership2 import CyberShip2, ShipParams, derivative, rk4_step
from .disturbance import Disturbance
from .frames import FRAMES, DisturbanceFrame, build_frame
from .gnc import body_to_inertial, inertial_to_body, rotation, ssa, wrap_angle
from .paths import PATHS, Path, build_path, register_path

__all__ = ["CyberShip2", "Disturbance", "DisturbanceFrame", "FRAMES", "PATHS", "Path", "ShipParams",
           "body_to_inertial", "build_frame", "build_path", "derivative", "inertial_to_body", "register_path",
           "rk4_step", "rotation", "ssa", "wrap_angle"]
