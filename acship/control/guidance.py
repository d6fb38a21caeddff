"""Path following for an underactuated vessel (the built-in ``controller.kind = "guidance"``).

Guidance, a heading autopilot and a surge-speed controller (acship.plant.guidance; Fossen 2021, Ch. 12 and 15),
composed as PVS's Otter composes them, batched over ships.  Per control step k, for the measured heading psi,
yaw rate r and surge speed u:

    psi_d = guidance(waypoints, x, y)                 LOS, ILOS (Fossen 2021 Ch. 12) or a fixed heading
    N     = autopilot(psi, r, psi_d)                  PID by pole placement with a reference model (PVS)
    X     = speed(u)                                  feed-forward plus PI on the surge-speed error
    U     = R(psi) (X, 0, N)                          the inertial demand of D4: no force in sway

so the engine's actuators see the body demand (X, 0, N) (D4): with ``actuators.kind = "vessel"`` it is allocated
to the vessel's own actuators (for the Otter PVS's ``controlAllocation`` to the two shaft speeds).  The reference
path of ``[path]`` is not followed (it sets the initial state and the recorded ``eta_d``); the waypoints are this
controller's.  The velocity is the measured one (``controller.velocity = "measured"``: nu as the observer gives
it) or, by default, D13's backward difference of eta turned into the body frame, nu = R(psi)^T eta_dot.

The controller needs no force in sway (``needs_full_actuation = False``): it runs on an underactuated vessel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..config.fields import opt
from ..errors import ConfigError
from ..plant.frames import rotate_to_body
from ..plant.gnc import body_to_inertial
from ..plant.guidance import AUTOPILOTS, GUIDANCE, SPEED_CONTROLLERS, WaypointPath
from .base import Controller, register_controller

KEY = "controller.params"


@register_controller("guidance")
class GuidanceController(Controller):
    """Guidance + heading autopilot + surge-speed control (module docstring); states per ship (B,)."""

    needs_full_actuation = False

    @dataclass(frozen=True)
    class Params:
        """The parts (registered names) with their own tables, and the waypoint path."""

        guidance: str = opt("ilos", "Guidance law (acship.plant.guidance.GUIDANCE): 'los', 'ilos', 'fixed-heading'.")
        guidance_params: dict = opt({}, "The guidance law's Params (los: lookahead; ilos: lookahead, kappa, "
                                    "reset_on_switch; fixed-heading: heading_deg).")
        waypoints: list = field(default_factory=lambda: [[0.0, 0.0], [100.0, 0.0]],
                                metadata=dict(doc="Waypoints [[x, y], ...] in NED (m), at least two."))
        radius: float = opt(5.0, "Circle of acceptance / along-track switching distance R (m).", lo=0.0,
                            lo_open=True)
        switching: str = opt("circle", "Leg switching: 'circle' or 'along-track' (Fossen 2021 Ch. 12).",
                             choices=WaypointPath.SWITCHING)
        autopilot: str = opt("pid-pole-placement", "Heading autopilot (acship.plant.guidance.AUTOPILOTS).")
        autopilot_params: dict = opt({}, "The autopilot's Params (pid-pole-placement: m, T, wn, zeta, wn_d, ...).")
        speed: str = opt("surge-pi", "Surge-speed controller (acship.plant.guidance.SPEED_CONTROLLERS).")
        speed_params: dict = opt({}, "The speed controller's Params (surge-pi: u_d, X_0, d_u, kp, ki, X_max).")

    record_fields = {"psi_d": (), "y_e": (), "x_e": (), "leg": (), "tau_guidance": (3,)}
    tensorboard_scalars = {"y_e": "control", "psi_d": "control"}

    def __init__(self, params=None, h: float = 0.02, velocity: str = "difference"):
        self.p, self.h, self.velocity = params or self.Params(), h, velocity
        self._parts(torch.float64, "cpu")        # every name and table checked at construction

    def _parts(self, dtype, device):
        p = self.p
        regs = ((GUIDANCE, "guidance", p.guidance), (AUTOPILOTS, "autopilot", p.autopilot),
                (SPEED_CONTROLLERS, "speed", p.speed))
        parts = []
        for reg, key, name in regs:
            if name not in reg.names():
                raise ConfigError(f"{KEY}.{key}: {name!r} is not registered; allowed: "
                                  + ", ".join(repr(n) for n in reg.names()))
            parts.append(reg.get(name)(getattr(p, f"{key}_params"), dtype=dtype, device=device,
                                       table=f"{KEY}.{key}_params"))
        self.law, self.autopilot, self.speed = parts
        self.path = self._path(1, dtype, device)

    def _path(self, batch, dtype, device) -> WaypointPath:
        try:
            return WaypointPath(self.p.waypoints, batch, self.p.radius, self.p.switching, dtype, device)
        except ConfigError as exc:   # name the key as this controller's
            raise ConfigError(str(exc).replace("guidance.", f"{KEY}.", 1)) from None
        except (TypeError, ValueError):
            raise ConfigError(f"{KEY}.waypoints: expected a list of [x, y] number pairs, got "
                              f"{self.p.waypoints!r}") from None

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: its Params, the step h and the velocity source (D13)."""
        return cls(cls.parse_params(cfg.controller.params), cfg.sim.dt, cfg.controller.velocity)

    @classmethod
    def check_config(cls, cfg) -> None:
        """Params, part names, part tables and the waypoints checked at load (one line each)."""
        cls(cls.parse_params(cfg.controller.params), cfg.sim.dt, cfg.controller.velocity)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: every ship on the first leg, the parts' states zero."""
        self._parts(dtype, device)
        self.path = self._path(batch, dtype, device)
        for part in (self.law, self.autopilot, self.speed):
            part.reset(batch)
        self._started = False
        self.eta_prev = None
        z = torch.zeros(batch, dtype=dtype, device=device)
        self._ye_sq, self._ye_max, self._n = z, z.clone(), 0

    def body_velocity(self, obs) -> torch.Tensor:
        """nu: (B, 3), measured (``velocity = "measured"``) or from D13's backward difference (D14's start-up)."""
        if self.velocity == "measured" or obs.velocity_estimated:
            if obs.nu is None:
                raise ValueError("controller.velocity = 'measured' needs a velocity measurement or estimate")
            return obs.nu
        eta = obs.eta
        eta_dot = torch.zeros_like(eta) if self.eta_prev is None else (eta - self.eta_prev) / self.h
        self.eta_prev = eta
        psi = eta[:, 2:3]
        return rotate_to_body(torch.cos(psi), torch.sin(psi), eta_dot)

    def act(self, k, obs, ref):
        """(U_k: (B, 3), info): guidance, autopilot and speed control at step k (module docstring)."""
        eta = obs.eta
        psi = eta[:, 2]
        nu = self.body_velocity(obs)
        if not self._started:                    # the reference model starts at the ships' headings
            self.autopilot.start(psi)
            self._started = True
        leg = self.path.index
        psi_d, g = self.law.heading(self.path, eta[:, 0:2], self.h)
        N = self.autopilot.moment(psi, nu[:, 2], psi_d, self.h)
        X = self.speed.force(nu[:, 0], self.h)
        tau = torch.stack((X, torch.zeros_like(X), N), -1)
        U = body_to_inertial(psi, tau)
        with torch.no_grad():                    # the cross-track metrics (read, never differentiated)
            y = g["y_e"].detach()
            self._ye_sq, self._ye_max, self._n = self._ye_sq + y * y, torch.maximum(self._ye_max, y.abs()), self._n + 1
        return U, {"psi_d": psi_d, "y_e": g["y_e"], "x_e": g["x_e"], "leg": leg.to(eta.dtype), "tau_guidance": tau}

    def metrics_extra(self) -> dict:
        """Per-ship (B,) path-following figures for metrics.json: ``cross_track_rms`` and ``cross_track_max``, the
        RMS and largest |y_e| over the run's control steps (on each step's active leg), and ``waypoints_done``
        (1.0 for a ship that passed the last waypoint's switching test)."""
        n = max(self._n, 1)
        return {"cross_track_rms": (self._ye_sq / n).sqrt().cpu().numpy(),
                "cross_track_max": self._ye_max.cpu().numpy(),
                "waypoints_done": self.path.done.to(self._ye_sq.dtype).cpu().numpy()}
