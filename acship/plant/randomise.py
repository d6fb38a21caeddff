"""Domain randomisation: per-ship draws of CyberShip II's parameters, and the plant that steps them.

A run with ``[randomise] kind = "uniform"`` gives every ship of every episode its own ship: the true
plant's inertia, added mass, damping and actuator lags are drawn per ship and per episode from the
ranges of ``[randomise.params]``.  The controller, the observer's model and every reported nominal
quantity stay those of ``[plant]``: what a randomised ship changes is the world the controller meets,
as a real ship differs from its identified model.  ``kind = "none"`` (the default) builds no
randomised plant at all: the run is the nominal one, operation for operation.

The model (eq. 1 with D1-D3; M split as Fossen 2021, Sec. 6.3 writes it, M = M_RB + M_A)::

    M_A   = inertia_scale diag(-X_udot, -Y_vdot, -N_rdot) = inertia_scale diag(2, 10, 1)
            (Skjetne et al. 2004, Table 1; Y_rdot = N_vdot = 0)
    M_RB  = M - M_A = [[m, 0, 0], [0, m, m x_g], [0, m x_g, I_z]]
    M_i   = M_RB(m s_m,i, m x_g s_m,i, I_z s_I,i) + s_a,i M_A                      (per ship i)
    D_i   : row j of D3's table (d11, d22, d23, d32, d33) times s_d,ij (every coefficient of that entry)
    T_i   : the ``limits`` actuator's lag time constant per axis times s_T,ij

so that a factor of 1 is the nominal ship, a mass factor moves the hull's mass with its centre of
gravity (m x_g scales with m), and M_i keeps CyberShip II's structure (symmetric, m12 = m13 = 0, D1,
D2).  M_i is affine in (s_m, s_I, s_a), and the positive definite matrices are a convex cone, so M_i
is positive definite for every draw once it is at the eight corners of the ranges (checked at load).

Draws (``acship.seeding``): ship b of a batch run with seed s in episode e takes 11 uniforms on
[0, 1) from the stream ``("randomise", e, b)`` of s, in the fixed order of :data:`DRAW_COLUMNS`, and a
factor is lo + (hi - lo) u; a column is drawn whether its range is a point or not, so a change to one
range leaves every other factor as it was.  Ship b of a batch therefore equals ship b run alone, and
episode e + 1 draws new ships.  The Gymnasium batch gives ship i with seed s_i in its episode n the
draws of a one-ship run with seed s_i in episode n (its disturbance rule, docs/RL.md).
"""

from __future__ import annotations

import copy
from abc import ABC
from dataclasses import dataclass

import numpy as np
import torch

from ..config.checks import register_check
from ..config.fields import opt
from ..errors import ConfigError
from ..registry import Registry
from ..seeding import per_ship_uniform
from .actuators.params import parse_part_params
from .cybership2 import ShipParams
from .frames import FRAMES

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


class PerShipParams:
    """The plant parameters of B ships: M, Minv: (B, 3, 3); damping: (B, 5, 3), rows d11, d22, d23, d32, d33.

    ``ship(b)`` is ship b's :class:`~acship.plant.cybership2.ShipParams` (for reference computations)."""

    def __init__(self, M: torch.Tensor, damping: torch.Tensor, dtype, device):
        M = M.double()
        m11, m22, m23, m33 = M[:, 0, 0], M[:, 1, 1], M[:, 1, 2], M[:, 2, 2]
        det = m22 * m33 - m23 * m23          # the 2x2 sway-yaw block (m12 = m13 = 0, D1)
        z = torch.zeros_like(m11)
        Minv = torch.stack((1.0 / m11, z, z, z, m33 / det, -m23 / det, z, -m23 / det, m22 / det), -1).reshape(-1, 3, 3)
        self.M, self.Minv = M.to(device, dtype), Minv.to(device, dtype)
        self.damping = damping.double().to(device, dtype)

    def ship(self, b: int) -> ShipParams:
        """Ship b's parameters as a :class:`ShipParams` (M, Minv: (3, 3); damping: (5, 3))."""
        return ShipParams(self.M[b], self.Minv[b], self.damping[b])


class _PerShipMT:
    """M^T of B ships in the place of a frame's ``M_T`` (D5): ``x @ m`` is x_b M_b^T per ship, x: (B, 3).

    Written entry by entry for CyberShip II's structure (m12 = m13 = 0, M symmetric), so ship b's
    numbers do not depend on B."""

    def __init__(self, m11, m22, m23, m33):
        self.m11, self.m22, self.m23, self.m33 = m11, m22, m23, m33

    def __rmatmul__(self, x: torch.Tensor) -> torch.Tensor:
        x0, x1, x2 = x[..., 0:1], x[..., 1:2], x[..., 2:3]
        return torch.cat((self.m11 * x0, self.m22 * x1 + self.m23 * x2, self.m23 * x1 + self.m33 * x2), -1)


# --------------------------------------------------------------------------- the plant
class RandomisedCyberShip2:
    """CyberShip II with per-ship parameters (eq. 1, D1-D6), redrawn per episode; the runner's plant interface.

    ``reset(B, seed, episode)`` draws ships 0..B-1 of a run (the runner calls it as an episode starts);
    ``redraw(mask, seeds, episodes)`` redraws single ships, ship i as a one-ship run with ``seeds[i]`` in
    ``episodes[i]`` (the Gymnasium batch); ``step`` is RK4 of eq. 1 as :func:`acship.plant.cybership2.rk4_step`.
    ``factors`` holds the current ships' :class:`ShipFactors`; ``time_constant_scale``: (B, 3) the lag factors.
    """

    def __init__(self, nominal: ShipParams, randomiser: Randomiser, frame: str = "paper-eq1", substeps: int = 1,
                 inertia_scale: float = 1.0):
        FRAMES.get(frame)
        if substeps < 1:
            raise ValueError(f"sim.substeps: must be >= 1, got {substeps}")
        self.nominal, self.randomiser, self.substeps = nominal, randomiser, substeps
        self.frame_name, self.frame = frame, FRAMES.get(frame)()
        self.dtype, self.device = nominal.M.dtype, nominal.M.device
        self.M_RB, self.M_A = split_inertia(nominal.M, inertia_scale)
        self.D0 = nominal.damping.double().cpu()
        self.u, self.draws = None, 0

    # ------------------------------------------------------------ draws
    def reset(self, batch: int, seed: int, episode: int = 0) -> None:
        """Draw ships 0..batch-1 of a run with ``seed`` in ``episode``."""
        self._set(draw_uniforms(seed, batch, episode))

    def redraw(self, mask, seeds, episodes) -> None:
        """Redraw the ships in ``mask`` ((B,) bool): ship i as a one-ship run with ``seeds[i]`` in ``episodes[i]``."""
        mask = np.asarray(mask, dtype=bool)
        u = torch.zeros(mask.shape[0], len(DRAW_COLUMNS), dtype=torch.float64) if self.u is None else self.u.clone()
        for i in np.nonzero(mask)[0]:   # once per episode of a ship, never per step
            u[i] = draw_uniforms(int(seeds[i]), 1, int(episodes[i]))[0]
        self._set(u)

    def _set(self, u: torch.Tensor) -> None:
        self.u, self.draws = u, self.draws + 1
        f = self.factors = self.randomiser.factors(u)
        self.params = PerShipParams(ship_inertia(self.M_RB, self.M_A, f), self.D0[None] * f.damping[:, :, None],
                                    self.dtype, self.device)
        self.time_constant_scale = f.time_constant.to(self.device, self.dtype)
        M, D = self.params.M, self.params.damping
        Mi = self.params.Minv
        # (B, 1) columns: ship b's entries multiply ship b's row, elementwise (no B-dependent kernels)
        self._m11, self._m22, self._m23, self._m33 = (M[:, i, j, None] for i, j in ((0, 0), (1, 1), (1, 2), (2, 2)))
        self._i11, self._i22, self._i23, self._i33 = (Mi[:, i, j, None] for i, j in ((0, 0), (1, 1), (1, 2), (2, 2)))
        self._k = [[D[:, j, c, None] for c in range(3)] for j in range(5)]
        self._MT = _PerShipMT(self._m11, self._m22, self._m23, self._m33)

    # ------------------------------------------------------------ dynamics
    def derivative(self, eta: torch.Tensor, nu: torch.Tensor, U: torch.Tensor, gamma: torch.Tensor,
                   tau_body: torch.Tensor | None = None, current: torch.Tensor | None = None):
        """(eta_dot, nu_dot): (B, 3) each, eq. 1 with ship b's M_b and D_b (D2, D3 expanded; D4, D5 as the frame).

        ``tau_body`` (B, 3): a held body-frame force added to tau; ``current`` (B, 2): a held NED current V_c^n,
        entering as the relative velocity nu_r = nu - R(psi)^T [V_c^n; 0] in C and D, with nu_dot = nu_r_dot +
        [r v_c, -r u_c, 0] (Fossen 2021, Sec. 10.3, as :mod:`acship.plant.cybership2` writes it)."""
        psi = eta[:, 2:3]
        c, s = torch.cos(psi), torch.sin(psi)
        tau = self.frame.tau(c, s, U, gamma, self._MT)
        if tau_body is not None:
            tau = tau + tau_body
        u, v, r = nu[:, 0:1], nu[:, 1:2], nu[:, 2:3]
        if current is not None:
            uc = c * current[:, 0:1] + s * current[:, 1:2]          # nu_c = R(psi)^T V_c^n
            vc = c * current[:, 1:2] - s * current[:, 0:1]
            u, v = u - uc, v - vc
        a = self._m22 * v + self._m23 * r                    # C(nu_r) nu_r, D2
        b = self._m11 * u
        au, av, ar = u.abs(), v.abs(), r.abs()
        k = self._k
        d11 = k[0][0] + k[0][1] * au + k[0][2] * u * u      # D(nu_r) nu_r, D3
        d22, d23, d32, d33 = (k[j][0] + k[j][1] * av + k[j][2] * ar for j in range(1, 5))
        x0 = tau[:, 0:1] - (d11 * u - a * r)
        x1 = tau[:, 1:2] - (b * r + d22 * v + d23 * r)
        x2 = tau[:, 2:3] - (a * u - b * v + d32 * v + d33 * r)
        nu_dot = torch.cat((self._i11 * x0, self._i22 * x1 + self._i23 * x2, self._i23 * x1 + self._i33 * x2), -1)
        if current is not None:
            nu_dot = nu_dot + torch.cat((r * vc, -r * uc, torch.zeros_like(uc)), -1)
        u, v = nu[:, 0:1], nu[:, 1:2]
        eta_dot = torch.cat((c * u - s * v, s * u + c * v, r), -1)
        return eta_dot, nu_dot

    def step(self, eta, nu, U, gamma, h, tau_body=None, current=None):
        """Advance one control step of length h with U, Gamma, ``tau_body`` and ``current`` held (D6): classical
        RK4, ``substeps`` steps, every stage rotating the current with its own psi."""
        dt = h / self.substeps
        f = self.derivative
        for _ in range(self.substeps):
            k1e, k1n = f(eta, nu, U, gamma, tau_body, current)
            k2e, k2n = f(eta + (0.5 * dt) * k1e, nu + (0.5 * dt) * k1n, U, gamma, tau_body, current)
            k3e, k3n = f(eta + (0.5 * dt) * k2e, nu + (0.5 * dt) * k2n, U, gamma, tau_body, current)
            k4e, k4n = f(eta + dt * k3e, nu + dt * k3n, U, gamma, tau_body, current)
            eta = eta + (dt / 6.0) * (k1e + 2.0 * (k2e + k3e) + k4e)
            nu = nu + (dt / 6.0) * (k1n + 2.0 * (k2n + k3n) + k4n)
        return eta, nu

    # ------------------------------------------------------------ actuator lags
    def attach_actuator(self, actuator) -> None:
        """Give a ``limits`` actuator the current ships' lag time constants T_b = T s_T,b per axis: its exact
        zero-order-hold coefficients a = exp(-h / T_b), g = (T_b / h)(1 - a) (0 for T_b = 0) become (B, 3),
        recomputed after every draw.  Other actuators have no lag to randomise and are left as they are."""
        from .actuators.limits import Limits

        if not isinstance(actuator, Limits):
            return
        T0 = torch.tensor(actuator.params.time_constant, dtype=torch.float64)
        plant, cache = self, {}

        def coefficients(h: float, like: torch.Tensor):
            key = (h, plant.draws, like.dtype, like.device)
            if cache.get("key") != key:
                T = T0 * plant.factors.time_constant                           # (B, 3)
                lag = T > 0
                safe = torch.where(lag, T, torch.ones_like(T))
                a = torch.where(lag, torch.exp(-h / safe), torch.zeros_like(T))
                g = torch.where(lag, (safe / h) * (1.0 - a), torch.zeros_like(T))
                cache.update(key=key, a=a.to(like.device, like.dtype), g=g.to(like.device, like.dtype))
            return cache["a"], cache["g"]

        actuator._coefficients = coefficients


def randomised_plant(cfg, params: ShipParams, actuator=None) -> RandomisedCyberShip2:
    """The randomised plant of ``cfg`` around the nominal ``params`` (``ShipParams.from_config(cfg.plant)``);
    a ``limits`` ``actuator`` of the run gets the ships' lag time constants
    (:meth:`~RandomisedCyberShip2.attach_actuator`)."""
    plant = RandomisedCyberShip2(params, build_randomiser(cfg.randomise), cfg.disturbance.frame, cfg.sim.substeps,
                                 cfg.plant.inertia_scale)
    if actuator is not None:
        plant.attach_actuator(actuator)
    return plant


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
