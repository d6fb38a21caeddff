"""Reference paths with analytic eta_d, eta_d_dot, eta_d_ddot (D10).

A path is one small dataclass registered by name; the runner evaluates it
once for the whole time grid.  To add one, subclass the base (``acship.ReferencePath``, this
module's :class:`Path`) and give its planar part ``xy(t)``; the heading psi_d = psi0 +
psi_rate t and the stacking into eta_d come from the base's ``evaluate``::

    @register_path("spiral")
    @dataclass
    class Spiral(Path):
        rate: float = 0.1
        def xy(self, t): ...   # ((x, x_dot, x_ddot), (y, y_dot, y_ddot)), each (N,)
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from ..config.checks import register_check
from ..config.fields import parse_params
from ..errors import ConfigError
from ..registry import Registry


def _stack3(*cols):
    return torch.stack(cols, dim=-1)


@dataclass
class Path(ABC):
    """Base class.  Every path has a heading psi_d = psi0 + psi_rate t (D10)."""

    psi0: float = 0.0
    psi_rate: float = 0.01 * math.pi

    @classmethod
    def from_params(cls, params: dict) -> "Path":
        """The path from its ``path.params`` table (the path's own fields are its ``Params``), read by the one
        parser :func:`acship.config.fields.parse_params`: an unknown key or a non-finite value is a ConfigError
        naming it."""
        return parse_params(cls, params, "path.params", f"path {cls.kind!r}")

    def heading(self, t):
        """(psi_d, psi_d_dot, psi_d_ddot), each (N,), at times t: (N,): psi0 + psi_rate t (D10)."""
        z = torch.zeros_like(t)
        return self.psi0 + self.psi_rate * t, self.psi_rate + z, z

    @abstractmethod
    def xy(self, t):
        """((x, x_dot, x_ddot), (y, y_dot, y_ddot)), each (N,), at times t: (N,)."""

    def evaluate(self, t: torch.Tensor):
        """(eta_d, eta_d_dot, eta_d_ddot), each (N, 3), at times t: (N,)."""
        (x, xd, xdd), (y, yd, ydd) = self.xy(t)
        p, pd, pdd = self.heading(t)
        return _stack3(x, y, p), _stack3(xd, yd, pd), _stack3(xdd, ydd, pdd)


PATHS = Registry("path", "path.kind", Path)


def register_path(name: str, *, replace: bool = False):
    """Class decorator: a reference path available as ``path.kind = name``."""
    return PATHS.register(name, replace=replace)


@register_path("circle")
@dataclass
class Circle(Path):
    """Case 1 (eq. 54): x_d = x0 + radius cos(omega t), y_d = y0 + radius sin(omega t)."""

    radius: float = 5.0
    omega: float = math.pi / 15.0
    x0: float = 0.0
    y0: float = 0.0

    def xy(self, t):
        """((x, x_dot, x_ddot), (y, y_dot, y_ddot)), each (N,), of the circle at t: (N,) (eq. 54)."""
        a, w = self.radius, self.omega
        c, s = torch.cos(w * t), torch.sin(w * t)
        return ((self.x0 + a * c, -a * w * s, -a * w * w * c),
                (self.y0 + a * s, a * w * c, -a * w * w * s))


@register_path("sine")
@dataclass
class Sine(Path):
    """Case 2 (printed as eq. 53 in Sect. 5): x_d = x0, y_d = amplitude sin(omega t)."""

    x0: float = 3.0
    amplitude: float = 5.0
    omega: float = math.pi / 15.0

    def xy(self, t):
        """((x, x_dot, x_ddot), (y, y_dot, y_ddot)), each (N,), of the sine at t: (N,)."""
        a, w = self.amplitude, self.omega
        z = torch.zeros_like(t)
        return ((self.x0 + z, z, z),
                (a * torch.sin(w * t), a * w * torch.cos(w * t), -a * w * w * torch.sin(w * t)))


@register_path("line")
@dataclass
class Line(Path):
    """Straight line at constant speed: x_d = x0 + speed cos(course) t, likewise y_d."""

    x0: float = 0.0
    y0: float = 0.0
    speed: float = 0.2
    course: float = 0.0
    psi_rate: float = 0.0

    def xy(self, t):
        """((x, x_dot, x_ddot), (y, y_dot, y_ddot)), each (N,), of the line at t: (N,)."""
        vx, vy = self.speed * math.cos(self.course), self.speed * math.sin(self.course)
        z = torch.zeros_like(t)
        return ((self.x0 + vx * t, vx + z, z), (self.y0 + vy * t, vy + z, z))


@register_path("figure8")
@dataclass
class Figure8(Path):
    """Lemniscate of Gerono: x_d = x0 + a sin(omega t), y_d = y0 + (a / 2) sin(2 omega t)."""

    a: float = 5.0
    omega: float = math.pi / 15.0
    x0: float = 0.0
    y0: float = 0.0

    def xy(self, t):
        """((x, x_dot, x_ddot), (y, y_dot, y_ddot)), each (N,), of the lemniscate at t: (N,)."""
        a, w = self.a, self.omega
        s1, c1 = torch.sin(w * t), torch.cos(w * t)
        s2, c2 = torch.sin(2 * w * t), torch.cos(2 * w * t)
        return ((self.x0 + a * s1, a * w * c1, -a * w * w * s1),
                (self.y0 + 0.5 * a * s2, a * w * c2, -2 * a * w * w * s2))


def build_path(cfg) -> Path:
    """The path of a ``[path]`` section (``cfg.kind``, ``cfg.params``)."""
    return PATHS.get(cfg.kind).from_params(cfg.params)


@register_check("path")
def _check_path(cfg) -> None:
    path = PATHS.get(cfg.path.kind).from_params(cfg.path.params)  # names a bad key or value
    # the start eta(0) = eta_d(0) + initial.offset (D11) must lie inside the divergence bound, or
    # every ship would be "diverged" at its first step
    eta_d0 = [float(v) for v in path.evaluate(torch.zeros(1, dtype=torch.float64))[0][0]]
    start = [a + b for a, b in zip(eta_d0, cfg.initial.offset)]
    bound = cfg.sim.position_bound
    for name, v in zip(("x", "y", "psi"), start):
        if not abs(v) <= bound:
            raise ConfigError(f"initial.offset / path: the ship starts at {name} = {v:.6g} (eta_d(0) + "
                              f"initial.offset), beyond sim.position_bound = {bound:g}; allowed: a start "
                              "within the bound")
    for name, v in zip(("u", "v", "r"), cfg.initial.nu0):
        if not abs(v) <= cfg.sim.velocity_bound:
            raise ConfigError(f"initial.nu0: the ship starts at {name} = {v:g}, beyond sim.velocity_bound = "
                              f"{cfg.sim.velocity_bound:g}; allowed: a start within the bound")
