"""Super-twisting sliding-mode control with time-delay estimation (ST-SMC + TDE).

The formulation of H. N. Esfahani, R. Szlapczynski, H. Ghaemi, "High performance super-twisting
sliding mode control for a maritime autonomous surface ship (MASS) using ADP-based adaptive gains
and time delay estimation", Ocean Engineering 191 (2019) 106526 (the AC-TDC paper's ref. [8] and
its stated next step), with constant gains (no ADP adaptation), which is the TDE + super-twisting
law of Y. Kali, M. Saad, K. Benjelloun, C. Khairallah, "Super-twisting algorithm with time delay
estimation for uncertain robot manipulators", Nonlinear Dynamics 93 (2018) 557-569, written in
this project's signs (e = eta_d - eta, D15):

    s = e_dot + Lambda e                                                   (sliding variable)
    H_hat(t) = u(t-h) - Mbar eta_ddot(t-h)                                 (TDE, eq. 16-18)
    u = H_hat + Mbar (eta_d_ddot + Lambda e_dot + k1 |s|^(1/2) sgn(s) + z)
    z_dot = k2 sgn(s)                                                      (super-twisting, Levant 1993)

With the TDE error eps = Mbar^-1 (H - H_hat), the closed loop is the perturbed super-twisting
algorithm s_dot = -k1 |s|^(1/2) sgn(s) - z + eps, z_dot = k2 sgn(s) (per axis; stable for
k1, k2 > 0 without perturbation and, for |eps_dot| <= L, for the gains of J. A. Moreno and
M. Osorio, "Strict Lyapunov functions for the super-twisting algorithm", IEEE TAC 57(4), 2012).

The TDE part is :class:`~acship.control.tdc.TDCController` itself (eq. 17 with Kp = 0 and
Kd = Lambda is exactly H_hat + Mbar (eta_d_ddot + Lambda e_dot)), so D13 (``controller.velocity``),
D14 (start-up) and ``controller.mbar`` (D12) mean what they mean for TDC.  The TDE remembers the
whole u (D16 `own` and `applied` coincide: nothing is added to u).  z (recorded as `z_st`) is integrated by the
rectangle rule after use (z(0) = 0); sgn(0) = 0.

Adaptive gains (``gains = "adaptive"``, the ``adaptive`` table): the adaptive-gain super-twisting of
Y. Shtessel, M. Taleb, F. Plestan, "A novel adaptive-gain supertwisting sliding mode controller:
methodology and application", Automatica 48(5) (2012) 759-769, in the form of Fossen's MSS
(``mssExamples/exSTA.m``), per axis:

    k1 = alpha,   k2 = beta = beta1 alpha + beta0
    alpha_dot = rate                 if |s| >= mu
              = -rate_down           if |s| < mu and alpha > alpha_min
              = 0                    otherwise,            alpha(0) = alpha_init

Shtessel et al.'s law is rate_down = rate (their omega1 (gamma1 / 2)^(1/2)), beta1 = 2 epsilon,
beta0 = lambda + 4 epsilon^2, with alpha held at its floor here where they grow it at a small eta;
MSS's example is rate_down = 0 (alpha only grows, and stops inside the band |s| < mu).  alpha is
integrated by the rectangle rule after use, like z, and is frozen for a diverged ship
(:meth:`~acship.control.base.Controller.set_alive`); recorded as ``k1_st`` and ``k2_st``.
``tests/test_controllers_stsmc_mss.py`` runs :meth:`STSMCController.twist` on MSS's Zeefakkel case
and matches MSS's own trajectory (``tests/fixtures/mss_sta_exSTA.json``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..config.fields import parse_params
from ..errors import ConfigError
from .base import Controller, register_controller
from .common import check_gains
from .tdc import TDCController


def super_twisting(s, z, k1, k2):
    """(v, z_dot): v = k1 |s|^(1/2) sgn(s) + z, z_dot = k2 sgn(s); s, z: (B, 3), k1, k2: (3,)."""
    sg = torch.sign(s)
    return k1 * s.abs().sqrt() * sg + z, k2 * sg


def adaptation_rate(s, alpha, rate, mu, rate_down, alpha_min):
    """alpha_dot of Shtessel et al. (2012) as MSS writes it: ``rate`` where |s| >= mu, else ``-rate_down``
    while alpha > alpha_min, else 0; s, alpha: (B, 3), the rest (3,)."""
    down = torch.where(alpha > alpha_min, -rate_down, torch.zeros_like(alpha))
    return torch.where(s.abs() >= mu, rate.expand_as(alpha), down)


@register_controller("stsmc")
class STSMCController(Controller):
    """ST-SMC + TDE; state: the TDE histories (in the TDC shell) and the super-twisting integral z."""

    @dataclass(frozen=True)
    class Params:
        """Gains of the sliding variable and of the super-twisting term (per axis x, y, psi)."""

        #: Lambda of s = e_dot + Lambda e (1/s)
        lam: list = field(default_factory=lambda: [1.0, 1.0, 1.0])
        #: k1, the proportional super-twisting gain (on |s|^(1/2) sgn(s); units of s^(1/2) / s)
        k1: list = field(default_factory=lambda: [1.5, 1.5, 1.5])
        #: k2, the integral super-twisting gain (on int sgn(s); units of an acceleration per s)
        k2: list = field(default_factory=lambda: [0.01, 0.01, 0.01])
        #: "constant" (k1, k2) or "adaptive" (Shtessel et al. 2012: k1 = alpha, k2 = beta1 alpha + beta0)
        gains: str = "constant"
        #: the adaptive gains' parameters (keys of STSMCController.Adaptive), with gains = "adaptive" only
        adaptive: dict = field(default_factory=dict)

    @dataclass(frozen=True)
    class Adaptive:
        """``controller.params.adaptive``: the adaptive-gain law's parameters (per axis); the defaults
        are MSS exSTA.m's, for its heading autopilot."""

        #: growth rate of alpha while |s| >= mu (MSS's alpha_0)
        rate: list = field(default_factory=lambda: [0.01, 0.01, 0.01])
        #: the band |s| < mu in which alpha stops growing (units of s)
        mu: list = field(default_factory=lambda: [0.001, 0.001, 0.001])
        #: beta0 of beta = beta1 alpha + beta0 (MSS's beta_0)
        beta0: list = field(default_factory=lambda: [1e-5, 1e-5, 1e-5])
        #: beta1 of beta = beta1 alpha + beta0 (MSS's beta_1)
        beta1: list = field(default_factory=lambda: [1e-4, 1e-4, 1e-4])
        #: alpha(0)
        alpha_init: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
        #: decay rate of alpha inside the band (0: MSS, alpha only grows; Shtessel et al.: = rate)
        rate_down: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
        #: the floor that the decay holds alpha at
        alpha_min: list = field(default_factory=lambda: [0.0, 0.0, 0.0])

    record_fields = {"s": (3,), "z_st": (3,)}   # z_st: not "z", the sensors' record
    tensorboard_scalars = {"s": "control", "z_st": "control"}

    def __init__(self, params=None, h: float = 0.02, mbar=(1.0, 1.0, 1.0), velocity: str = "difference"):
        self.p = params or self.Params()
        self.h = h
        self.tde = TDCController(h, mbar, [0.0, 0.0, 0.0], self.p.lam, velocity, "own")
        self.ad = self.adaptive_params(self.p)
        if self.ad is not None:
            self.record_fields = {**type(self).record_fields, "k1_st": (3,), "k2_st": (3,)}
            self.tensorboard_scalars = {**type(self).tensorboard_scalars, "k1_st": "control", "k2_st": "control"}
        self._alive = None

    @classmethod
    def parse_params(cls, params):
        """``[controller.params]`` as ``Params``; every gain > 0; the ``adaptive`` table checked
        (with ``gains = "adaptive"`` only, which leaves k1 and k2 out)."""
        p = super().parse_params(params)
        check_gains(p, 0.0, strict=True, names=("lam", "k1", "k2"))
        cls.adaptive_params(p)
        return p

    @classmethod
    def adaptive_params(cls, p):
        """The checked :class:`Adaptive` of ``p`` (a ``Params``), or None for constant gains; a bad key or
        value is a one-line :class:`~acship.errors.ConfigError` naming ``controller.params...``."""
        key = "controller.params"
        if p.gains not in ("constant", "adaptive"):
            raise ConfigError(f"{key}.gains: {p.gains!r}; allowed: 'constant', 'adaptive'")
        if p.gains == "constant":
            if p.adaptive:
                raise ConfigError(f"{key}.adaptive: set with gains = 'constant'; set {key}.gains = "
                                  "'adaptive' or leave the table out")
            return None
        default = cls.Params()
        for name in ("k1", "k2"):
            if getattr(p, name) != getattr(default, name):
                raise ConfigError(f"{key}.{name}: not used with gains = 'adaptive' (k1 = alpha, k2 = beta1 alpha "
                                  f"+ beta0, from {key}.adaptive); leave it out")
        a = parse_params(cls.Adaptive, p.adaptive, f"{key}.adaptive", "controller 'stsmc'")
        for name, strict in (("rate", True), ("mu", True), ("beta0", False), ("beta1", False),
                             ("alpha_init", False), ("rate_down", False), ("alpha_min", False)):
            v = getattr(a, name)
            if any((x <= 0.0) if strict else (x < 0.0) for x in v):
                raise ConfigError(f"{key}.adaptive.{name}: {v!r} is out of range; allowed: every value "
                                  f"{'>' if strict else '>='} 0")
        return a

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: its Params, the step h, Mbar and the velocity source."""
        c = cfg.controller
        return cls(cls.parse_params(c.params), cfg.sim.dt, c.mbar, c.velocity)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: the TDE reset, zero super-twisting state."""
        self.tde.reset(batch, dtype, device, episode)
        self.lam, self.k1, self.k2 = (torch.tensor(g, dtype=dtype, device=device)
                                      for g in (self.p.lam, self.p.k1, self.p.k2))
        self.z = torch.zeros(batch, 3, dtype=dtype, device=device)
        self._alive = None
        if self.ad is not None:
            self.ad_t = {n: torch.tensor(getattr(self.ad, n), dtype=dtype, device=device)
                         for n in ("rate", "mu", "beta0", "beta1", "rate_down", "alpha_min")}
            self.alpha = torch.tensor(self.ad.alpha_init, dtype=dtype, device=device).expand(batch, 3).clone()

    def set_alive(self, alive) -> None:
        """The (B,) bool of live ships: a diverged ship's adaptive gain alpha freezes."""
        self._alive = alive

    def twist(self, s):
        """(v: (B, 3), outputs): the super-twisting term v = k1 |s|^(1/2) sgn(s) + z at the sliding variable
        ``s``: (B, 3), then z (and, with adaptive gains, alpha) advanced by one step h; outputs: this
        step's z (``z_st``) and, adaptive, k1 = alpha and k2 = beta (``k1_st``, ``k2_st``)."""
        out = {"z_st": self.z}
        if self.ad is None:
            v, z_dot = super_twisting(s, self.z, self.k1, self.k2)
        else:
            a, alpha = self.ad_t, self.alpha
            beta = a["beta1"] * alpha + a["beta0"]
            v, z_dot = super_twisting(s, self.z, alpha, beta)
            new = alpha + self.h * adaptation_rate(s, alpha, a["rate"], a["mu"], a["rate_down"], a["alpha_min"])
            self.alpha = new if self._alive is None else torch.where(self._alive[:, None], new, alpha)
            out.update(k1_st=alpha, k2_st=beta)
        self.z = self.z + self.h * z_dot
        return v, out

    def act(self, k, obs, ref):
        """(U_k: (B, 3), per-step outputs): the TDE's equivalent control plus Mbar times the super-twisting term."""
        u_eq, e, e_dot = self.tde.tdc(obs, ref)          # H_hat + Mbar (eta_d_ddot + Lambda e_dot)
        s = e_dot + self.lam * e
        v, out = self.twist(s)
        u = u_eq + self.tde.mbar * v
        self.tde.commit(u, u)
        return u, {"s": s, **out}
