"""The generic HDP learner: one control step of D27, gradients from autograd.

Per control step (D27): q(t) -> u_AC = actor(q) -> r(t) (D22) -> critic loop
(D23, D25, D26) -> actor loop (D24, D25, D26) -> final u_AC with the updated
actor -> store c(t) = [q(t); u_AC(t)] (and J(c(t)) for direct-hdp).

Every ship has its own weights; a loss summed over ships has, for each
ship's weights, exactly that ship's gradient, so one autograd call gives all
B per-ship gradients.  Each ship stops its inner loop on its own tolerance
(a mask, never a Python branch per ship).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .implementations import implementation_params, register_learner
from .networks import BatchedMLP
from .optim import D28Schedule, PerShipOptimizer, ShipMask, add_renorm_hook
from .rules import CRITIC_TARGETS, LAYER_RULES, STEP_RULES, learner_part_params, with_params

Q_DIM, U_DIM = 12, 3


def initial_networks(lc, batch: int, seed: int, dtype: torch.dtype = torch.float64, device="cpu"):
    """(actor, critic): the B ships' networks with their D21 initial weights (ship b from its own
    streams), before any rule or optimizer is attached.  The learners start from these; the fused
    kernel (acship.fused) takes their weights without building an optimizer (whose first
    construction in a process imports torch._dynamo, seconds of start-up)."""
    out = "sigma-st" if lc.actor_gradient == "eq47-literal" else "sigma"
    actor = BatchedMLP([Q_DIM, *lc.actor_hidden, U_DIM], batch, out, lc.bias)
    critic = BatchedMLP([Q_DIM + U_DIM, *lc.critic_hidden, 1], batch, "linear", lc.bias)
    actor.init_uniform(seed, "actor", lc.init_range)
    critic.init_uniform(seed, "critic", lc.init_range)
    return actor.to(torch.device(device), dtype), critic.to(torch.device(device), dtype)


@register_learner("generic")
class HDPLearner:
    """B ships' actors and critics, and the state the HDP recursion carries."""

    implementation = "generic"
    speed_rank = 0
    honours_alive = True  # a dead ship (self.alive False) is masked out of every inner loop (hooks, step)

    @dataclass(frozen=True)
    class Params:
        """The generic implementation's settings (``controller.learner.params.implementation``): none."""

    @classmethod
    def supports(cls, lc, device="cpu") -> tuple[bool, str]:
        """Always (True, ''): autograd covers every registered rule, target and step."""
        return True, ""  # every registered rule, target and step: autograd needs no closed form

    def __init__(self, lc, batch: int, seed: int, dtype: torch.dtype, device, early_exit: bool | None = None):
        self.lc, self.B, self.seed = lc, batch, seed
        self.dtype, self.device = dtype, torch.device(device)
        self.actor, self.critic = initial_networks(lc, batch, seed, dtype, self.device)
        own = learner_part_params(lc)   # each part's Params from controller.learner.params (None: it has none)
        #: this implementation's own Params (controller.learner.params.implementation)
        self.implementation_params = implementation_params(lc, self.kind)
        rule = with_params(LAYER_RULES.get(lc.rule)(), own["rule"])
        self.actor_params = rule.apply(self.actor)
        self.critic_params = rule.apply(self.critic)
        self.critic_step = with_params(STEP_RULES.get(lc.critic_step)(lc.nlms_eps), own["critic_step"])
        self.actor_step = with_params(STEP_RULES.get(lc.actor_step)(lc.nlms_eps), own["actor_step"])
        self.target = with_params(CRITIC_TARGETS.get(lc.critic_target)(lc.zeta), own["critic_target"])
        # the D25 steps as torch.optim optimizers, stopped ships masked by gradient hooks, D25
        # weight_renorm as a step post-hook and the D28 rate in the param groups (acship.learning.optim)
        self.optimizers = {}
        self.masks = {}
        for net, params, rule in (("critic", self.critic_params, self.critic_step),
                                  ("actor", self.actor_params, self.actor_step)):
            if not params:
                continue
            opt = PerShipOptimizer(params, rule, lr=lc.lr_start)
            if lc.weight_renorm:
                add_renorm_hook(opt, lc.renorm_threshold)
            self.optimizers[net] = opt
            self.masks[net] = ShipMask(params)
        self.schedule = D28Schedule(list(self.optimizers.values()), lc.lr_start, lc.lr_decrement, lc.lr_every,
                                    lc.lr_floor)
        self.schedule.set(0)
        #: (B,) bool of ships still running (the runner's divergence mask, via the controller); None: all
        self.alive = None
        if early_exit is None:
            early_exit = {"auto": self.device.type == "cpu", "always": True, "never": False}[lc.early_exit]
        self.early_exit = early_exit
        self.fixed_gain = torch.tensor(lc.fixed_gain, dtype=dtype, device=self.device)
        self.learning = True
        self.reset_episode()

    @property
    def k_global(self) -> int:
        """The D28 learning-rate counter (control steps learned so far), kept in the param groups."""
        return self.schedule.k

    @k_global.setter
    def k_global(self, k: int) -> None:
        """Set the D28 step counter (a resumed run continues its schedule)."""
        self.schedule.set(k)

    def optimizer_state(self) -> dict:
        """Each optimizer's ``state_dict()`` (its param groups hold the D28 rate and counter)."""
        return {net: opt.state_dict() for net, opt in self.optimizers.items()}

    def load_optimizer_state(self, state: dict) -> None:
        """Restore the optimizers' state (D28 rate and counter) from a checkpoint."""
        for net, opt in self.optimizers.items():
            if net in state:
                opt.load_state_dict(state[net])
        if self.optimizers:
            self.schedule.set(next(iter(self.optimizers.values())).param_groups[0]["k"])

    # ------------------------------------------------------------ state
    def reset_episode(self) -> None:
        """A new episode: no stored c(t - h), J(-h) = 0 (D23)."""
        self.c_prev = None
        self.J_prev = torch.zeros(self.B, dtype=self.dtype, device=self.device)

    def export(self) -> dict:
        """The weights as arrays: W_a1, ..., W_c1, ... each (B, n_in, n_out) (and b_a1, ... with biases)."""
        return {**self.actor.export("a"), **self.critic.export("c")}

    def load(self, arrays: dict) -> None:
        """Load weights in :meth:`export`'s format."""
        self.actor.load_export("a", arrays)
        self.critic.load_export("c", arrays)

    def output_weights(self):
        """(actor output matrix, critic output matrix), each (B, in, out)."""
        return self.actor.weight(self.actor.n_layers), self.critic.weight(self.critic.n_layers)

    def rates(self) -> float:
        """rho of this control step (D28)."""
        return self.schedule.rate(self.k_global)

    # ------------------------------------------------------------ one control step
    def policy(self, q: torch.Tensor) -> torch.Tensor:
        """u_AC = action_scale * a (D17), or the fixed-pd law (ablation i, D20)."""
        if self.lc.actor == "fixed-pd":
            om = q[:, 6:]
            return self.fixed_gain * (om[:, 0::2] + om[:, 1::2])
        return self.lc.action_scale * self.actor(q)

    def reward(self, q, u):
        """D22: r = g^T P g, g = [q; u_AC], P = reward_weight * I."""
        return self.lc.reward_weight * ((q * q).sum(-1) + (u * u).sum(-1))

    def step(self, q: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """q: (B, 12) -> (u_AC: (B, 3), per-ship stats)."""
        lc, B = self.lc, self.B
        rho = self.rates()
        rho_t = torch.full((B,), rho, dtype=self.dtype, device=self.device)
        zeros_i = torch.zeros(B, dtype=torch.long, device=self.device)
        with torch.no_grad():
            u = self.policy(q)
            r = self.reward(q, u)
            c_now = torch.cat([q, u], -1)
        n_c, e_c = zeros_i, torch.zeros_like(r)
        learn = self.learning
        if learn and self.c_prev is not None and lc.n_c > 0 and self.critic_params:
            self.target.prepare(self.critic, c_now, self.c_prev, r, self.J_prev)
            n_c, e_c = self._loop(lambda: self.target.error(self.critic), "critic", lc.n_c, lc.tol_c)
        n_a, e_a = zeros_i, None
        if learn and lc.actor == "network" and lc.n_a > 0 and self.actor_params:
            def actor_error():
                uu = lc.action_scale * self.actor(q)
                return self.critic(torch.cat([q, uu], -1))[:, 0]  # e_a = J - O_d, O_d = 0 (eq. 45)
            n_a, e_a = self._loop(actor_error, "actor", lc.n_a, lc.tol_a)
        with torch.no_grad():
            u = self.policy(q)
            c = torch.cat([q, u], -1)
            J = self.critic(c)[:, 0]
        if e_a is None:
            e_a = J
        self.c_prev, self.J_prev = c, J
        if learn:
            self.schedule.advance()
        return u, {"J": J, "e_c": e_c, "e_a": e_a, "n_critic_steps": n_c, "n_actor_steps": n_a,
                   "rho_c": rho_t, "rho_a": rho_t, "r": r}

    def _loop(self, error_fn, net: str, cap: int, tol: float):
        """Step while E = e^2 / 2 > tol and fewer than cap steps (D26), per ship.

        Each step: e (B,) from the current weights; ships at tolerance (or dead) stop for good;
        ``e.sum().backward()`` gives every ship its own grad(e) (the hooks zero the stopped
        ships' rows); the optimizer takes the D25 step.  Returns (steps taken: (B,), e before
        the first step: (B,)).
        """
        opt, mask = self.optimizers[net], self.masks[net]
        params = [p for g in opt.param_groups for p in g["params"]]
        active = torch.ones(self.B, dtype=torch.bool, device=self.device)
        if self.alive is not None:
            active = active & self.alive
        n = torch.zeros(self.B, dtype=torch.long, device=self.device)
        e0 = None
        for _ in range(cap):
            with torch.enable_grad():
                e = error_fn()
            ed = e.detach()
            if e0 is None:
                e0 = ed
            active = active & (0.5 * ed * ed > tol)
            if self.early_exit and not bool(active.any()):
                break
            opt.zero_grad(set_to_none=True)
            mask.active = active
            with torch.enable_grad():
                e.sum().backward(inputs=params)
            opt.step(error=ed, active=active)
            n = n + active.long()
        opt.zero_grad(set_to_none=True)
        mask.active = None
        if e0 is None:
            with torch.no_grad():
                e0 = error_fn()
        return n, e0
