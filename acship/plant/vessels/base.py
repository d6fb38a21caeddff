"""The vessel interface (an ``abc.ABC``), its registry and the full-actuation check.

A vessel is a model of ship motion, batched over ships on the leading dimension::

    eta_dot, nu_dot = vessel.derivative(eta, nu, tau, nu_c=None)   # eta, nu, tau: (B, dof)

- ``dof``: 3 (x, y, psi; u, v, r) or 6 (x, y, z, phi, theta, psi; u, v, w, p, q, r);
  ``horizontal(eta, nu)`` is the 3-DOF view (x, y, psi; u, v, r) a surface controller uses, and
  ``embed_force(tau3)`` puts a (B, 3) force (X, Y, N) into the vessel's DOF;
- ``actuation``: which body forces the actuators can produce and the actuators themselves;
  ``require_full_actuation`` lets a controller that needs an independent force in surge, sway
  and yaw (TDC, AC-TDC) refuse an underactuated vessel with one line;
- ``mass_matrix``: M (dof, dof), rigid body plus added mass;
- ``actuators``: the vessel's own actuator model (shaft speeds to force, their lag and limits), or None;
- ``step(eta, nu, tau, h, nu_c)``: one step of the vessel's integrator, named by ``integrator``.

``nu_c`` is the current's velocity in BODY, (B, 3) as (u_c, v_c, 0) (see
:func:`~acship.plant.vessels.kinematics.current_in_body`); a vessel model says in its docstring
how the current enters (relative velocity, Fossen 2021, Ch. 10).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from ...config.fields import opt, parse_params
from ...errors import ConfigError
from ...registry import Registry


def param(default, doc: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    """A documented, range-checked field of a ``Params`` dataclass (:func:`acship.config.fields.opt`; a list
    default is a fixed-length tuple of numbers; ``lo``/``hi`` bound a number or every element)."""
    return opt(tuple(default) if isinstance(default, list) else default, doc, lo=lo, hi=hi, lo_open=lo_open)


@dataclass(frozen=True)
class Actuation:
    """What a vessel's actuators can do.

    ``axes``: the body DOF (of 'surge', 'sway', 'yaw') in which an independent force can be commanded;
    ``actuators``: one line per actuator (name, what it produces); ``inputs``: the command per actuator
    and its unit.  Fully actuated in the horizontal plane = independent force in all of surge, sway, yaw."""

    axes: tuple[str, ...]
    actuators: tuple[str, ...]
    inputs: tuple[str, ...] = ()

    @property
    def fully_actuated(self) -> bool:
        """True when surge, sway and yaw are each independently actuated."""
        return {"surge", "sway", "yaw"} <= set(self.axes)


class Vessel(ABC):
    """Base class of a vessel model; see the module docstring for the interface."""

    kind = "base"
    #: 3 or 6: the length of eta, nu and tau
    dof: int = 3
    #: the vessel's actuators and the DOF they act in
    actuation: Actuation = Actuation(("surge", "sway", "yaw"), ("generalised force",))
    #: the integrator ``step`` uses
    integrator: str = "euler-pvs"
    #: the vessel's parameters (a frozen dataclass), read from ``[vessel.params]``
    Params: type | None = None

    def __init__(self, params=None, dtype: torch.dtype = torch.float64, device="cpu"):
        self.params = parse_params(self.Params, params, "vessel.params", f"vessel {self.kind!r}") \
            if self.Params is not None else None
        self.dtype, self.device = dtype, torch.device(device)

    @property
    @abstractmethod
    def mass_matrix(self) -> torch.Tensor:
        """M: (dof, dof), rigid body plus added mass, in the run's dtype and device."""

    @abstractmethod
    def derivative(self, eta: torch.Tensor, nu: torch.Tensor, tau: torch.Tensor,
                   nu_c: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(eta_dot, nu_dot): (B, dof) each, for body force ``tau``: (B, dof) and current ``nu_c``: (B, 3) or None."""

    def accelerations(self, eta: torch.Tensor, nu: torch.Tensor, tau: torch.Tensor,
                      nu_c: torch.Tensor | None = None) -> torch.Tensor:
        """nu_dot: (B, dof) alone (a vessel may compute it without the kinematics)."""
        return self.derivative(eta, nu, tau, nu_c)[1]

    @property
    def actuators(self):
        """The vessel's own actuator model, or None for a vessel driven by the generalised force."""
        return None

    def kinematics(self, eta: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
        """eta_dot: (B, dof)."""
        return self.derivative(eta, nu, torch.zeros_like(nu))[0]

    def step(self, eta: torch.Tensor, nu: torch.Tensor, tau: torch.Tensor, h: float,
             nu_c: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of length h with tau and nu_c held, by ``integrator``:

        - 'euler-pvs': nu[k+1] = nu[k] + h nu_dot(eta[k], nu[k]), then eta[k+1] = eta[k] + h J(eta[k]) nu[k+1]
          (semi-implicit Euler: the order of PVS's ``mainLoop.simulate``, ``dynamics`` then ``attitudeEuler``);
        - 'rk4': classical Runge-Kutta on (eta, nu)."""
        if self.integrator == "rk4":
            return rk4(self.derivative, eta, nu, tau, h, nu_c)
        nu1 = nu + h * self.accelerations(eta, nu, tau, nu_c)
        return eta + h * self.kinematics(eta, nu1), nu1

    def horizontal(self, eta: torch.Tensor, nu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(eta3, nu3): (B, 3) each, (x, y, psi) and (u, v, r)."""
        if self.dof == 3:
            return eta, nu
        return eta[:, (0, 1, 5)], nu[:, (0, 1, 5)]

    def embed_force(self, tau3: torch.Tensor) -> torch.Tensor:
        """(X, Y, N): (B, 3) as a (B, dof) body force (zero in heave, roll and pitch)."""
        if self.dof == 3:
            return tau3
        z = torch.zeros_like(tau3[:, :1])
        return torch.cat((tau3[:, 0:2], z, z, z, tau3[:, 2:3]), -1)

    def describe(self) -> str:
        """One line: the vessel, its DOF and actuation."""
        kind = "fully actuated" if self.actuation.fully_actuated else "underactuated"
        return f"{self.kind}: {self.dof} DOF, {kind} ({'; '.join(self.actuation.actuators)})"


class ActuatorModel(ABC):
    """A vessel's own actuators: commands u (B, m) such as shaft speeds, their state, limits and lag, and the body
    force they produce.  The state follows u_dot = (u_cmd - sat(u)) / T (a first-order lag on the saturated state,
    as PVS's vessels integrate it)."""

    #: one name per actuator, in the order of the command vector
    names: tuple[str, ...] = ()

    @abstractmethod
    def saturate(self, u: torch.Tensor) -> torch.Tensor:
        """u clipped to the physical limits: (B, m)."""

    @abstractmethod
    def force(self, u: torch.Tensor) -> torch.Tensor:
        """Body force (B, dof) of the actuator state u: (B, m), saturated first."""

    @abstractmethod
    def rate(self, u: torch.Tensor, u_cmd: torch.Tensor) -> torch.Tensor:
        """u_dot: (B, m) of the actuator state towards the command."""

    @abstractmethod
    def allocate(self, tau3: torch.Tensor) -> torch.Tensor:
        """Commands u: (B, m) that produce the demanded (X, Y, N): (B, 3) where the actuators can."""


def step_actuated(vessel: Vessel, eta, nu, u, u_cmd, h: float, nu_c=None):
    """One semi-implicit Euler step of vessel and actuator state together, in PVS's order (``dynamics``, then
    ``attitudeEuler``): with s = sat(u[k]),

        nu[k+1] = nu[k] + h nu_dot(eta[k], nu[k], force(s)),   u[k+1] = s + h (u_cmd - s) / T,
        eta[k+1] = eta[k] + h J(eta[k]) nu[k+1].

    eta, nu: (B, dof); u, u_cmd: (B, m).  Returns (eta, nu, u) at k + 1."""
    act = vessel.actuators
    s = act.saturate(u)
    nu1 = nu + h * vessel.accelerations(eta, nu, act.force(s), nu_c)
    u1 = s + h * act.rate(s, u_cmd)
    return eta + h * vessel.kinematics(eta, nu1), nu1, u1


def rk4(f, eta, nu, tau, h, nu_c=None):
    """Classical RK4 on (eta, nu) for ``f(eta, nu, tau, nu_c) -> (eta_dot, nu_dot)``, tau and nu_c held."""
    k1e, k1n = f(eta, nu, tau, nu_c)
    k2e, k2n = f(eta + 0.5 * h * k1e, nu + 0.5 * h * k1n, tau, nu_c)
    k3e, k3n = f(eta + 0.5 * h * k2e, nu + 0.5 * h * k2n, tau, nu_c)
    k4e, k4n = f(eta + h * k3e, nu + h * k3n, tau, nu_c)
    return (eta + (h / 6.0) * (k1e + 2.0 * (k2e + k3e) + k4e),
            nu + (h / 6.0) * (k1n + 2.0 * (k2n + k3n) + k4n))


VESSELS = Registry("vessel", "vessel.kind", Vessel)


def register_vessel(name: str, *, replace: bool = False):
    """Class decorator: a vessel available as ``vessel.kind = name``."""
    return VESSELS.register(name, replace=replace)


def build_vessel(kind: str, params: dict | None = None, dtype: torch.dtype = torch.float64, device="cpu") -> Vessel:
    """The vessel ``kind`` with ``[vessel.params]`` = ``params`` (one-line ConfigError for a bad name or value)."""
    return VESSELS.get(kind)(params, dtype=dtype, device=device)


def require_full_actuation(vessel: Vessel | str, controller_name: str) -> None:
    """Raise a one-line ConfigError when ``vessel`` (a Vessel or its kind) is not fully actuated.

    Called for a controller that needs an independent force in surge, sway and yaw (the paper's TDC and AC-TDC,
    whose law inverts M in 3 DOF); the message names ``vessel.kind``, what the vessel can actuate, the
    controller and the vessels allowed for it."""
    cls = VESSELS.get(vessel) if isinstance(vessel, str) else type(vessel)
    act = cls.actuation if isinstance(vessel, str) else vessel.actuation
    if act.fully_actuated:
        return
    allowed = [n for n, c in VESSELS.items() if c.actuation.fully_actuated]
    raise ConfigError(f"vessel.kind: {cls.kind!r} is underactuated (force only in {', '.join(act.axes)}: "
                      f"{'; '.join(act.actuators)}) and controller {controller_name!r} needs a fully actuated "
                      f"vessel; allowed vessel.kind for it: {', '.join(repr(a) for a in allowed)} "
                      "(or steer the vessel with guidance: LOS/ILOS and a heading autopilot)")
