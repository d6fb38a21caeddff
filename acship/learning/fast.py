"""The fast exact path for the paper's rule (issue 7).

With input layers frozen (``paper``), no biases, one hidden layer, the held
``hdp`` target and no weight renormalisation:

- Critic loop.  Only W_c2 learns and the target is held, so
  e_c(w) = target - phi^T w with phi = sigma(W_c1^T c(t-h)) fixed, and both
  D25 steps move w along phi: after i steps e_i = e_0 a^i with
  a = 1 - rho s / (eps + s) (nlms) or a = 1 - rho s (plain), s = ||phi||^2,
  and w_n = w_0 + phi (e_0 - e_n) / s.  The step count is the first n with
  e_n^2 / 2 <= T_c, capped at n_c (D26): a closed form, per ship.
- Actor loop.  The hidden activations sigma(W_a1^T q) and the q-part of the
  critic's pre-activation do not change inside the loop; they are computed
  once, and each step uses the D24 gradient written out:
  dJ/dW_a2 = h_a (dJ/du_AC * du_AC/dgamma)^T, dJ/du_AC = W_c2^T alpha (eq. 48).

Tests check this path against the generic autograd path to 1e-10 (float64).
"""

from __future__ import annotations

import math

import torch

from .hdp import Q_DIM, HDPLearner
from .implementations import register_learner
from .networks import sigma


def fast_path_supported(lc) -> tuple[bool, str]:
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
    implementation = "fast"
    speed_rank = 10

    @classmethod
    def supports(cls, lc, device="cpu") -> tuple[bool, str]:
        return fast_path_supported(lc)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        ok, why = fast_path_supported(self.lc)
        if not ok:
            raise ValueError(f"controller.learner.implementation = 'fast': {why}")


    @torch.no_grad()
    def step(self, q):
        lc, B = self.lc, self.B
        rho = self.rates()
        Wa1, Wa2 = self.actor.W1, self.actor.W2            # (B, 12, Na), (B, Na, 3)
        Wc1, Wc2 = self.critic.W1, self.critic.W2          # (B, 15, Nc), (B, Nc, 1)
        Wcq, Wcu = Wc1[:, :Q_DIM, :], Wc1[:, Q_DIM:, :]    # q- and u-rows of W_c1
        scale = lc.action_scale
        h_a = sigma(torch.bmm(q.unsqueeze(1), Wa1)).squeeze(1)          # (B, Na), eq. 41-42
        zq = torch.bmm(q.unsqueeze(1), Wcq).squeeze(1)                  # (B, Nc)
        if lc.actor == "fixed-pd":
            u = self.policy(q)
        else:
            u = scale * sigma(torch.bmm(h_a.unsqueeze(1), Wa2).squeeze(1))  # eq. 43-44, D17
        r = self.reward(q, u)
        th_now = sigma(zq + torch.bmm(u.unsqueeze(1), Wcu).squeeze(1))  # critic hidden at c(t)
        w = Wc2[:, :, 0]                                                 # (B, Nc), a view
        zero_i = torch.zeros(B, dtype=torch.long, device=q.device)
        n_c, e_c = zero_i, torch.zeros_like(r)
        if self.learning and self.c_prev is not None and lc.n_c > 0:
            phi = sigma(torch.bmm(self.c_prev.unsqueeze(1), Wc1).squeeze(1))  # frozen W_c1: fixed in the loop
            e0 = lc.zeta * (th_now * w).sum(-1) + r - (phi * w).sum(-1)   # eq. 29, hdp target held
            s = (phi * phi).sum(-1)
            if lc.critic_step == "nlms":
                a = 1.0 - rho * s / (lc.nlms_eps + s)
            else:
                a = 1.0 - rho * s
            n_c = closed_form_steps(e0, a, lc.tol_c, lc.n_c)
            e_n = e0 * a.pow(n_c.to(a.dtype))
            coef = torch.where(s > 0, (e0 - e_n) / torch.where(s > 0, s, torch.ones_like(s)), torch.zeros_like(s))
            w.add_(phi * coef.unsqueeze(-1))
            e_c = e0
        n_a, e_a = zero_i, None
        if self.learning and lc.actor == "network" and lc.n_a > 0:
            n_a, e_a = self._actor_loop(h_a, zq, Wcu, w, Wa2, rho)
            u = scale * sigma(torch.bmm(h_a.unsqueeze(1), Wa2).squeeze(1))
        th = sigma(zq + torch.bmm(u.unsqueeze(1), Wcu).squeeze(1))
        J = (th * w).sum(-1)
        if e_a is None:
            e_a = J
        self.c_prev, self.J_prev = torch.cat([q, u], -1), J
        if self.learning:
            self.k_global += 1
        rho_t = torch.full((B,), rho, dtype=self.dtype, device=self.device)
        return u, {"J": J, "e_c": e_c, "e_a": e_a, "n_critic_steps": n_c, "n_actor_steps": n_a,
                   "rho_c": rho_t, "rho_a": rho_t, "r": r}

    def _actor_loop(self, h_a, zq, Wcu, w, Wa2, rho):
        """The D26 actor loop on gamma = W_a2^T h_a (eq. 43), in few tensor ops per step.

        A step dW_a2 = h_a d^T moves gamma by ||h_a||^2 d, so the loop carries
        g2 = gamma / 2 (B, 1, 3) and the sum of the d, and applies that sum to
        W_a2 once at the end.  The halves of sigma(z) = tanh(z / 2) (D19) and the constant
        factors of the gradient are folded into the loop's constants.
        """
        lc = self.lc
        B = h_a.shape[0]
        scale, exact = lc.action_scale, lc.actor_gradient == "exact"
        nlms, tol2, eps = lc.actor_step == "nlms", 2.0 * lc.tol_a, lc.nlms_eps
        zq_half = (0.5 * zq).unsqueeze(1)                            # (B, 1, Nc)
        Wcu_half = (0.5 * scale) * Wcu                               # (B, 3, Nc): z/2 = zq/2 + a Wcu_half
        # dJ/da = sum_j w_j (1 - th_j^2) / 2 * scale * Wcu[k, j]  (W_c2^T alpha, eq. 48), times sigma'(gamma)
        # = (1 - a^2) / 2 under `exact` (D24).  With the plain step d = -rho J dJ/dgamma.
        c = 0.5 * scale * (0.5 if exact else 1.0) * (1.0 if nlms else -rho)
        wh = (c * w).unsqueeze(1)                                    # (B, 1, Nc)
        WcuT = Wcu.transpose(1, 2)                                   # (B, Nc, 3)
        w3 = w.unsqueeze(2)                                          # (B, Nc, 1)
        h_sq = (h_a * h_a).sum(-1).view(B, 1, 1)
        hs = 0.5 * h_sq                                              # g2 moves by ||h||^2 d / 2
        g2 = 0.5 * torch.bmm(h_a.unsqueeze(1), Wa2)                  # gamma / 2
        total = torch.zeros_like(g2)                                 # sum of the masked d: dW_a2 = h_a total^T
        active = torch.ones(B, 1, 1, dtype=torch.bool, device=h_a.device)
        n = torch.zeros(B, 1, 1, dtype=torch.long, device=h_a.device)
        e0 = None
        for it in range(lc.n_a):
            a = torch.tanh(g2)                                       # eq. 44
            th = torch.tanh(torch.baddbmm(zq_half, a, Wcu_half))     # eq. 32-33
            J = torch.bmm(th, w3)                                    # eq. 34; e_a = J - O_d (eq. 45)
            if e0 is None:
                e0 = J
            active = active & (J * J > tol2)                         # E_a = J^2 / 2 > T_a (D26)
            if self.early_exit and it % 5 == 0 and not bool(active.any()):
                break
            g = torch.bmm(torch.addcmul(wh, th * th, wh, value=-1.0), WcuT)
            if exact:
                g = g * (1.0 - a * a)
            if nlms:  # d = -rho J g / (eps + ||h g^T||^2), ||h g^T||^2 = ||h||^2 ||g||^2
                d = (-rho) * J * g / (eps + h_sq * (g * g).sum(-1, keepdim=True))
            else:
                d = J * g
            d = torch.where(active, d, 0.0)
            g2 = torch.addcmul(g2, hs, d)
            total = total + d
            n.add_(active)
        Wa2.add_(h_a.unsqueeze(2) * total)
        if e0 is None:
            e0 = torch.zeros(B, 1, 1, dtype=h_a.dtype, device=h_a.device)
        return n.view(B), e0.view(B)


def closed_form_steps(e0: torch.Tensor, a: torch.Tensor, tol: float, cap: int) -> torch.Tensor:
    """Steps the D26 loop takes when e_i = e0 a^i: the first n with e_n^2 / 2 <= tol, at most cap.

    Found from logarithms, then corrected by one comparison each way with the
    same products the loop evaluates, so ties at the tolerance land where the
    iterated loop lands.
    """
    thr = math.sqrt(2.0 * tol)
    ae, aa = e0.abs(), a.abs()
    need = 0.5 * e0 * e0 > tol
    conv = (aa < 1.0) & need
    safe_aa = torch.where(conv & (aa > 0), aa, torch.full_like(aa, 0.5))
    safe_ae = torch.where(conv, ae, torch.ones_like(ae))
    est = torch.ceil(torch.log(thr / safe_ae) / torch.log(safe_aa))
    est = torch.where(aa == 0, torch.ones_like(est), est)
    est = torch.nan_to_num(est, nan=float(cap), posinf=float(cap), neginf=1.0).clamp(1, cap)
    n = torch.where(conv, est, torch.where(need, torch.full_like(est, float(cap)), torch.zeros_like(est)))
    # correct: if e_{n-1} already met the tolerance, step back; if e_n has not, step on
    for _ in range(2):
        prev = e0 * a.pow((n - 1).clamp(min=0))
        back = conv & (n > 1) & (0.5 * prev * prev <= tol)
        n = torch.where(back, n - 1, n)
        cur = e0 * a.pow(n)
        fwd = conv & (n < cap) & (0.5 * cur * cur > tol)
        n = torch.where(fwd, n + 1, n)
    return n.long()


@register_learner("fused")
class FusedStepLearner(FastHDPLearner):
    """``implementation = "fused"``: whole episodes run in the compiled kernel of acship.fused
    (``acship.runs.runner.simulate``); where a run goes control step by control step (``train``,
    TensorBoard logging, parts a caller hands in) the same closed forms run eagerly, as ``fast``."""

    implementation = "fast"
    speed_rank = 20
