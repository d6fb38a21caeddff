"""Thrust allocation: the weighted pseudo-inverse against its formula and numpy.linalg.lstsq, the box QP
against its KKT conditions and against the closed form when no bound is active."""

import numpy as np
import torch

from acship.plant.actuators.allocation import (
    BoxQP,
    allocate_box_qp,
    allocate_unconstrained,
    pseudo_inverse,
    qp_matrices,
)
from acship.plant.actuators.cybership2 import CyberShip2ActuatorParams, configuration_matrix

D = torch.float64
Bc = configuration_matrix(CyberShip2ActuatorParams())           # (3, 5), CyberShip II
W = torch.tensor([1.0, 1.0, 4.0, 2.0, 2.0], dtype=D)


def test_pseudo_inverse_formula_by_hand():
    """A 1 x 2 case: B = [1, 1], W = diag(1, 3): f = W^-1 B^T / (B W^-1 B^T) tau = [3/4, 1/4] tau."""
    B = torch.tensor([[1.0, 1.0]], dtype=D)
    got = pseudo_inverse(B, torch.tensor([1.0, 3.0], dtype=D))
    assert torch.allclose(got, torch.tensor([[0.75], [0.25]], dtype=D), atol=1e-15, rtol=0)


def test_pseudo_inverse_against_lstsq():
    g = np.random.default_rng(0)
    tau = g.normal(size=(20, 3)) * 3
    B = Bc.numpy()
    f_t = allocate_unconstrained(torch.tensor(tau), Bc).numpy()
    for i in range(20):          # W = I: the minimum-norm solution of B f = tau
        f_ls = np.linalg.lstsq(B, tau[i], rcond=None)[0]
        assert np.abs(f_t[i] - f_ls).max() <= 1e-12
    # weighted: f = W^-1/2 g, g the minimum-norm solution of (B W^-1/2) g = tau
    Wn = W.numpy()
    f_w = allocate_unconstrained(torch.tensor(tau), Bc, W).numpy()
    for i in range(20):
        gmin = np.linalg.lstsq(B / np.sqrt(Wn), tau[i], rcond=None)[0]
        assert np.abs(f_w[i] - gmin / np.sqrt(Wn)).max() <= 1e-12
    assert np.abs(f_w @ B.T - tau).max() <= 1e-12          # the demand is met exactly


def test_soft_constraint_closed_form():
    """With a finite Q: W^-1 B^T (B W^-1 B^T + Q^-1)^-1 = (W + B^T Q B)^-1 B^T Q (matrix inversion lemma)."""
    Q = torch.tensor([10.0, 20.0, 5.0], dtype=D)
    lhs = pseudo_inverse(Bc, W, Q)
    rhs = torch.linalg.solve(torch.diag(W) + Bc.T @ torch.diag(Q) @ Bc, Bc.T @ torch.diag(Q))
    assert torch.allclose(lhs, rhs, atol=1e-13, rtol=0)


def _kkt(P, q, lo, hi, f, y, tol):
    """Stationarity P f + q + y = 0; primal lo <= f <= hi; dual y >= 0 at hi, <= 0 at lo, 0 inside;
    complementarity y_i (f_i - bound_i) = 0."""
    assert np.abs(P @ f + q + y).max() <= tol * (1 + np.abs(q).max())
    assert (f >= lo - 1e-12).all() and (f <= hi + 1e-12).all()
    yp, ym = np.maximum(y, 0), np.minimum(y, 0)
    assert np.abs(yp * (hi - f)).max() <= tol * (1 + np.abs(q).max())
    assert np.abs(ym * (f - lo)).max() <= tol * (1 + np.abs(q).max())


def test_box_qp_kkt_and_saturation():
    g = np.random.default_rng(1)
    n = 40
    tau = torch.tensor(g.normal(size=(n, 3)) * np.array([6.0, 3.0, 1.5]), dtype=D)
    lo = torch.tensor(np.tile([-5.0, -5.0, -0.2, -1.0, -1.0], (n, 1)), dtype=D)
    hi = torch.tensor(np.tile([4.0, 4.0, 0.2, 1.0, 1.0], (n, 1)), dtype=D)
    Q = torch.full((3,), 1e4, dtype=D)
    qp = BoxQP(Bc, W, Q)
    f, y, ok = qp.solve(tau, lo, hi)
    assert ok.all()
    P, q = qp_matrices(tau.numpy(), Bc.numpy(), W.numpy(), Q.numpy())
    active = 0
    for i in range(n):
        _kkt(P, q[i], lo[i].numpy(), hi[i].numpy(), f[i].numpy(), y[i].numpy(), 1e-9)
        active += int((np.abs(y[i].numpy()) > 0).any())
    assert 5 < active < n                                    # both kinds of ships are in the sample
    # a ship with no active bound: the QP's answer is the closed form of the same cost
    free = (y.abs().max(-1).values == 0).nonzero()[:, 0]
    closed = allocate_unconstrained(tau[free], Bc, W, Q)
    assert (f[free] - closed).abs().max() <= 1e-10


def test_infeasible_demand_is_saturation_not_error():
    tau = torch.tensor([[60.0, 60.0, 15.0], [1.0, 0.1, 0.05]], dtype=D)
    lo = torch.tensor([[-5.0, -5.0, -0.2, -1.0, -1.0]] * 2, dtype=D)
    hi = torch.tensor([[4.0, 4.0, 0.2, 1.0, 1.0]] * 2, dtype=D)
    f, sat = allocate_box_qp(tau, Bc, lo, hi, W)
    assert sat.tolist() == [True, False]
    assert torch.allclose(f[0, :2], torch.tensor([4.0, 4.0], dtype=D), atol=1e-12, rtol=0)
    assert (f[1] @ Bc.T - tau[1]).abs().max() <= 1e-6


def test_box_qp_ship_i_of_b():
    g = np.random.default_rng(2)
    tau = torch.tensor(g.normal(size=(6, 3)) * 5, dtype=D)
    lo = torch.full((6, 5), -2.0, dtype=D)
    hi = torch.full((6, 5), 2.0, dtype=D)
    qp = BoxQP(Bc, W, torch.full((3,), 1e6, dtype=D))
    f_all, _, ok_all = qp.solve(tau, lo, hi)
    f_one, _, ok_one = BoxQP(Bc, W, torch.full((3,), 1e6, dtype=D)).solve(tau[3:4], lo[3:4], hi[3:4])
    assert ok_all.all() and ok_one.all()                 # polished: exact, whatever the batch
    assert (f_all[3:4] - f_one).abs().max() <= 1e-12
