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

  solved by OSQP (Stellato et al., "OSQP: an operator splitting solver for quadratic programs",
  Math. Prog. Comp. 12, 2020; the optional ``qp`` extra) for all ships at once (the ships' QPs side
  by side, block-diagonal), without warm start, then polished here as OSQP's own polish does
  (Sec. 4 of that paper) ship by ship in one batched solve: the active set read off the ADMM
  solution, the equality-constrained KKT system on it solved exactly, kept when primal and dual
  feasible, so each ship's answer is exact to round-off and does not depend on the other ships
  (OSQP's built-in polish prints to stdout, so it is off).

A demand the box cannot meet is not an error: the QP still has its (slack-absorbing) minimiser and
the ship is flagged ``saturated`` (|B_c f - tau| above tolerance on some axis).  The QP runs on the
host (one OSQP call per step for the whole batch); the unconstrained solution is batched torch on any
device.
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
    """The constrained allocation of the module docstring for a fixed B_c, W, Q.

    All ships of a step are one OSQP problem (block-diagonal P, identity constraints: the ships are
    independent, so this is the per-ship QPs side by side, solved in one call, no loop over ships);
    the polish on each ship's active set is one batched linear solve."""

    def __init__(self, Bc, W, Q, eps: float = 1e-9, max_iter: int = 20000):
        self._osqp, self._sp = _osqp()
        self.Bc = np.asarray(torch.as_tensor(Bc).detach().cpu(), dtype=np.float64)
        self.W = np.asarray(torch.as_tensor(W).detach().cpu(), dtype=np.float64).reshape(-1)
        self.Q = np.asarray(torch.as_tensor(Q).detach().cpu(), dtype=np.float64).reshape(-1)
        self.P, _ = qp_matrices(np.zeros((1, 3)), self.Bc, self.W, self.Q)
        self.eps, self.max_iter = eps, max_iter
        self._probs: dict[int, object] = {}

    def _problem(self, n: int):
        """The OSQP problem of n ships (set up once per batch size: its factorisation is reused)."""
        prob = self._probs.get(n)
        if prob is None:
            sp, r = self._sp, self.P.shape[0]
            prob = self._osqp.OSQP()
            big = 1e30 * np.ones(n * r)
            prob.setup(sp.kron(sp.identity(n), sp.csc_matrix(np.triu(self.P)), format="csc"), np.zeros(n * r),
                       sp.identity(n * r, format="csc"), -big, big, verbose=False, eps_abs=self.eps,
                       eps_rel=self.eps, polishing=False, warm_starting=False, max_iter=self.max_iter)
            self._probs[n] = prob
        return prob

    def solve(self, tau: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor):
        """(f: (B, r), y: (B, r) box duals, solved: (B,) bool), as tensors of tau's dtype and device.

        tau: (B, 3); lo, hi: (B, r) with lo <= hi.  y_i > 0 where f_i = hi_i, y_i < 0 where f_i = lo_i
        (OSQP's sign convention): the KKT conditions read P f + q + y = 0.  ``solved``: OSQP reached its
        tolerance and the ship's polished solution is primal and dual feasible (exact to round-off)."""
        t = tau.detach().cpu().double().numpy()
        lo_n, hi_n = lo.detach().cpu().double().numpy(), hi.detach().cpu().double().numpy()
        _, q = qp_matrices(t, self.Bc, self.W, self.Q)
        n, r = t.shape[0], self.Bc.shape[1]
        prob = self._problem(n)
        prob.update(q=q.reshape(-1), l=lo_n.reshape(-1), u=hi_n.reshape(-1))
        res = prob.solve(raise_error=False)
        x, y = np.asarray(res.x, dtype=np.float64).reshape(n, r), np.asarray(res.y, dtype=np.float64).reshape(n, r)
        f, yp, ok = polish(self.P, q, lo_n, hi_n, x, y)
        ok &= res.info.status_val in (1, 2)             # solved, or solved to lower accuracy
        as_t = dict(dtype=tau.dtype, device=tau.device)
        return torch.as_tensor(f, **as_t), torch.as_tensor(yp, **as_t), torch.as_tensor(ok, device=tau.device)


def polish(P, q, lo, hi, x, y, tol: float = 1e-7):
    """(x, y, polished) refined on each ship's active set of the ADMM solution (x, y), all (B, r):
    x_i = lo_i or hi_i where the bound holds within tol or its dual says so, the rest from the
    equality-constrained KKT system P_FF x_F = -(q_F + P_FA x_A) (one batched solve: active rows
    become x_i = bound_i); y = -(P x + q) on the active set.  A ship whose refined solution is not
    primal and dual feasible keeps its ADMM (x, y) and ``polished`` False."""
    scale = 1.0 + np.abs(hi - lo)
    near_lo = (x - lo <= tol * scale) | (y < -tol)
    near_hi = (hi - x <= tol * scale) | (y > tol)
    at_lo = near_lo & (~near_hi | (np.abs(x - lo) < np.abs(x - hi)))
    at_hi = near_hi & ~at_lo
    act = at_lo | at_hi
    bound = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
    free = ~act
    r = P.shape[0]
    M = np.where(free[:, :, None] & free[:, None, :], P, 0.0) + np.where(act[:, :, None], np.eye(r), 0.0)
    rhs = np.where(free, -(q + bound @ P.T), bound)      # bound is 0 on free rows, so bound @ P.T = P_FA x_A
    xp = np.linalg.solve(M, rhs[..., None])[..., 0]
    g = xp @ P.T + q
    yp = np.where(act, -g, 0.0)
    feasible = ((xp >= lo - 1e-12 * scale) & (xp <= hi + 1e-12 * scale)).all(-1)
    dual_ok = (np.where(at_hi, yp >= -1e-12, True) & np.where(at_lo, yp <= 1e-12, True)).all(-1)
    good = feasible & dual_ok
    xp = np.clip(xp, lo, hi)
    return np.where(good[:, None], xp, x), np.where(good[:, None], yp, y), good


def allocate_box_qp(tau, Bc, lo, hi, W=None, Q=None):
    """(f, saturated) for tau: (B, 3) with lo <= f <= hi ((B, r) each): the constrained allocation.

    ``saturated``: (B,) bool, B_c f misses tau by more than 1e-4 (1 + |tau|) on some axis."""
    r = Bc.shape[1]
    W = torch.ones(r, dtype=torch.float64) if W is None else W
    Q = torch.full((3,), 1e8, dtype=torch.float64) if Q is None else Q
    f, _, _ = BoxQP(Bc, W, Q).solve(tau, lo, hi)
    miss = (f @ Bc.T.to(f) - tau).abs()
    return f, (miss > 1e-4 * (1.0 + tau.abs())).any(-1)
