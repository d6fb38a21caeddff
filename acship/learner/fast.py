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
from .networks import sigma


def fast_path_supported(lc) -> tuple[bool, str]:
    if lc.rule != "paper":
        return False, "controller.learner.rule must be 'paper'"
    if lc.critic_target != "hdp":
        return False, "controller.learner.critic_target must be 'hdp'"
    if lc.weight_renorm:
        return False, "controller.learner.weight_renorm must be false"
    if lc.bias:
        return False, "controller.learner.bias must be false"
    if len(lc.actor_hidden) != 1 or len(lc.critic_hidden) != 1:
        return False, "actor_hidden and critic_hidden must each have one layer"
    return True, ""


class FastHDPLearner(HDPLearner):
    implementation = "fast"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        ok, why = fast_path_supported(self.lc)
        if not ok:
            raise ValueError(f"controller.learner.implementation = 'fast': {why}")
        self._phi_prev = None

    def reset_episode(self):
        super().reset_episode()
        self._phi_prev = None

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
        if self.learning and self._phi_prev is not None and lc.n_c > 0:
            phi = self._phi_prev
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
        self._phi_prev = th
        self.c_prev, self.J_prev = torch.cat([q, u], -1), J
        if self.learning:
            self.k_global += 1
        rho_t = torch.full((B,), rho, dtype=self.dtype, device=self.device)
        return u, {"J": J, "e_c": e_c, "e_a": e_a, "n_critic_steps": n_c, "n_actor_steps": n_a,
                   "rho_c": rho_t, "rho_a": rho_t, "r": r}

    def _actor_loop(self, h_a, zq, Wcu, w, Wa2, rho):
        """The D26 actor loop on gamma = W_a2^T h_a (eq. 43).

        A step dW = h_a d^T moves gamma by ||h_a||^2 d, so the loop carries
        gamma (B, 3) and applies the summed d to W_a2 once at the end.
        """
        lc = self.lc
        B = h_a.shape[0]
        scale, exact = lc.action_scale, lc.actor_gradient == "exact"
        WcuT = Wcu.transpose(1, 2) * scale               # (B, Nc, 3): d z / d a, transposed
        Wcu_s = Wcu * scale                              # (B, 3, Nc)
        h_sq = (h_a * h_a).sum(-1, keepdim=True)         # (B, 1)
        gamma = torch.bmm(h_a.unsqueeze(1), Wa2)         # (B, 1, 3)
        wh = 0.5 * w.unsqueeze(1)                        # (B, 1, Nc)
        w3 = w.unsqueeze(2)                              # (B, Nc, 1)
        zq3 = zq.unsqueeze(1)                            # (B, 1, Nc)
        active = torch.ones(B, 1, 1, dtype=torch.bool, device=h_a.device)
        n = torch.zeros(B, 1, 1, dtype=torch.long, device=h_a.device)
        total = torch.zeros_like(gamma)
        e0 = None
        nlms, tol, eps = lc.actor_step == "nlms", lc.tol_a, lc.nlms_eps
        for _ in range(lc.n_a):
            a = sigma(gamma)                                        # eq. 44
            th = sigma(torch.baddbmm(zq3, a, Wcu_s))                # critic hidden, eq. 32-33
            J = torch.bmm(th, w3)                                   # (B, 1, 1), eq. 34; e_a = J (eq. 45)
            if e0 is None:
                e0 = J
            active = active & (0.5 * J * J > tol)
            if self.early_exit and not bool(active.any()):
                break
            g = torch.bmm((1.0 - th * th) * wh, WcuT)               # dJ/da = W_c2^T alpha * scale (eq. 48)
            if exact:
                g = g * (0.5 * (1.0 - a * a))                       # the sigma' eq. 47 drops (D24)
            coef = (-rho) * J
            if nlms:
                coef = coef / (eps + h_sq.unsqueeze(-1) * (g * g).sum(-1, keepdim=True))
            d = torch.where(active, coef * g, 0.0)                  # dW_a2 = h_a d^T
            total = total + d
            gamma = gamma + h_sq.unsqueeze(-1) * d
            n = n + active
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
