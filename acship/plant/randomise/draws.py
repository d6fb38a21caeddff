"""The randomisers (``randomise.kind``), the per-ship draws and factors, the load-time check and the evaluation
configs (the model and the seeding: :mod:`acship.plant.randomise`)."""

from __future__ import annotations

import copy
from abc import ABC
from dataclasses import dataclass

import torch

from ...config.checks import register_check
from ...config.fields import opt
from ...errors import ConfigError
from ...registry import Registry
from ...seeding import per_ship_uniform
from ..actuators.params import parse_part_params
from ..cybership2 import ShipParams

#: the 11 uniform columns of one ship's draw, in order (module docstring)
DRAW_COLUMNS = ("mass", "inertia", "added_mass", "d11", "d22", "d23", "d32", "d33", "tc_surge", "tc_sway", "tc_yaw")
#: the seeding stream of the draws (acship.seeding)
STREAM = "randomise"
#: -X_udot, -Y_vdot, -N_rdot of CyberShip II (Skjetne et al. 2004, Table 1): the added mass M_A's diagonal
ADDED_MASS = (2.0, 10.0, 1.0)
#: the fields of a uniform randomiser that are [lo, hi] ranges, and the physical parameter each scales
RANGES = {"mass": "the mass m (and m x_g)", "inertia": "the yaw inertia I_z", "added_mass": "the added mass M_A",
          "damping": "the damping coefficients", "time_constant": "the actuator lag time constants"}


# --------------------------------------------------------------------------- randomisers
class Randomiser(ABC):
    """Base class of a ``randomise.kind``: turns a ship's 11 uniforms into its factors."""

    kind = "base"
    #: optional frozen dataclass of the randomiser's parameters (``[randomise.params]``)
    Params: type | None = None
    #: False for ``none``: no randomised plant is built
    active: bool = True

    def __init__(self, params=None):
        self.params = parse_part_params(type(self), params, "randomise.params", "randomiser")

    def ranges(self) -> dict[str, tuple[float, float]]:
        """Range name (of :data:`RANGES`) -> (lo, hi) of the factor."""
        return {k: (1.0, 1.0) for k in RANGES}

    def factors(self, u: torch.Tensor) -> "ShipFactors":
        """The factors of B ships from their uniforms ``u``: (B, 11) float64 (:data:`DRAW_COLUMNS`)."""
        r = self.ranges()

        def f(name, cols):
            lo, hi = r[name]
            return lo + (hi - lo) * u[:, cols]

        d_cols = slice(3, 8) if self.damping_per_entry() else [3] * 5
        return ShipFactors(mass=f("mass", 0), inertia=f("inertia", 1), added_mass=f("added_mass", 2),
                           damping=f("damping", d_cols), time_constant=f("time_constant", slice(8, 11)))

    def damping_per_entry(self) -> bool:
        """True: each of D3's five entries has its own factor; False: one factor for all."""
        return True


RANDOMISERS = Registry("randomiser", "randomise.kind", Randomiser)


@RANDOMISERS.register("none")
class NoRandomisation(Randomiser):
    """Every ship is the nominal ``[plant]`` ship; the run builds the nominal plant (no randomised one)."""

    active = False


@dataclass(frozen=True)
class UniformParams:
    """Per-ship factors drawn uniformly on [lo, hi] (a point range [s, s] is a fixed shift)."""

    mass: list = opt([0.8, 1.2], "Factor on the mass m (and m x_g) of M_RB, [lo, hi].", "D1", length=2)
    inertia: list = opt([0.8, 1.2], "Factor on the yaw inertia I_z of M_RB, [lo, hi].", "D1", length=2)
    added_mass: list = opt([0.5, 1.5], "Factor on the added mass M_A = diag(2, 10, 1) (times plant.inertia_scale), "
                           "[lo, hi].", "D1", length=2)
    damping: list = opt([0.5, 1.5], "Factor on every coefficient of a D3 entry (d11, d22, d23, d32, d33), [lo, hi].",
                        "D3", length=2)
    damping_draw: str = opt("per-entry", "'per-entry': each of the five D3 entries draws its own factor; 'shared': "
                            "one factor for all five.", "D3", choices=("per-entry", "shared"))
    time_constant: list = opt([0.5, 1.5], "Factor on the `limits` actuator's lag time constant, drawn per axis, "
                              "[lo, hi] (no effect without that actuator).", "", length=2)

    def check(self, key: str) -> None:
        """Every range non-empty (lo <= hi) and every factor positive (lo > 0): one line naming the key."""
        for name, what in RANGES.items():
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ConfigError(f"{key}.{name}: [{lo!r}, {hi!r}] is an empty range; allowed [lo, hi] with "
                                  "lo <= hi")
            if lo <= 0:
                raise ConfigError(f"{key}.{name}: a factor of {lo!r} leaves {what} non-positive; allowed "
                                  "[lo, hi] with 0 < lo <= hi")


@RANDOMISERS.register("uniform")
class UniformRandomisation(Randomiser):
    """Factors uniform on each range of :class:`UniformParams`, per ship and per episode."""

    Params = UniformParams

    def ranges(self):
        """Each range of ``[randomise.params]`` as (lo, hi)."""
        p = self.params
        return {k: (float(getattr(p, k)[0]), float(getattr(p, k)[1])) for k in RANGES}

    def damping_per_entry(self):
        """``damping_draw = 'per-entry'``."""
        return self.params.damping_draw == "per-entry"


def build_randomiser(rc) -> Randomiser:
    """The randomiser of a ``[randomise]`` section (a ConfigError names a bad kind or key)."""
    return RANDOMISERS.get(rc.kind)(rc.params)


def randomised(cfg) -> bool:
    """True when ``cfg`` randomises its ships (``randomise.kind`` other than 'none')."""
    return bool(RANDOMISERS.get(cfg.randomise.kind).active)


# --------------------------------------------------------------------------- per-ship parameters
@dataclass
class ShipFactors:
    """Per-ship factors, float64 on the CPU: mass, inertia, added_mass: (B,); damping: (B, 5); time_constant: (B, 3)."""

    mass: torch.Tensor
    inertia: torch.Tensor
    added_mass: torch.Tensor
    damping: torch.Tensor
    time_constant: torch.Tensor


def draw_uniforms(seed: int, batch: int, episode: int = 0) -> torch.Tensor:
    """(B, 11) float64 uniforms of ships 0..B-1 of a run with ``seed`` in ``episode`` (module docstring)."""
    return per_ship_uniform(seed, STREAM, batch, (len(DRAW_COLUMNS),), torch.float64, "cpu", episode)


def split_inertia(M: torch.Tensor, inertia_scale: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """(M_RB, M_A): (3, 3) each, float64, with M_A = inertia_scale diag(ADDED_MASS) (module docstring)."""
    M_A = torch.diag(torch.tensor(ADDED_MASS, dtype=torch.float64)) * inertia_scale
    return M.double().cpu() - M_A, M_A


def ship_inertia(M_RB: torch.Tensor, M_A: torch.Tensor, f: ShipFactors) -> torch.Tensor:
    """M_i: (B, 3, 3) float64 of the factors (module docstring)."""
    B = f.mass.shape[0]
    M = M_RB.expand(B, 3, 3).clone()
    M[:, 0, 0] = M_RB[0, 0] * f.mass
    M[:, 1, 1] = M_RB[1, 1] * f.mass
    M[:, 1, 2] = M_RB[1, 2] * f.mass
    M[:, 2, 1] = M_RB[2, 1] * f.mass
    M[:, 2, 2] = M_RB[2, 2] * f.inertia
    return M + f.added_mass[:, None, None] * M_A


# --------------------------------------------------------------------------- checks
@register_check("randomise")
def _check_randomise(cfg) -> None:
    """The randomiser's kind and keys; M_RB = M - M_A positive; every M_i positive definite (the corners)."""
    rz = build_randomiser(cfg.randomise)
    if not rz.active:
        return
    pc = cfg.plant
    try:
        nominal = ShipParams.build(pc.inertia, pc.damping, pc.inertia_matrix or None, pc.inertia_scale,
                                   pc.damping_coefficients)
    except ValueError:
        return   # the plant's own check names it
    M_RB, M_A = split_inertia(nominal.M, pc.inertia_scale)
    if not (M_RB[0, 0] > 0 and M_RB[1, 1] > 0 and M_RB[2, 2] > 0):
        raise ConfigError("plant.inertia_matrix: randomise needs M - M_A (M_A = inertia_scale diag(2, 10, 1), "
                          "Skjetne et al. 2004) to leave a positive mass and yaw inertia; got diagonal "
                          f"{[round(float(M_RB[i, i]), 6) for i in range(3)]}")
    r = rz.ranges()
    corners = torch.tensor([[a, b, c] for a in r["mass"] for b in r["inertia"] for c in r["added_mass"]],
                           dtype=torch.float64)
    ones = torch.ones(len(corners), dtype=torch.float64)
    f = ShipFactors(corners[:, 0], corners[:, 1], corners[:, 2], ones[:, None].expand(-1, 5),
                    ones[:, None].expand(-1, 3))
    M = ship_inertia(M_RB, M_A, f)
    if torch.linalg.eigvalsh(M).min() <= 0:
        raise ConfigError("randomise.params: the ranges of mass, inertia and added_mass give a ship whose M is not "
                          "positive definite; allowed: ranges whose corners keep M positive definite")


# --------------------------------------------------------------------------- evaluation
def unrandomised_config(cfg):
    """A copy of ``cfg`` on the nominal ``[plant]`` ship (``randomise.kind = "none"``): the evaluation on
    unrandomised ships."""
    out = copy.deepcopy(cfg)
    out.randomise.kind, out.randomise.params = "none", {}
    return out


def shifted_config(cfg, mass: float = 1.0, inertia: float = 1.0, added_mass: float = 1.0, damping: float = 1.0,
                   time_constant: float = 1.0):
    """A copy of ``cfg`` whose every ship is the same shifted ship: each factor fixed (a point range of the
    ``uniform`` randomiser), the ones not given at 1.  The evaluation on shifted ships; the controller and the
    observer keep ``[plant]`` as their model."""
    out = copy.deepcopy(cfg)
    given = dict(mass=mass, inertia=inertia, added_mass=added_mass, damping=damping, time_constant=time_constant)
    out.randomise.kind = "uniform"
    out.randomise.params = {k: [float(v), float(v)] for k, v in given.items()}
    return out
