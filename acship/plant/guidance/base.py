"""Guidance for underactuated vessels: registries and the waypoint path (Fossen 2021, Ch. 12).

Three kinds of registered part, each batched over ships (leading dimension B) with a frozen ``Params``:

- ``GUIDANCE`` (``guidance.kind``): a path-following law, waypoints -> desired heading psi_d
  (``los``, ``ilos``);
- ``AUTOPILOTS`` (``guidance.autopilot.kind``): heading autopilot, psi_d -> yaw moment N
  (``pid-pole-placement``);
- ``SPEED_CONTROLLERS`` (``guidance.speed.kind``): desired surge speed -> surge force X (``surge-pi``).

The vessel's actuator model turns (X, N) into actuator commands (for the Otter, PVS's allocation to the two
shaft speeds).  :class:`WaypointPath` holds the waypoints shared by the ships and each ship's active leg.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import torch

from ...config.fields import part_params
from ...errors import ConfigError
from ...registry import Registry


class Part(ABC):
    """A guidance part: ``Params`` read from its table, ``reset(batch)`` once per episode."""

    kind = "base"
    Params: type | None = None
    #: the config table that holds this part's parameters (for messages)
    table = "guidance.params"

    def __init__(self, params=None, dtype: torch.dtype = torch.float64, device="cpu", table: str | None = None):
        table = table or self.table   # the config key messages name (a controller's params nest the tables)
        self.params = part_params(type(self), params, table, table.rsplit('.', 1)[0])
        self.dtype, self.device = dtype, torch.device(device)

    @abstractmethod
    def reset(self, batch: int) -> None:
        """Start an episode of ``batch`` ships (zero the part's states)."""

    def start(self, psi: torch.Tensor) -> None:
        """Told the ships' initial headings psi: (B,) after ``reset`` (a part with a reference model starts it
        there); the default does nothing."""


class GuidanceLaw(Part):
    """Waypoints -> desired heading."""

    @abstractmethod
    def heading(self, path: "WaypointPath", xy: torch.Tensor, h: float) -> tuple[torch.Tensor, dict]:
        """(psi_d: (B,), {'y_e', 'x_e', 'pi_p': (B,)}) at positions xy: (B, 2); advances internal states by h."""


GUIDANCE = Registry("guidance", "guidance.kind", GuidanceLaw)
AUTOPILOTS = Registry("heading_autopilot", "guidance.autopilot.kind", Part)
SPEED_CONTROLLERS = Registry("speed_controller", "guidance.speed.kind", Part)


class WaypointPath:
    """Straight legs between waypoints (K, 2) in NED, shared by B ships, each with its own active leg.

    Leg i runs from waypoint i to i + 1; ship b is on leg ``index[b]``.  After the last waypoint the last leg's
    line is followed on (its bearing held, as MSS's ``ILOSpsi``).  Switching (Fossen 2021, Ch. 12):

    - 'circle': to the next leg when the ship is inside the circle of acceptance of radius R around the leg's
      end, (x_{i+1} - x)^2 + (y_{i+1} - y)^2 <= R^2;
    - 'along-track': when the along-track distance left, d_i - x_e, is below R (MSS ``ILOSpsi``)."""

    SWITCHING = ("circle", "along-track")

    def __init__(self, waypoints, batch: int, radius: float, switching: str = "circle",
                 dtype: torch.dtype = torch.float64, device="cpu"):
        wp = torch.as_tensor(waypoints, dtype=dtype, device=device)
        if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 2:
            raise ConfigError(f"guidance.waypoints: expected a list of at least 2 [x, y] points, got shape "
                              f"{tuple(wp.shape)}")
        seg = wp[1:] - wp[:-1]
        length = seg.norm(dim=-1)
        if not torch.isfinite(wp).all() or bool((length == 0).any()):
            raise ConfigError("guidance.waypoints: points must be finite and consecutive points distinct")
        if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
            raise ConfigError(f"guidance.radius: {radius!r} is out of range; allowed (0.0, inf]")
        if radius >= float(length.min()):
            raise ConfigError(f"guidance.radius: {radius!r} must be below the shortest leg, {float(length.min())!r} m")
        if switching not in self.SWITCHING:
            raise ConfigError(f"guidance.switching: {switching!r} is not allowed; allowed values: "
                              + ", ".join(repr(s) for s in self.SWITCHING))
        self.wp, self.radius, self.switching = wp, float(radius), switching
        self.pi_p = torch.atan2(seg[:, 1], seg[:, 0])   # path-tangential angle of each leg
        self.length = length
        self.last = wp.shape[0] - 1
        self.index = torch.zeros(batch, dtype=torch.long, device=device)   # active leg; == last: path done

    def errors(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x_e, y_e, pi_p): (B,) each, along- and cross-track error on the active leg (Fossen 2021, Ch. 12):

            [x_e, y_e]^T = R(pi_p)^T ([x, y]^T - [x_i, y_i]^T)."""
        leg = self.index.clamp(max=self.last - 1)
        start, pi_p = self.wp[leg], self.pi_p[leg]
        c, s = torch.cos(pi_p), torch.sin(pi_p)
        dx, dy = xy[:, 0] - start[:, 0], xy[:, 1] - start[:, 1]
        return c * dx + s * dy, -s * dx + c * dy, pi_p

    def advance(self, xy: torch.Tensor, x_e: torch.Tensor) -> None:
        """Switch each ship whose switching criterion holds to its next leg (no host sync)."""
        leg = self.index.clamp(max=self.last - 1)
        if self.switching == "circle":
            hit = (self.wp[leg + 1] - xy).pow(2).sum(-1) <= self.radius ** 2
        else:
            hit = self.length[leg] - x_e < self.radius
        self.index = torch.where(hit & (self.index < self.last), self.index + 1, self.index)

    @property
    def done(self) -> torch.Tensor:
        """(B,) bool: the ship has passed the last waypoint's switching test."""
        return self.index >= self.last
