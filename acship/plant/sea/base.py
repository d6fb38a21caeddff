"""The sea: environment models (an ``abc.ABC`` and the registry ``sea.kind``), and their shared helpers.

The engine calls, per episode and per control step::

    sea.reset(B, T, h, seed, episode, dtype, device)   # draws every random number of the episode
    tau_env = sea.force(k, eta, nu)                    # (B, 3) body-frame force [N, N, N m], held over step k
    nu_c = sea.current(k, eta)                         # (B, 3) body-frame current velocity [m/s, m/s, 0]
    fields = sea.record(k)                             # {name: (B, ...)} for name in sea.record_fields

Random numbers come from per-ship streams (:mod:`acship.seeding`, stream ``"sea-<kind>"``) drawn at
``reset`` for the whole episode, so ship i of a batch of B sees exactly what ship i alone sees and
two controllers given the same seed meet the same sea, ship by ship (as the paper's Wiener
disturbance, D8).

Current enters the plant through the relative velocity nu_r = nu - nu_c (Fossen 2021, *Handbook
of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Sec. 10.3, Property 10.1: an
irrotational current, constant in NED, and a rigid-body model parametrised independently of the
linear velocity): the plant then reads

    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau + tau_env,    eta_dot = R(psi) nu_r + [V_c^n; 0]

that is, with CyberShip II's lumped M and C (D1, D2): C(nu) nu and D(nu) nu are both evaluated at
nu_r (rigid-body and added-mass Coriolis together, as D2 lumps them, and all of D3's damping);
the kinematics use the total velocity nu = nu_r + nu_c; and, for a current constant in NED, nu_c
rotates with the ship, nu_c_dot = [r v_c, -r u_c, 0] (:func:`current_body_rate`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch

from ...config.fields import opt
from ...errors import ConfigError
from ...registry import Registry
from ..actuators.params import parse_part_params


class SeaModel(ABC):
    """Base class: ``reset`` once per episode, then ``force`` and ``current`` once per control step."""

    kind = "base"
    Params: type | None = None

    #: name -> per-ship trailing shape of each recorded (T, B, *shape) array
    record_fields: dict[str, tuple] = {}

    def __init__(self, params=None, stream: str | None = None, vessel: str = "cybership2"):
        self.params = self.parse(params)
        self.stream = stream or f"sea-{self.kind}"
        #: the ``vessel.kind`` the model acts on (a model may take per-vessel defaults from it)
        self.vessel = vessel

    def fresh(self) -> "SeaModel":
        """A new, not yet reset model with the same parameters, stream and vessel."""
        return type(self)(self.params, self.stream, vessel=self.vessel)

    @classmethod
    def parse(cls, data, key: str = "sea.params"):
        """``data`` as ``cls.Params``, checked key by key (one-line ConfigError naming the key)."""
        return parse_part_params(cls, data, key, "sea model")

    @abstractmethod
    def reset(self, batch: int, steps: int, h: float, seed: int, episode: int, dtype, device) -> None:
        """Draw the episode's sea for ``batch`` ships over ``steps`` control steps of ``h`` s."""

    def force(self, k: int, eta: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
        """tau_env: (B, 3) body-frame environmental force held over step k (default none)."""
        return torch.zeros_like(nu)

    def current(self, k: int, eta: torch.Tensor) -> torch.Tensor:
        """nu_c: (B, 3) body-frame current velocity at step k (default none)."""
        return torch.zeros_like(eta)

    def record(self, k: int) -> dict:
        """{name: (B, *shape)} for each of ``record_fields`` at step k (default none)."""
        return {}


SEA_MODELS = Registry("sea", "sea.kind", SeaModel)


def build_sea(kind: str, params: dict | None = None, key: str = "sea.params", vessel: str = "cybership2") -> SeaModel:
    """The registered sea model ``kind`` with its ``params``, acting on ``vessel`` (a ``vessel.kind``)."""
    cls = SEA_MODELS.get(kind)
    return cls(cls.parse(params, key), vessel=vessel)


class PerShipSea:
    """A sea model of B ships each at its own step of its own episode (the Gymnasium batch).

    Ship i's sea is the model's draw for ``batch = 1``, seed s_i, episode n_i (:meth:`reset_ship`), so a
    ship meets the sea of a one-ship run of the runner, whatever B is.  The draws are kept side by side as
    the model's (T+1, B, ...) episode arrays; at a step the arrays are gathered at each ship's own step k_i
    and the model is asked at step 0 of the gathered copy (one batched call, no loop over ships)."""

    def __init__(self, model: SeaModel, batch: int, steps: int, h: float, dtype, device):
        self.model, self.B, self.T, self.h, self.dtype, self.device = model, batch, steps, h, dtype, device
        model.reset(batch, steps, h, 0, 0, dtype, device)
        self._ships = torch.arange(batch, device=device)

    @staticmethod
    def _models(m):
        return [m] + [x for sub in getattr(m, "models", []) for x in PerShipSea._models(sub)]

    def _arrays(self, m):
        return {n: v for n, v in vars(m).items()
                if isinstance(v, torch.Tensor) and v.dim() >= 2 and v.shape[0] == self.T + 1 and v.shape[1] == self.B}

    def reset_ship(self, i: int, seed: int, episode: int) -> None:
        """Ship i's sea for its new episode (once per episode, never per step)."""
        one = self.model.fresh()
        one.reset(1, self.T, self.h, seed, episode, self.dtype, self.device)
        for mine, its in zip(self._models(self.model), self._models(one)):
            for n, v in self._arrays(mine).items():
                v[:, i] = getattr(its, n)[:, 0]

    def _at(self, k: torch.Tensor):
        """A shallow copy of the model whose episode arrays hold, at step 0, each ship's step k_i."""
        import copy

        k = k.clamp(max=self.T)
        top = copy.copy(self.model)
        stack = [(top, self.model)]
        while stack:
            cp, orig = stack.pop()
            for n, v in self._arrays(orig).items():
                setattr(cp, n, v[k, self._ships][None])
            subs = getattr(orig, "models", None)
            if subs:
                cp.models = [copy.copy(x) for x in subs]
                stack.extend(zip(cp.models, subs))
        return top

    def force(self, k: torch.Tensor, eta: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
        """tau_env: (B, 3) at each ship's own step k: (B,)."""
        return self._at(k).force(0, eta, nu)

    def current(self, k: torch.Tensor, eta: torch.Tensor) -> torch.Tensor:
        """nu_c: (B, 3) at each ship's own step k: (B,)."""
        return self._at(k).current(0, eta)

    def record(self, k) -> dict:
        """No per-step records in the Gymnasium batch."""
        return {}


def ned_to_body_current(psi: torch.Tensor, speed: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
    """nu_c: (B, 3) = R(psi)^T [V_c cos beta_c, V_c sin beta_c, 0] = [V_c cos(beta_c - psi), V_c sin(beta_c - psi), 0]
    (Fossen 2021 Sec. 10.3): speed V_c (m/s) and direction beta_c (rad, the NED direction the water
    flows towards), each (B,)."""
    a = direction - psi
    return torch.stack([speed * torch.cos(a), speed * torch.sin(a), torch.zeros_like(a)], -1)


def current_body_rate(nu_c: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """nu_c_dot: (B, 3) = [r v_c, -r u_c, 0] for a current constant in NED seen from a ship turning at r (B,)."""
    return torch.stack([r * nu_c[:, 1], -r * nu_c[:, 0], torch.zeros_like(r)], -1)


def relative_velocity(nu: torch.Tensor, nu_c: torch.Tensor) -> torch.Tensor:
    """nu_r = nu - nu_c: (B, 3), the velocity C and D take (Fossen 2021 Sec. 10.3)."""
    return nu - nu_c


@dataclass(frozen=True)
class FroudeScale:
    """Froude scaling between a full-scale ship and its model (same fluid density; Fossen 2021 Sec. 10.1
    uses the same similarity): scale factor lam = L_full / L_model; lengths scale as lam, times and
    speeds as sqrt(lam), forces as lam^3 (rho_full / rho_model) and moments as lam^4 (rho ratio)."""

    lam: float = opt(1.0, "Scale factor L_full / L_model.", lo=0.0, lo_open=True)
    rho_ratio: float = opt(1.0, "rho_full / rho_model (1: the same water).", lo=0.0, lo_open=True)

    @classmethod
    def from_lengths(cls, L_full: float, L_model: float) -> "FroudeScale":
        """lam = L_full / L_model (both > 0)."""
        if not (L_full > 0 and L_model > 0):
            raise ConfigError(f"froude scaling: lengths must be > 0, got L_full = {L_full!r}, L_model = {L_model!r}")
        return cls(L_full / L_model)

    def length(self, x: float) -> float:
        """A full-scale length (m, e.g. Hs) at model scale."""
        return x / self.lam

    def time(self, t: float) -> float:
        """A full-scale time (s, e.g. Tp) at model scale."""
        return t / math.sqrt(self.lam)

    def speed(self, v: float) -> float:
        """A full-scale speed (m/s: wind, current) at model scale."""
        return v / math.sqrt(self.lam)

    def force(self, f: float) -> float:
        """A full-scale force (N) at model scale."""
        return f / (self.lam ** 3 * self.rho_ratio)

    def moment(self, m: float) -> float:
        """A full-scale moment (N m) at model scale."""
        return m / (self.lam ** 4 * self.rho_ratio)


def ou_step_coefficients(mu: float, sigma: float, h: float) -> tuple[float, float]:
    """(a, s): x_{k+1} = a x_k + s n_k, n_k ~ N(0, 1), the exact discretisation of the first-order
    Gauss-Markov process x_dot = -mu x + w, w white with intensity sigma^2 (Fossen 2021 Sec. 10.3,
    eq. for V_c; the exact step is the Ornstein-Uhlenbeck transition): a = exp(-mu h),
    s = sigma sqrt((1 - a^2) / (2 mu)); mu = 0 is a Wiener process, s = sigma sqrt(h)."""
    if mu == 0:
        return 1.0, sigma * math.sqrt(h)
    a = math.exp(-mu * h)
    return a, sigma * math.sqrt((1.0 - a * a) / (2.0 * mu))
