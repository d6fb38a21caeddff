"""The pluggable parts of the HDP learner (D23, D25, D28, D29).

Each part is one small class registered by name; a new variant is a new class.

- Layer rules (which parameters learn): ``paper`` (only the output layers,
  D21), ``backprop`` (every layer).  Freezing is applied to the modules
  (``requires_grad_(False)``), so autograd never computes those gradients.
- Critic targets (D23): ``hdp`` and ``direct-hdp``: each returns the scalar
  error e_c per ship as a differentiable function of the critic's weights.
- Step rules (D25): ``nlms`` and ``plain``: theta <- theta - rho e grad(e) [/(eps + ||grad||^2)],
  with the norm per ship over every trainable matrix of the network.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch

from ..config.checks import register_check
from ..config.fields import entry_params
from ..errors import ConfigError
from ..registry import Registry
from .networks import BatchedMLP

# ---------------------------------------------------------------- layer rules


class LayerRule(ABC):
    """Which layers of a network learn (D21, D29); the rest are frozen with requires_grad_(False)."""

    @abstractmethod
    def trainable(self, net: BatchedMLP, layer: int) -> bool:
        """Layer ``layer`` (1-based) of ``net`` learns."""

    def apply(self, net: BatchedMLP) -> list[torch.nn.Parameter]:
        """Freeze what does not learn; return the trainable parameters in order."""
        out = []
        for i in range(1, net.n_layers + 1):
            on = self.trainable(net, i)
            for p in net.layer_params(i):
                p.requires_grad_(on)
                if on:
                    out.append(p)
        return out


LAYER_RULES = Registry("layer_rule", "controller.learner.rule", LayerRule, params="controller.learner.params.rule")
#: class decorator: a layer rule available as ``controller.learner.rule = name`` (the registry's ``register``)
register_layer_rule = LAYER_RULES.register


@register_layer_rule("paper")
class PaperRule(LayerRule):
    """Input-to-hidden weights frozen at their random values (Sect. 2.4, D21)."""

    def trainable(self, net, layer):
        """Only the output layer learns (D21)."""
        return layer == net.n_layers


@register_layer_rule("backprop")
class BackpropRule(LayerRule):
    """Every layer learns from the same errors (D29)."""

    def trainable(self, net, layer):
        """Every layer learns (D29)."""
        return True


# ---------------------------------------------------------------- step rules

class StepRule(ABC):
    """A D25 step: delta_theta = -rho e grad(e) * scale(e, grads) per ship."""

    def __init__(self, eps: float = 1e-8):
        self.eps = eps

    @abstractmethod
    def scale(self, e: torch.Tensor, grads: list[torch.Tensor]) -> torch.Tensor:
        """(B,) factor on -rho e grad(e), from the per-ship error and every trainable matrix's gradient."""

    def deltas(self, e, grads, rho, active):
        """delta_theta per parameter; e, rho: (B,), active: (B,) bool."""
        s = -rho * e * self.scale(e, grads)
        out = []
        for g in grads:
            shape = (-1,) + (1,) * (g.dim() - 1)
            # where, not a product: a stopped ship's non-finite gradient must not reach its weights
            out.append(torch.where(active.view(shape), g * s.view(shape), torch.zeros((), dtype=g.dtype)))
        return out


def grad_sq_norm(grads: list[torch.Tensor]) -> torch.Tensor:
    """||grad||^2 per ship over all of a network's trainable matrices: (B,)."""
    return sum(g.reshape(g.shape[0], -1).pow(2).sum(-1) for g in grads)


STEP_RULES = Registry("step_rule", "controller.learner.critic_step / actor_step", StepRule,
                      params="controller.learner.params.critic_step / actor_step")
#: class decorator: a D25 step rule available as ``controller.learner.critic_step / actor_step = name``
register_step_rule = STEP_RULES.register


@register_step_rule("nlms")
class NLMSStep(StepRule):
    """delta = -rho e grad(e) / (eps + ||grad(e)||^2) (D25)."""

    def scale(self, e, grads):
        """(B,): 1 / (eps + ||grad e||^2) per ship (D25)."""
        return 1.0 / (self.eps + grad_sq_norm(grads))


@register_step_rule("plain")
class PlainStep(StepRule):
    """delta = -rho e grad(e) (eq. 35-38, D25)."""

    def scale(self, e, grads):
        """(B,) ones: the plain gradient step (D25)."""
        return torch.ones_like(e)


def renormalize_(params: list[torch.Tensor], threshold: float, active: torch.Tensor) -> None:
    """D25 weight_renorm: a stepped matrix whose max |w| exceeds the threshold is
    divided by that max |w| (per ship, as in Si and Wang 2001)."""
    with torch.no_grad():
        for p in params:
            if p.dim() < 3:  # biases (B, out) are not weight matrices
                continue
            m = p.detach().reshape(p.shape[0], -1).abs().amax(-1)
            div = torch.where(active & (m > threshold), m, torch.ones_like(m))
            p.div_(div.view((-1,) + (1,) * (p.dim() - 1)))


# ---------------------------------------------------------------- critic targets

class CriticTarget(ABC):
    """Builds e_c(t) = zeta J(t) + r(t) - J(t-h) (eq. 29) with one term learning."""

    def __init__(self, zeta: float):
        self.zeta = zeta

    def prepare(self, critic, c_now, c_prev, r, J_prev_stored):
        """Once per control step, with the weights at the start of the critic loop."""

    @abstractmethod
    def error(self, critic) -> torch.Tensor:
        """e_c: (B,), a differentiable function of the critic's weights."""


CRITIC_TARGETS = Registry("critic_target", "controller.learner.critic_target", CriticTarget,
                          params="controller.learner.params.critic_target")
#: class decorator: a D23 critic target available as ``controller.learner.critic_target = name``
register_critic_target = CRITIC_TARGETS.register


@register_critic_target("hdp")
class HDPTarget(CriticTarget):
    """D23 default: the target zeta J(c(t)) + r(t) is held; J(c(t-h)) learns."""

    def prepare(self, critic, c_now, c_prev, r, J_prev_stored):
        """Hold the target zeta J(c(t)) + r(t): (B,) and keep c(t - h)."""
        with torch.no_grad():
            self.target = self.zeta * critic(c_now)[:, 0] + r
        self.c_prev = c_prev

    def error(self, critic):
        """e_c: (B,) = target - J(c(t - h)) (D23)."""
        return self.target - critic(self.c_prev)[:, 0]


@register_critic_target("direct-hdp")
class DirectHDPTarget(CriticTarget):
    """D23 as printed (eq. 29-39): J(t-h) is the stored value, held; J(c(t)) learns.

    Driving e_c to zero sets J(t) = (J(t-h) - r(t)) / zeta, which grows without
    bound when r > 0: kept to study the printed algorithm, not as a default.
    """

    def prepare(self, critic, c_now, c_prev, r, J_prev_stored):
        """Hold r(t) - J(t - h): (B,) and keep c(t)."""
        self.c_now, self.held = c_now, r - J_prev_stored

    def error(self, critic):
        """e_c: (B,) = zeta J(c(t)) + r(t) - J(t - h) (eq. 29-39)."""
        return self.zeta * critic(self.c_now)[:, 0] + self.held


# ---------------------------------------------------------------- the parts' own parameters

#: learner key -> the registry of the part it names (``controller.learner.params.<key>`` holds its Params)
LEARNER_PARTS = {"rule": LAYER_RULES, "critic_target": CRITIC_TARGETS, "critic_step": STEP_RULES,
                 "actor_step": STEP_RULES}


#: the learner implementation's own table (read by :func:`acship.learning.implementations.implementation_params`)
IMPLEMENTATION_TABLE = "implementation"


def learner_part_params(lc) -> dict:
    """{learner key: the named part's parsed ``Params`` (None when it declares none)} from
    ``controller.learner.params``, one table per part, each key checked (one-line ConfigError)."""
    tables = lc.params or {}
    for key in tables:
        if key not in LEARNER_PARTS and key != IMPLEMENTATION_TABLE:
            raise ConfigError(f"unknown key 'controller.learner.params.{key}'; allowed keys: "
                              + ", ".join([*LEARNER_PARTS, IMPLEMENTATION_TABLE]))
    return {key: entry_params(reg, getattr(lc, key), tables.get(key), f"controller.learner.params.{key}")
            for key, reg in LEARNER_PARTS.items()}


def with_params(part, params):
    """``part`` with its parsed ``Params`` as ``part.params`` (left alone when it declares none)."""
    if params is not None:
        part.params = params
    return part


@register_check("learner_parts")
def _check_learner_parts(cfg) -> None:
    learner_part_params(cfg.controller.learner)


# ---------------------------------------------------------------- learning rate

def learning_rate(k: int, start: float = 0.2, decrement: float = 0.01, every: int = 5,
                  floor: float = 0.005) -> float:
    """D28: rho_k = max(floor, start - decrement * floor(k / every))."""
    return max(floor, start - decrement * (k // every))
