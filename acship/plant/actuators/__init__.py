"""Actuators between controller and plant, and thrust allocation (registry ``actuators.kind``).

- :mod:`base`: the :class:`Actuator` interface the engine calls and the :data:`ACTUATORS` registry;
- :mod:`ideal`: tau applied exactly (the default, bit-identical to a run without actuators);
- :mod:`limits`: per-axis saturation, rate limit and an exact first-order lag;
- :mod:`cybership2`: CyberShip II's propellers, rudders and bow thruster (Skjetne et al. 2004);
- :mod:`vessel`: the vessel's own actuator model (the Otter's propellers, the supply vessel's thrusters);
- :mod:`allocation`: weighted pseudo-inverse and box-constrained QP allocation (Fossen 2021 Sec. 11.2).
"""

from . import cybership2, ideal, limits, vessel  # noqa: F401  (registers the models)
from .allocation import BoxQP, allocate_box_qp, allocate_unconstrained, pseudo_inverse
from .base import ACTUATORS, Actuator, build_actuator

__all__ = ["ACTUATORS", "Actuator", "BoxQP", "allocate_box_qp", "allocate_unconstrained", "build_actuator",
           "pseudo_inverse"]
