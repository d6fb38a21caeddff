"""Thrust allocation: from a demanded generalised force tau (B, 3) to r actuator forces f (B, r).

The actuators act through a thrust configuration matrix B_c (3, r): tau = B_c f.  Two solutions,
for a diagonal positive weight W (r,) on the forces (Fossen 2021, *Handbook of Marine Craft
Hydrodynamics and Motion Control*, 2nd ed., Sec. 11.2):

- unconstrained, the weighted (generalised) pseudo-inverse of Sec. 11.2.2, the closed form of
  min f^T W f subject to B_c f = tau:

      f = B_w^+ tau,    B_w^+ = W^-1 B_c^T (B_c W^-1 B_c^T)^-1;

  with a finite slack weight Q (3,) the demand is a soft constraint, min f^T W f + s^T Q s with
  s = B_c f - tau, whose closed form is f = W^-1 B_c^T (B_c W^-1 B_c^T + Q^-1)^-1 tau
  (the matrix inversion lemma applied to (W + B_c^T Q B_c)^-1 B_c^T Q);
- constrained, Sec. 11.2.3: the same soft-constrained cost with box limits lo <= f <= hi, a
  convex QP in f alone,

      min 1/2 f^T P f + q^T f,   P = 2 (W + B_c^T Q B_c),  q = -2 B_c^T Q tau,   lo <= f <= hi,

  solved ship by ship by OSQP (Stellato et al., "OSQP: an operator splitting solver for quadratic
  programs", Math. Prog. Comp. 12, 2020; the optional ``qp`` extra) without warm start (so ship i's
  answer does not depend on the other ships), then polished here as OSQP's own polish does
  (Sec. 4 of that paper): the active set guessed from the ADMM solution, the equality-constrained
  KKT system on it solved exactly, kept when primal and dual feasible (OSQP's built-in polish
  prints to stdout, so it is off).

A demand the box cannot meet is not an error: the QP still has its (slack-absorbing) minimiser and
the ship is flagged ``saturated`` (|B_c f - tau| above tolerance on some axis).  The QP loop runs on
the host (one solve per ship and step); the unconstrained solution is batched torch on any device.
"""

from __future__ import annotations

import numpy as np
import torch

from ...errors import ConfigError


def pseudo_inverse(Bc: torch.Tensor, W: torch.Tensor | None = None, Q: torch.Tensor | None = None) -> torch.Tensor:
    """(r, 3): W^-1 B_c^T (B_c W^-1 B_c^T + Q^-1)^-1 (Q None: the exact weighted pseudo-inverse).

    Bc: (3, r) of full row rank; W: (r,) > 0 (default ones); Q: (3,) > 0 or None."""
    r = Bc.shape[1]
    Winv = torch.ones(r, dtype=Bc.dtype, device=Bc.device) if W is None else 1.0 / W
    BW = Bc * Winv                                   # B_c W^-1: (3, r)
    G = BW @ Bc.T                                    # (3, 3)
    if Q is not None:
        G = G + torch.diag(1.0 / Q)
    return BW.T @ torch.linalg.inv(G)


def allocate_unconstrained(tau: torch.Tensor, Bc: torch.Tensor, W=None, Q=None) -> torch.Tensor:
    """f: (B, r) = pseudo_inverse(Bc, W, Q) tau for tau: (B, 3) (batched, differentiable)."""
    return tau @ pseudo_inverse(Bc, W, Q).T


def qp_matrices(tau: np.ndarray, Bc: np.ndarray, W: np.ndarray, Q: np.ndarray):
    """(P (r, r), q (B, r)) of the box QP above, in float64 numpy (for the solver and the KKT check)."""
    P = 2.0 * (np.diag(W) + Bc.T @ (Q[:, None] * Bc))
    q = -2.0 * (tau * Q) @ Bc
    return P, q


def _osqp():
    try:
        import osqp
        import scipy.sparse as sp
    except ImportError:
        raise ConfigError("actuators.params.allocation: 'qp' needs the osqp solver; install the qp extra "
                          "(pip install 'acship[qp]'); allowed without it: 'pinv'") from None
    return osqp, sp


class BoxQP:
    """The constrained allocation of the module docstring for a fixed B_c, W, Q (OSQP, per ship)."""

    def __init__(self, Bc, W, Q, eps: float = 1e-10, max_iter: int = 20000):
        osqp, sp = _osqp()
        self.Bc = np.asarray(torch.as_tensor(Bc).detach().cpu(), dtype=np.float64)
        self.W = np.asarray(torch.as_tensor(W).detach().cpu(), dtype=np.float64).reshape(-1)
        self.Q = np.asarray(torch.as_tensor(Q).detach().cpu(), dtype=np.float64).reshape(-1)
        r = self.Bc.shape[1]
        P, _ = qp_matrices(np.zeros((1, 3)), self.Bc, self.W, self.Q)
        self.P = P
        self._prob = osqp.OSQP()
        big = 1e30
        self._prob.setup(sp.csc_matrix(np.triu(P)), np.zeros(r), sp.csc_matrix(np.eye(r)),
                         -big * np.ones(r), big * np.ones(r), verbose=False, eps_abs=eps, eps_rel=eps,
                         polishing=False, warm_starting=False, max_iter=max_iter)

    def solve(self, tau: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor):
        """(f: (B, r), y: (B, r) box duals, solved: (B,) bool), as tensors of tau's dtype and device.

        tau: (B, 3); lo, hi: (B, r) with lo <= hi.  y_i > 0 where f_i = hi_i, y_i < 0 where f_i = lo_i
        (OSQP's sign convention): the KKT conditions read P f + q + y = 0."""
        t = tau.detach().cpu().double().numpy()
        lo_n, hi_n = lo.detach().cpu().double().numpy(), hi.detach().cpu().double().numpy()
        _, q = qp_matrices(t, self.Bc, self.W, self.Q)
        n, r = t.shape[0], self.Bc.shape[1]
        f, y, ok = np.zeros((n, r)), np.zeros((n, r)), np.zeros(n, dtype=bool)
        for b in range(n):
            self._prob.update(q=q[b], l=lo_n[b], u=hi_n[b])
            res = self._prob.solve(raise_error=False)
            f[b], y[b] = polish(self.P, q[b], lo_n[b], hi_n[b], res.x, res.y)
            ok[b] = res.info.status_val in (1, 2)      # solved, or solved to lower accuracy
        as_t = dict(dtype=tau.dtype, device=tau.device)
        return torch.as_tensor(f, **as_t), torch.as_tensor(y, **as_t), torch.as_tensor(ok, device=tau.device)


def polish(P, q, lo, hi, x, y, tol: float = 1e-7):
    """(x, y) refined on the active set of the ADMM solution (x, y): x_i = lo_i or hi_i where the bound
    holds within tol or its dual says so, the rest from the equality-constrained KKT system
    P_FF x_F = -(q_F + P_FA x_A); y = -(P x + q) on the active set.  The unrefined (x, y) is returned
    when the refined one is not primal and dual feasible."""
    scale = 1.0 + np.abs(hi - lo)
    at_lo = (x - lo <= tol * scale) | (y < -tol)
    at_hi = (hi - x <= tol * scale) | (y > tol)
    at_lo &= ~at_hi | (np.abs(x - lo) < np.abs(x - hi))
    at_hi &= ~at_lo
    act = at_lo | at_hi
    xp = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
    free = ~act
    if free.any():
        rhs = -(q[free] + P[np.ix_(free, act)] @ xp[act])
        xp[free] = np.linalg.solve(P[np.ix_(free, free)], rhs)
    g = P @ xp + q
    yp = np.where(act, -g, 0.0)
    feasible = (xp >= lo - 1e-12 * scale).all() and (xp <= hi + 1e-12 * scale).all()
    dual_ok = (yp[at_hi] >= -1e-12).all() and (yp[at_lo] <= 1e-12).all()
    return (np.clip(xp, lo, hi), yp) if feasible and dual_ok else (x, y)


def allocate_box_qp(tau, Bc, lo, hi, W=None, Q=None):
    """(f, saturated) for tau: (B, 3) with lo <= f <= hi ((B, r) each): the constrained allocation.

    ``saturated``: (B,) bool, B_c f misses tau by more than 1e-4 (1 + |tau|) on some axis."""
    r = Bc.shape[1]
    W = torch.ones(r, dtype=torch.float64) if W is None else W
    Q = torch.full((3,), 1e8, dtype=torch.float64) if Q is None else Q
    f, _, _ = BoxQP(Bc, W, Q).solve(tau, lo, hi)
    miss = (f @ Bc.T.to(f) - tau).abs()
    return f, (miss > 1e-4 * (1.0 + tau.abs())).any(-1)
