"""The fast exact path for the paper's rule.

With input layers frozen (``paper``), no biases, one hidden layer, the held
``hdp`` target and no weight renormalisation:

- Critic loop.  Only W_c2 learns and the target is held, so
  e_c(w) = target - phi^T w with phi = sigma(W_c1^T c(t-h)) fixed, and both
  D25 steps move w along phi: after i steps e_i = e_0 a^i with
  a = 1 - rho s / (eps + s) (nlms) or a = 1 - rho s (plain), s = ||phi||^2,
  and w_n = w_0 + phi (e_0 - e_n) / s.  The step count is the first n with
  e_n^2 / 2 <= T_c, capped at n_c (D26), read off the products e_0 a^i (i <= n_c):
  no network evaluation per step, per ship.
- Actor loop.  The hidden activations sigma(W_a1^T q) and the q-part of the
  critic's pre-activation do not change inside the loop; they are computed
  once, and each step uses the D24 gradient written out:
  dJ/dW_a2 = h_a (dJ/du_AC * du_AC/dgamma)^T, dJ/du_AC = W_c2^T alpha (eq. 48).

Tests check this path against the generic autograd path to 1e-10 (float64).

Batch invariance: ship i of a batch of B is bit-identical to ship i
alone.  So every per-ship product is an elementwise multiply and a sum over one
ship's own axis (:func:`vecmat`, ``torch.linalg.vecdot``; in the actor loop a
multiply and a ``sum``), never ``torch.bmm``/``baddbmm``, whose CPU kernel is
chosen by the problem size (a naive loop for small products, BLAS batched GEMM
with its own blocking above that), and the critic's e_n = e_0 a^n is the loop's
own product (:func:`closed_form_steps`): ``Tensor.pow`` with a tensor exponent
runs a vectorised (SLEEF) pow on the full vector blocks and libm's pow on the
scalar tail, so a ship's result depended on where it sat in the batch (the
measured 9e-16 .. 1.3e-12 differences came from there: B = 1 and 5 fell in the
tail, B = 16, 32, 64 in the vector blocks).

Divergence: ``self.alive`` (None: every ship; else a (B,) bool tensor the
runner hands over each step through ``Controller.set_alive``) masks the learning: a
diverged ship takes no critic or actor step, and its stored c(t - h), J(t - h) stay.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .hdp import Q_DIM, HDPLearner
from .implementations import register_learner
from .networks import sigma


def fast_path_supported(lc) -> tuple[bool, str]:
    """(True, '') when the closed forms of D25-D26 cover ``lc`` (paper rule, hdp target, nlms/plain steps), else
    (False, why)."""
    if lc.rule != "paper":
        return False, "controller.learner.rule must be 'paper'"
    if lc.critic_target != "hdp":
        return False, "controller.learner.critic_target must be 'hdp'"
    for key in ("critic_step", "actor_step"):  # the closed forms are of these two D25 rules only
        if getattr(lc, key) not in ("nlms", "plain"):
            return False, f"controller.learner.{key} must be 'nlms' or 'plain' (the closed form's rules)"
    if lc.weight_renorm:
        return False, "controller.learner.weight_renorm must be false"
    if lc.bias:
        return False, "controller.learner.bias must be false"
    if len(lc.actor_hidden) != 1 or len(lc.critic_hidden) != 1:
        return False, "actor_hidden and critic_hidden must each have one layer"
    return True, ""


@register_learner("fast")
class FastHDPLearner(HDPLearner):
    """The HDP learner with the closed-form inner steps of D25-D26 (no autograd), equal to the generic one."""

    implementation = "fast"
    speed_rank = 10
    honours_alive = True  # a dead ship takes no step here: the controller need not restore its weights

    @dataclass(frozen=True)
    class Params:
        """The closed-form implementation's settings (``controller.learner.params.implementation``): none."""

    @classmethod
    def supports(cls, lc, device="cpu") -> tuple[bool, str]:
        """Whether the closed forms cover ``lc`` (:func:`fast_path_supported`)."""
        return fast_path_supported(lc)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        ok, why = fast_path_supported(self.lc)
        if not ok:
            raise ValueError(f"controller.learner.implementation = 'fast': {why}")


    @torch.no_grad()
    def step(self, q):
        """(u_AC: (B, 3), learner outputs): one control step's critic and actor inner loops for q: (B, 12) (D23-D26)."""
        lc, B = self.lc, self.B
        rho = self.rates()
        Wa1, Wa2 = self.actor.W1, self.actor.W2            # (B, 12, Na), (B, Na, 3)
        Wc1, Wc2 = self.critic.W1, self.critic.W2          # (B, 15, Nc), (B, Nc, 1)
        Wcq, Wcu = Wc1[:, :Q_DIM, :], Wc1[:, Q_DIM:, :]    # q- and u-rows of W_c1
        scale = lc.action_scale
        alive = getattr(self, "alive", None)                             # (B,) bool, or None: every ship
        h_a = sigma(vecmat(q, Wa1))                                      # (B, Na), eq. 41-42
        zq = vecmat(q, Wcq)                                              # (B, Nc)
        if lc.actor == "fixed-pd":
            u = self.policy(q)
        else:
            u = scale * sigma(vecmat(h_a, Wa2))                          # eq. 43-44, D17
        r = self.reward(q, u)
        th_now = sigma(zq + vecmat(u, Wcu))                              # critic hidden at c(t)
        w = Wc2[:, :, 0]                                                 # (B, Nc), a view
        zero_i = torch.zeros(B, dtype=torch.long, device=q.device)
        n_c, e_c = zero_i, torch.zeros_like(r)
        if self.learning and self.c_prev is not None and lc.n_c > 0:
            phi = sigma(vecmat(self.c_prev, Wc1))                        # frozen W_c1: fixed in the loop
            e0 = lc.zeta * (th_now * w).sum(-1) + r - (phi * w).sum(-1)   # eq. 29, hdp target held
            s = (phi * phi).sum(-1)
            if lc.critic_step == "nlms":
                a = 1.0 - rho * s / (lc.nlms_eps + s)
            else:
                a = 1.0 - rho * s
            n_c, e_n = closed_form_steps(e0, a, lc.tol_c, lc.n_c, with_errors=True)
            if alive is not None:  # a diverged ship takes no step
                n_c, e_n = torch.where(alive, n_c, 0), torch.where(alive, e_n, e0)
            coef = torch.where(s > 0, (e0 - e_n) / torch.where(s > 0, s, torch.ones_like(s)), torch.zeros_like(s))
            step = phi * coef.unsqueeze(-1)
            w.add_(step if alive is None else torch.where(alive[:, None], step, 0.0))
            e_c = e0
        n_a, e_a = zero_i, None
        if self.learning and lc.actor == "network" and lc.n_a > 0:
            n_a, e_a = self._actor_loop(h_a, zq, Wcu, w, Wa2, rho, alive)
            u = scale * sigma(vecmat(h_a, Wa2))
        th = sigma(zq + vecmat(u, Wcu))
        J = (th * w).sum(-1)
        if e_a is None:
            e_a = J
        c_now = torch.cat([q, u], -1)
        if alive is not None and self.c_prev is not None:  # a diverged ship keeps its c(t - h), J(t - h)
            c_now = torch.where(alive[:, None], c_now, self.c_prev)
            J = torch.where(alive, J, self.J_prev)
        self.c_prev, self.J_prev = c_now, J
        if self.learning:
            self.k_global += 1
        rho_t = torch.full((B,), rho, dtype=self.dtype, device=self.device)
        return u, {"J": J, "e_c": e_c, "e_a": e_a, "n_critic_steps": n_c, "n_actor_steps": n_a,
                   "rho_c": rho_t, "rho_a": rho_t, "r": r}

    def _actor_loop(self, h_a, zq, Wcu, w, Wa2, rho, alive=None):
        """The D26 actor loop on gamma = W_a2^T h_a (eq. 43), in few tensor ops per step.

        A step dW_a2 = h_a d^T moves gamma by ||h_a||^2 d, so the loop carries
        g2 = gamma / 2 (B, 3, 1) and the sum of the d, and applies that sum to
        W_a2 once at the end.  The halves of sigma(z) = tanh(z / 2) (D19) and the constant
        factors of the gradient are folded into the loop's constants.  A ship not ``alive``
        starts inactive: it takes no step.
        """
        lc = self.lc
        B = h_a.shape[0]
        scale, exact = lc.action_scale, lc.actor_gradient == "exact"
        nlms, tol2, eps = lc.actor_step == "nlms", 2.0 * lc.tol_a, lc.nlms_eps
        # per-ship column / row layout, so that no product needs a reshape inside the loop:
        # gamma-side (B, 3, 1), critic-hidden-side (B, 1, Nc), scalars (B, 1, 1)
        zq_half = (0.5 * zq).unsqueeze(1)                            # (B, 1, Nc)
        Wcu_half = (0.5 * scale) * Wcu                               # (B, 3, Nc): z/2 = zq/2 + a Wcu_half
        # dJ/da = sum_j w_j (1 - th_j^2) / 2 * scale * Wcu[k, j]  (W_c2^T alpha, eq. 48), times sigma'(gamma)
        # = (1 - a^2) / 2 under `exact` (D24).  With the plain step d = -rho J dJ/dgamma.
        c = 0.5 * scale * (0.5 if exact else 1.0) * (1.0 if nlms else -rho)
        cWcu = c * Wcu                                               # (B, 3, Nc)
        w1 = w.unsqueeze(1)                                          # (B, 1, Nc)
        h_sq = (h_a * h_a).sum(-1).view(B, 1, 1)
        hs = 0.5 * h_sq                                              # g2 moves by ||h||^2 d / 2
        g2 = (0.5 * vecmat(h_a, Wa2)).unsqueeze(-1)                  # gamma / 2: (B, 3, 1)
        total = torch.zeros_like(g2)                                 # sum of the masked d: dW_a2 = h_a total^T
        active = torch.ones(B, 1, 1, dtype=torch.bool, device=h_a.device)
        if alive is not None:
            active = active & alive.view(B, 1, 1)
        n = torch.zeros(B, 1, 1, dtype=torch.long, device=h_a.device)
        e0 = None
        for it in range(lc.n_a):
            a = torch.tanh(g2)                                       # eq. 44
            th = torch.tanh((a * Wcu_half).sum(-2, keepdim=True) + zq_half)  # eq. 32-33: (B, 1, Nc)
            tw = th * w1
            J = tw.sum(-1, keepdim=True)                             # eq. 34; e_a = J - O_d (eq. 45)
            if e0 is None:
                e0 = J
            active = active & (J * J > tol2)                         # E_a = J^2 / 2 > T_a (D26)
            if self.early_exit and it % 5 == 0 and not bool(active.any()):
                break
            g = (cWcu * torch.addcmul(w1, tw, th, value=-1.0)).sum(-1, keepdim=True)  # c Wcu (w (1 - th^2))
            if exact:                                                # g (1 - a^2), one op fewer
                g = torch.addcmul(g, g * a, a, value=-1.0)
            if nlms:  # d = -rho J g / (eps + ||h g^T||^2), ||h g^T||^2 = ||h||^2 ||g||^2
                d = (-rho) * J * g / (eps + h_sq * (g * g).sum(-2, keepdim=True))
            else:
                d = J * g
            d = torch.where(active, d, 0.0)
            g2 = torch.addcmul(g2, hs, d)
            total = total + d
            n.add_(active)
        Wa2.add_(h_a.unsqueeze(2) * total.transpose(1, 2))
        if e0 is None:
            e0 = torch.zeros(B, 1, 1, dtype=h_a.dtype, device=h_a.device)
        return n.view(B), e0.view(B)


def vecmat(x: torch.Tensor, W: torch.Tensor) -> torch.Tensor:
    """z = x W per ship (eq. 32 / 41): x (B, n), W (B, n, m) -> (B, m), as a multiply and a sum over
    the ship's own n, in the same order for any B (batch invariance, module docstring)."""
    return torch.linalg.vecdot(x.unsqueeze(-1), W, dim=-2)  # (x W)_j = sum_i x_i W_ij: one call


def closed_form_steps(e0: torch.Tensor, a: torch.Tensor, tol: float, cap: int,
                      with_errors: bool = False):
    """Steps the D26 loop takes when e_i = e_{i-1} a: the first n with e_n^2 / 2 <= tol, at most cap.

    The errors e_0 .. e_cap are formed as the loop forms them, one multiply at a time (one
    ``cumprod`` over the ship's own row), so the count lands exactly where the iterated loop
    lands, ties at the tolerance included, and nothing depends on the ship's place in the batch
    (``Tensor.pow``, the former closed form's a^n, did: module docstring).  ``with_errors``:
    also return e_n (B,).
    """
    e0 = e0.reshape(-1)
    if cap <= 0:  # no step allowed
        n = torch.zeros(e0.shape, dtype=torch.long, device=e0.device)
        return (n, e0) if with_errors else n
    row = torch.cat([e0[:, None], a.reshape(-1, 1).expand(-1, int(cap))], -1)
    errs = torch.cumprod(row, -1)                                    # (B, cap + 1): e_0 .. e_cap
    met = (0.5 * errs[:, :cap] * errs[:, :cap] <= tol)               # E_i <= T_c for i < cap
    n = torch.where(met.any(-1), met.to(torch.uint8).argmax(-1), cap)  # argmax: the first True
    if not with_errors:
        return n
    return n, errs.gather(-1, n[:, None])[:, 0]
