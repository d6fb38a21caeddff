"""The HDP learner (paper Sect. 2.2-2.5, Table 2; D17-D29) against numbers derived in this file.

The reference is the paper's closed form written out in numpy, ship by ship, with
no use of the library: the networks (eq. 31-34, 41-44), the critic error (eq. 29,
D23 `hdp` and `direct-hdp`), its gradients (eq. 35-36), the actor error and its
gradient through the critic (eq. 45-48, D24), the two step rules (D25), weight
renormalisation (D25), the inner loops with their tolerances and caps (D26), the
learning-rate schedule (D28) and the reward (D22).  The library's autograd
gradients are also checked against central finite differences of the numpy
forward pass.  Closed-loop checks (D16, D17, D23, fixed-pd) recompute what they
assert from the recorded eta and the analytic case-2 path.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from acship.config import LearnerConfig, load_config
from acship.engine.runner import simulate
from acship.learning import HDPLearner, build_learner
from acship.learning.rules import learning_rate

F64 = torch.float64
ROOT = Path(__file__).resolve().parent.parent
CASE2 = ROOT / "research" / "configs" / "case2_actdc.toml"
ZETA, P_W, EPS = 0.92, 0.1, 1e-8     # Table 2 / D23, D22, D25
KEYS = ("W_a1", "W_a2", "W_c1", "W_c2")
SHAPES = {"W_a1": (12, 10), "W_a2": (10, 3), "W_c1": (15, 12), "W_c2": (12, 1)}


# ============================================================================
# The numpy reference (one ship at a time; independent of acship)
# ============================================================================

def sig(z):
    """eq. 31 / D19: (1 - e^-z) / (1 + e^-z), written as printed (|z| stays small here)."""
    return (1.0 - np.exp(-z)) / (1.0 + np.exp(-z))


def dsig(s):
    """sigma'(z) from s = sigma(z): (1 - s^2) / 2 (D19)."""
    return 0.5 * (1.0 - s * s)


def np_actor(W, q, scale=1.0):
    """eq. 41-44 and D17: u_AC = scale * sigma(W_a2^T sigma(W_a1^T q)); returns (u, theta_a, a)."""
    th = sig(q @ W["W_a1"] + W.get("b_a1", 0.0))                    # eq. 41-42
    a = sig(th @ W["W_a2"] + W.get("b_a2", 0.0))                    # eq. 43-44
    return scale * a, th, a


def np_critic(W, c):
    """eq. 32-34: J = W_c2^T sigma(W_c1^T c); returns (J, theta_c)."""
    th = sig(c @ W["W_c1"] + W.get("b_c1", 0.0))
    return float(th @ W["W_c2"][:, 0] + W.get("b_c2", np.zeros(1))[0]), th


def np_reward(q, u):
    """eq. 24 / D22: r = g^T P g, g = [q; u_AC], P = 0.1 I."""
    g = np.concatenate([q, u])
    return float(g @ (P_W * np.eye(15)) @ g)


def critic_grad(W, x):
    """dJ(x)/dW_c2 (eq. 35: theta_c) and dJ(x)/dW_c1 (eq. 36: x_i w_c2,j sigma'_j)."""
    _, th = np_critic(W, x)
    return {"W_c2": th[:, None].copy(), "W_c1": np.outer(x, W["W_c2"][:, 0] * dsig(th))}


def actor_grad(W, q, scale, exact):
    """de_a/dW_a for e_a = J(q, u_AC(q)) (eq. 45), through the critic (eq. 47-48, D24).

    dJ/du_k = sum_j w_c2,j alpha_jk, alpha_jk = sigma'(phi_cj) w_c1[n+k, j] (eq. 48);
    du_k/dgamma_k = scale * sigma'(gamma_k) (exact) or scale (eq47-literal drops sigma').
    """
    u, th_a, a = np_actor(W, q, scale)
    _, th_c = np_critic(W, np.concatenate([q, u]))
    alpha = dsig(th_c)[:, None] * W["W_c1"][12:, :].T             # (12, 3), eq. 48
    dJdu = W["W_c2"][:, 0] @ alpha                                 # (3,)
    delta = dJdu * scale * (dsig(a) if exact else 1.0)             # dJ/dgamma
    return {"W_a2": np.outer(th_a, delta),
            "W_a1": np.outer(q, dsig(th_a) * (W["W_a2"] @ delta))}


def np_step(grads, e, rho, rule):
    """D25: delta = -rho e g / (eps + ||g||^2) (nlms) or -rho e g (plain); norm over the network."""
    s = sum(float((g * g).sum()) for g in grads.values())
    k = 1.0 / (EPS + s) if rule == "nlms" else 1.0
    return {n: -rho * e * g * k for n, g in grads.items()}


def np_renorm(W, names, thr):
    """D25 weight_renorm: a stepped matrix with max |w| > thr is divided by max |w|."""
    for n in names:
        m = np.abs(W[n]).max()
        if m > thr:
            W[n] = W[n] / m


def np_learner_step(W0, q, c_prev, J_prev, o):
    """One control step of D27 for one ship: critic loop then actor loop (D26), numpy only.

    o: dict with rule, target, cstep, astep, exact, scale, rho, n_c, n_a, tol_c, tol_a, renorm.
    """
    W = {k: v.copy() for k, v in W0.items()}
    rho, scale = o["rho"], o["scale"]
    u0, _, _ = np_actor(W, q, scale)
    r = np_reward(q, u0)
    c_now = np.concatenate([q, u0])
    train_c = ["W_c2"] if o["rule"] == "paper" else ["W_c1", "W_c2"]
    train_a = ["W_a2"] if o["rule"] == "paper" else ["W_a1", "W_a2"]

    def e_c_of(W):
        if o["target"] == "hdp":   # D23: target zeta J(c(t)) + r held (start-of-loop weights)
            return target - np_critic(W, c_prev)[0]
        return ZETA * np_critic(W, c_now)[0] + r - J_prev   # D23 direct-hdp: J(t-h) stored, held

    def e_c_grad(W):
        if o["target"] == "hdp":
            return {k: -v for k, v in critic_grad(W, c_prev).items()}
        return {k: ZETA * v for k, v in critic_grad(W, c_now).items()}

    target = ZETA * np_critic(W, c_now)[0] + r
    n_c, e_c0 = 0, None
    if c_prev is not None:
        for _ in range(o["n_c"]):
            e = e_c_of(W)
            e_c0 = e if e_c0 is None else e_c0
            if not 0.5 * e * e > o["tol_c"]:
                break
            g = e_c_grad(W)
            d = np_step({k: g[k] for k in train_c}, e, rho, o["cstep"])
            for k in train_c:
                W[k] = W[k] + d[k]
            if o["renorm"]:
                np_renorm(W, train_c, 1.5)
            n_c += 1
    n_a, e_a0 = 0, None
    for _ in range(o["n_a"]):
        u, _, _ = np_actor(W, q, scale)
        e = np_critic(W, np.concatenate([q, u]))[0]                    # eq. 45, O_d = 0
        e_a0 = e if e_a0 is None else e_a0
        if not 0.5 * e * e > o["tol_a"]:
            break
        g = actor_grad(W, q, scale, o["exact"])
        d = np_step({k: g[k] for k in train_a}, e, rho, o["astep"])
        for k in train_a:
            W[k] = W[k] + d[k]
        if o["renorm"]:
            np_renorm(W, train_a, 1.5)
        n_a += 1
    u, _, _ = np_actor(W, q, scale)                                     # D27: the updated actor
    J = np_critic(W, np.concatenate([q, u]))[0]
    return dict(W=W, u=u, J=J, r=r, e_c=0.0 if e_c0 is None else e_c0, e_a=e_a0, n_c=n_c, n_a=n_a,
                c_now=c_now, target=target)


# ============================================================================
# Set-up helpers
# ============================================================================

def tiny_example(B=2, seed=1234, w_range=0.6):
    """Weights, q(t), c(t-h), J(t-h) written down by a fixed numpy RNG (not the library's init)."""
    rng = np.random.default_rng(seed)
    W = {k: rng.uniform(-w_range, w_range, size=(B,) + SHAPES[k]) for k in KEYS}
    q = rng.uniform(-1.0, 1.0, size=(B, 12))
    c_prev = np.concatenate([rng.uniform(-1.0, 1.0, size=(B, 12)), rng.uniform(-0.5, 0.5, size=(B, 3))], -1)
    J_prev = rng.uniform(-0.5, 0.5, size=B)
    return W, q, c_prev, J_prev


def make_learner(W, c_prev=None, J_prev=None, k_global=0, **lc_fields):
    B = next(iter(W.values())).shape[0]
    lc = LearnerConfig(**lc_fields)
    ln = HDPLearner(lc, B, 0, F64, "cpu")
    ln.load({k: torch.tensor(v) for k, v in W.items()})
    if c_prev is not None:
        ln.c_prev = torch.tensor(c_prev, dtype=F64)
    if J_prev is not None:
        ln.J_prev = torch.tensor(J_prev, dtype=F64)
    ln.k_global = k_global
    return ln


def ship(W, b):
    return {k: v[b] for k, v in W.items()}


def case2(*overrides, duration=0.1, batch=1, seed=0):
    return load_config(CASE2, [f"sim.duration={duration}", *overrides], batch=batch, seed=seed)


def path_case2(t):
    """Case 2 (D10): x_d = 3, y_d = 5 sin(pi t / 15), psi_d = 0.01 pi t, and derivatives, (N, 3) each."""
    w = math.pi / 15.0
    z = np.zeros_like(t)
    eta_d = np.stack([3.0 + z, 5.0 * np.sin(w * t), 0.01 * math.pi * t], -1)
    eta_d_dot = np.stack([z, 5.0 * w * np.cos(w * t), 0.01 * math.pi + z], -1)
    eta_d_ddot = np.stack([z, -5.0 * w * w * np.sin(w * t), z], -1)
    return eta_d, eta_d_dot, eta_d_ddot


def errors_from_recording(a, h=0.02):
    """e = eta_d - eta (yaw wrapped, D15), e_dot = eta_d_dot - (eta_k - eta_{k-1}) / h (D13, D14)."""
    eta = a["eta"][:-1]                                           # (T, B, 3): samples at the inputs
    T = eta.shape[0]
    t = np.arange(T) * h
    eta_d, eta_d_dot, eta_d_ddot = path_case2(t)
    assert np.allclose(a["eta_d"][:T, 0], eta_d, atol=1e-12)     # the recorded path is case 2's
    e = eta_d[:, None] - eta
    e[..., 2] = (e[..., 2] + math.pi) % (2 * math.pi) - math.pi
    eta_prev = np.concatenate([eta[:1], eta[:-1]], 0)            # D14: eta(-h) = eta(0)
    e_dot = eta_d_dot[:, None] - (eta - eta_prev) / h
    return e, e_dot, eta, eta_d_ddot


OPTS = dict(n_c=1, n_a=1, tol_c=0.0, tol_a=0.0)
K_GLOBAL = 12                       # rho = 0.2 - 0.01 * floor(12 / 5) = 0.18 (D28)
RHO = 0.18


# ============================================================================
# One critic step and one actor step, every rule and step option (eq. 29-48, D23-D25)
# ============================================================================

@pytest.mark.parametrize("target", ["hdp", "direct-hdp"])
@pytest.mark.parametrize("rule", ["paper", "backprop"])
@pytest.mark.parametrize("cstep", ["nlms", "plain"])
@pytest.mark.parametrize("astep", ["nlms", "plain"])
@pytest.mark.parametrize("grad", ["exact", "eq47-literal"])
def test_one_step_equals_closed_form(target, rule, cstep, astep, grad):
    """B = 2 ships with their own weights; n_c = n_a = 1, tolerances 0, rho = 0.18 (k = 12, D28):
    r (D22), e_c (eq. 29, D23), e_a (eq. 45), the stepped weights (eq. 35-38, 47-48, D24, D25),
    the final u_AC and J (D27) equal the numpy closed form."""
    W, q, c_prev, J_prev = tiny_example()
    ln = make_learner(W, c_prev, J_prev, K_GLOBAL, rule=rule, critic_target=target, critic_step=cstep,
                      actor_step=astep, actor_gradient=grad, implementation="generic", **OPTS)
    u, st = ln.step(torch.tensor(q))
    out = ln.export()
    o = dict(rule=rule, target=target, cstep=cstep, astep=astep, exact=grad == "exact", scale=1.0, rho=RHO,
             renorm=False, **OPTS)
    for b in range(2):
        ref = np_learner_step(ship(W, b), q[b], c_prev[b], J_prev[b], o)
        assert st["r"][b].item() == pytest.approx(ref["r"], rel=1e-13)
        assert st["e_c"][b].item() == pytest.approx(ref["e_c"], rel=1e-12)
        assert st["e_a"][b].item() == pytest.approx(ref["e_a"], rel=1e-12)
        assert int(st["n_critic_steps"][b]) == 1 and int(st["n_actor_steps"][b]) == 1
        assert st["rho_c"][b].item() == st["rho_a"][b].item() == pytest.approx(RHO, abs=1e-15)
        for k in KEYS:
            np.testing.assert_allclose(out[k][b], ref["W"][k], rtol=0, atol=1e-13, err_msg=k)
        np.testing.assert_allclose(u[b].numpy(), ref["u"], rtol=0, atol=1e-13)
        assert st["J"][b].item() == pytest.approx(ref["J"], abs=1e-13)
        # the step really moved the trainable weights and nothing else
        moved = {k for k in KEYS if not np.array_equal(out[k][b], W[k][b])}
        assert moved == ({"W_a2", "W_c2"} if rule == "paper" else set(KEYS))
    # the stored state for the next step (D27): c(t) = [q; final u_AC], J(c(t)) with the final weights
    np.testing.assert_allclose(ln.c_prev.numpy(), np.concatenate([q, u.numpy()], -1), atol=0)
    np.testing.assert_allclose(ln.J_prev.numpy(), st["J"].numpy(), atol=0)


@pytest.mark.parametrize("cstep", ["nlms", "plain"])
@pytest.mark.parametrize("astep", ["nlms", "plain"])
@pytest.mark.parametrize("grad", ["exact", "eq47-literal"])
def test_fast_path_one_step_equals_closed_form(cstep, astep, grad):
    """The same closed form for the fast path (paper + hdp).  Its stored state comes from a
    first step with learning off (D27: c(t - h) = [q(t - h); u_AC(t - h)]), not from attributes."""
    W, q, c_any, _ = tiny_example(seed=77)
    q_prev = c_any[:, :12]
    lc = LearnerConfig(implementation="fast", critic_step=cstep, actor_step=astep, actor_gradient=grad, **OPTS)
    ln = build_learner(lc, 2, 0, F64, "cpu")
    assert ln.implementation == "fast"
    ln.load({k: torch.tensor(v) for k, v in W.items()})
    ln.learning = False
    ln.step(torch.tensor(q_prev))
    ln.learning, ln.k_global = True, K_GLOBAL
    u, st = ln.step(torch.tensor(q))
    out = ln.export()
    o = dict(rule="paper", target="hdp", cstep=cstep, astep=astep, exact=grad == "exact", scale=1.0, rho=RHO,
             renorm=False, **OPTS)
    for b in range(2):
        w = ship(W, b)
        c_prev = np.concatenate([q_prev[b], np_actor(w, q_prev[b])[0]])
        ref = np_learner_step(w, q[b], c_prev, np_critic(w, c_prev)[0], o)
        assert st["e_c"][b].item() == pytest.approx(ref["e_c"], rel=1e-12)
        assert st["e_a"][b].item() == pytest.approx(ref["e_a"], rel=1e-12)
        for k in KEYS:
            np.testing.assert_allclose(out[k][b], ref["W"][k], rtol=0, atol=1e-13, err_msg=k)
        np.testing.assert_allclose(u[b].numpy(), ref["u"], rtol=0, atol=1e-13)
        assert st["J"][b].item() == pytest.approx(ref["J"], abs=1e-13)


def test_eq47_literal_is_eq47_as_printed():
    """paper + plain + eq47-literal: w_a2 <- w_a2 - rho theta_a [w_c^T alpha] [w_c^T theta_c]^T (eq. 47-48)."""
    W, q, c_prev, J_prev = tiny_example(seed=7)
    ln = make_learner(W, c_prev, J_prev, K_GLOBAL, rule="paper", actor_step="plain", actor_gradient="eq47-literal",
                      implementation="generic", n_c=0, n_a=1, tol_a=0.0)
    ln.step(torch.tensor(q))
    out = ln.export()
    for b in range(2):
        w = ship(W, b)
        th_a = sig(q[b] @ w["W_a1"])
        u = sig(th_a @ w["W_a2"])
        th_c = sig(np.concatenate([q[b], u]) @ w["W_c1"])
        alpha = np.array([[0.5 * (1 - th_c[j] ** 2) * w["W_c1"][12 + k, j] for k in range(3)] for j in range(12)])
        wc = w["W_c2"][:, 0]
        expected = w["W_a2"] - RHO * np.outer(th_a, wc @ alpha) * (wc @ th_c)
        np.testing.assert_allclose(out["W_a2"][b], expected, rtol=0, atol=1e-14)


def test_action_scale_and_weight_renorm_closed_form():
    """D17 action_scale = 1.7 and D25 weight_renorm (weights large enough that the rescale fires)."""
    W, q, c_prev, J_prev = tiny_example(seed=99, w_range=2.0)
    for rule in ("paper", "backprop"):
        ln = make_learner(W, c_prev, J_prev, K_GLOBAL, rule=rule, action_scale=1.7, weight_renorm=True,
                          critic_step="plain", actor_step="plain", implementation="generic", **OPTS)
        u, st = ln.step(torch.tensor(q))
        out = ln.export()
        o = dict(rule=rule, target="hdp", cstep="plain", astep="plain", exact=True, scale=1.7, rho=RHO,
                 renorm=True, **OPTS)
        fired = 0
        for b in range(2):
            ref = np_learner_step(ship(W, b), q[b], c_prev[b], J_prev[b], o)
            for k in KEYS:
                np.testing.assert_allclose(out[k][b], ref["W"][k], rtol=0, atol=1e-13, err_msg=f"{rule} {k}")
            np.testing.assert_allclose(u[b].numpy(), ref["u"], atol=1e-13)
            fired += sum(np.abs(out[k][b]).max() == pytest.approx(1.0, abs=1e-15) for k in ("W_a2", "W_c2"))
        assert fired >= 1   # at least one matrix was rescaled to max |w| = 1


# ============================================================================
# Autograd gradients vs central finite differences
# ============================================================================

def fd_grad(f, W, names, h=1e-6):
    out = {}
    for n in names:
        g = np.zeros_like(W[n])
        for idx in np.ndindex(W[n].shape):
            Wp = {k: v.copy() for k, v in W.items()}
            Wm = {k: v.copy() for k, v in W.items()}
            Wp[n][idx] += h
            Wm[n][idx] -= h
            g[idx] = (f(Wp) - f(Wm)) / (2 * h)
        out[n] = g
    return out


@pytest.mark.parametrize("bias", [False, True])
@pytest.mark.parametrize("target", ["hdp", "direct-hdp"])
def test_autograd_matches_finite_differences(target, bias):
    W, q, c_prev, J_prev = tiny_example(B=1, seed=5)
    if bias:
        rng = np.random.default_rng(55)
        for k, n in (("b_a1", 10), ("b_a2", 3), ("b_c1", 12), ("b_c2", 1)):
            W[k] = rng.uniform(-0.5, 0.5, size=(1, n))
    ln = make_learner(W, c_prev, J_prev, rule="backprop", critic_target=target, bias=bias,
                      implementation="generic")
    w = ship(W, 0)
    qt = torch.tensor(q)
    with torch.no_grad():
        u0 = ln.policy(qt)
    u0n, _, _ = np_actor(w, q[0])
    np.testing.assert_allclose(u0.numpy()[0], u0n, atol=1e-14)
    r = np_reward(q[0], u0n)
    c_now = np.concatenate([q[0], u0n])
    # critic: e_c(W_c) as a function of the critic's weights (D23)
    ln.target.prepare(ln.critic, torch.cat([qt, u0], -1), torch.tensor(c_prev), torch.tensor([r], dtype=F64),
                      torch.tensor(J_prev))
    e = ln.target.error(ln.critic)
    cnames = [n for n in ("W_c1", "b_c1", "W_c2", "b_c2") if n in w]
    grads = torch.autograd.grad(e.sum(), ln.critic_params)
    target_val = ZETA * np_critic(w, c_now)[0] + r

    def e_c(Wx):
        if target == "hdp":
            return target_val - np_critic(Wx, c_prev[0])[0]
        return ZETA * np_critic(Wx, c_now)[0] + r - J_prev[0]

    assert e.item() == pytest.approx(e_c(w), rel=1e-12)
    fd = fd_grad(e_c, w, cnames)
    assert len(grads) == len(cnames)
    for n, g in zip(cnames, grads):     # parameter order W1, b1, W2, b2
        np.testing.assert_allclose(g.numpy()[0], fd[n], rtol=0, atol=1e-8, err_msg=n)
    # actor: e_a(W_a) = J(q, u_AC(q; W_a)) (eq. 45), exact gradient (D24)
    anames = [n for n in ("W_a1", "b_a1", "W_a2", "b_a2") if n in w]
    e_a = ln.critic(torch.cat([qt, ln.policy(qt)], -1))[:, 0]
    grads = torch.autograd.grad(e_a.sum(), ln.actor_params)

    def e_a_np(Wx):
        u, _, _ = np_actor(Wx, q[0])
        return np_critic(Wx, np.concatenate([q[0], u]))[0]

    fd = fd_grad(e_a_np, w, anames)
    for n, g in zip(anames, grads):
        np.testing.assert_allclose(g.numpy()[0], fd[n], rtol=0, atol=1e-8, err_msg=n)
    if not bias:   # and the closed form of eq. 47-48 agrees with both
        cf = actor_grad(w, q[0], 1.0, exact=True)
        for n in ("W_a1", "W_a2"):
            np.testing.assert_allclose(fd[n], cf[n], atol=1e-8)


def test_eq47_literal_gradient_differs_from_finite_differences():
    """D24 eq47-literal drops the actor output's sigma': its autograd gradient is the closed form
    without that factor, so it is NOT the true derivative (a test that the option does something)."""
    W, q, c_prev, J_prev = tiny_example(B=1, seed=5)
    ln = make_learner(W, rule="backprop", actor_gradient="eq47-literal", implementation="generic")
    qt = torch.tensor(q)
    e_a = ln.critic(torch.cat([qt, ln.policy(qt)], -1))[:, 0]
    g1, g2 = torch.autograd.grad(e_a.sum(), ln.actor_params)
    cf = actor_grad(ship(W, 0), q[0], 1.0, exact=False)
    exact = actor_grad(ship(W, 0), q[0], 1.0, exact=True)
    np.testing.assert_allclose(g1.numpy()[0], cf["W_a1"], atol=1e-14)
    np.testing.assert_allclose(g2.numpy()[0], cf["W_a2"], atol=1e-14)
    assert np.abs(g2.numpy()[0] - exact["W_a2"]).max() > 1e-3
    # the forward pass is unchanged: u_AC = sigma(gamma) (eq. 44)
    np.testing.assert_allclose(ln.policy(qt).detach().numpy()[0], np_actor(ship(W, 0), q[0])[0], atol=1e-15)


# ============================================================================
# paper + nlms: one critic step shrinks e_c by 1 - rho ||g||^2 / (eps + ||g||^2) (D25)
# ============================================================================

@pytest.mark.parametrize("n_steps", [1, 4])
@pytest.mark.parametrize("target", ["hdp", "direct-hdp"])
def test_nlms_critic_step_shrinks_e_c_exactly(target, n_steps):
    W, q, c_prev, J_prev = tiny_example(seed=21)
    ln = make_learner(W, c_prev, J_prev, K_GLOBAL, rule="paper", critic_target=target, critic_step="nlms",
                      implementation="generic", n_c=n_steps, tol_c=0.0, n_a=0)
    _, st = ln.step(torch.tensor(q))
    out = ln.export()
    for b in range(2):
        w = ship(W, b)
        u0, _, _ = np_actor(w, q[b])
        r = np_reward(q[b], u0)
        c_now = np.concatenate([q[b], u0])
        wn = dict(w, W_c2=out["W_c2"][b])
        if target == "hdp":
            g = -sig(c_prev[b] @ w["W_c1"])                       # de_c/dW_c2 = -theta_c(t-h)
            e0 = ZETA * np_critic(w, c_now)[0] + r - np_critic(w, c_prev[b])[0]
            e1 = ZETA * np_critic(w, c_now)[0] + r - np_critic(wn, c_prev[b])[0]
        else:
            g = ZETA * sig(c_now @ w["W_c1"])                     # de_c/dW_c2 = zeta theta_c(t)
            e0 = ZETA * np_critic(w, c_now)[0] + r - J_prev[b]
            e1 = ZETA * np_critic(wn, c_now)[0] + r - J_prev[b]
        s = g @ g
        assert st["e_c"][b].item() == pytest.approx(e0, rel=1e-12)
        assert e1 / e0 == pytest.approx((1.0 - RHO * s / (EPS + s)) ** n_steps, rel=1e-11)
        assert int(st["n_critic_steps"][b]) == n_steps
        # frozen W_c1 and the actor (n_a = 0) untouched
        assert np.array_equal(out["W_c1"][b], W["W_c1"][b]) and np.array_equal(out["W_a2"][b], W["W_a2"][b])


def test_no_critic_step_at_the_first_control_step():
    """D23: no critic step at k = 0 (no c(t - h)); the critic's weights are unchanged."""
    W, q, _, _ = tiny_example()
    ln = make_learner(W, rule="backprop", implementation="generic", n_a=0)
    _, st = ln.step(torch.tensor(q))
    assert st["n_critic_steps"].tolist() == [0, 0] and st["e_c"].tolist() == [0.0, 0.0]
    out = ln.export()
    assert all(np.array_equal(out[k], W[k]) for k in KEYS)


# ============================================================================
# D26: inner loops stop at the tolerance or the cap, per ship
# ============================================================================

@pytest.mark.parametrize("impl", ["generic", "fast"])
@pytest.mark.parametrize("early_exit", ["always", "never"])
def test_inner_loops_stop_per_ship(impl, early_exit):
    """B = 2: ship 0's critic output weights are 0 (J = 0 everywhere) and its q tiny, so
    E_c = r^2 / 2 and E_a = 0 are below tolerance from the start; ship 1 is not."""
    W, q, c_prev, _ = tiny_example(seed=3)
    W["W_c2"][0] = 0.0
    W["W_a2"][0] *= 5.0          # max |w| > 1.5: weight_renorm (generic) must still leave ship 0 alone
    renorm = impl == "generic"
    q[0] *= 1e-3
    q_prev = c_prev[:, :12].copy()
    q_prev[0] *= 1e-3
    lc = LearnerConfig(implementation=impl, early_exit=early_exit, n_a=3, weight_renorm=renorm)   # n_c 100, tol 1e-6
    ln = build_learner(lc, 2, 0, F64, "cpu") if impl == "fast" else HDPLearner(lc, 2, 0, F64, "cpu")
    assert ln.implementation == impl
    ln.load({k: torch.tensor(v) for k, v in W.items()})
    # the stored c(t - h) = [q(t - h); u_AC(t - h)] comes from a step with learning off (D27)
    ln.learning = False
    ln.step(torch.tensor(q_prev))
    ln.learning = True
    c_prev = np.stack([np.concatenate([q_prev[b], np_actor(ship(W, b), q_prev[b])[0]]) for b in range(2)])
    J_prev = np.array([np_critic(ship(W, b), c_prev[b])[0] for b in range(2)])
    _, st = ln.step(torch.tensor(q))
    out = ln.export()
    # ship 0: met both tolerances before any step, so nothing moved, bit for bit
    assert int(st["n_critic_steps"][0]) == 0 and int(st["n_actor_steps"][0]) == 0
    assert 0.5 * st["e_c"][0].item() ** 2 <= 1e-6
    assert all(np.array_equal(out[k][0], W[k][0]) for k in KEYS)
    # ship 1: the numpy loops of D26 (critic stops on its tolerance, actor on its cap n_a = 3)
    o = dict(rule="paper", target="hdp", cstep="nlms", astep="plain", exact=True, scale=1.0, rho=0.2,
             n_c=100, n_a=3, tol_c=1e-6, tol_a=1e-6, renorm=renorm)
    assert np.abs(out["W_a2"][0]).max() > 1.5
    ref = np_learner_step(ship(W, 1), q[1], c_prev[1], J_prev[1], o)
    assert 1 < ref["n_c"] < 100 and ref["n_a"] == 3
    # and the critic count is the closed form: first n with (e0 a^n)^2 / 2 <= T_c, a = 1 - rho s / (eps + s)
    s = float((sig(c_prev[1] @ W["W_c1"][1]) ** 2).sum())
    a = 1.0 - 0.2 * s / (EPS + s)
    assert ref["n_c"] == math.ceil(math.log(math.sqrt(2e-6) / abs(ref["e_c"])) / math.log(a))
    assert int(st["n_critic_steps"][1]) == ref["n_c"] and int(st["n_actor_steps"][1]) == 3
    for k in KEYS:
        np.testing.assert_allclose(out[k][1], ref["W"][k], rtol=0, atol=1e-12, err_msg=k)
    assert not np.array_equal(out["W_c2"][1], W["W_c2"][1]) and not np.array_equal(out["W_a2"][1], W["W_a2"][1])


# ============================================================================
# Ship independence
# ============================================================================

@pytest.mark.parametrize("rule", ["paper", "backprop"])
def test_ship_alone_equals_ship_in_batch_learner(rule):
    """Ship 2 of a batch of 3 (the others stopping at other inner steps) learns exactly as alone."""
    W, _, _, _ = tiny_example(B=3, seed=11)
    rng = np.random.default_rng(12)
    qs = rng.uniform(-1, 1, size=(6, 3, 12))
    kw = dict(rule=rule, implementation="generic", n_c=100, n_a=10, tol_a=1e-4)
    big = make_learner(W, **kw)
    alone = make_learner({k: v[2:3] for k, v in W.items()}, **kw)
    counts = set()
    for qk in qs:
        ub, sb = big.step(torch.tensor(qk))
        ua, sa = alone.step(torch.tensor(qk[2:3]))
        assert torch.equal(ub[2:3], ua)
        for key in ("J", "e_c", "e_a", "n_critic_steps", "n_actor_steps"):
            assert torch.equal(sb[key][2:3], sa[key]), key
        counts |= {tuple(sb["n_critic_steps"].tolist()), tuple(sb["n_actor_steps"].tolist())}
    assert any(len(set(c)) > 1 for c in counts)     # the ships did stop at different inner steps
    eb, ea = big.export(), alone.export()
    for k in KEYS:
        assert np.array_equal(eb[k][2:3], ea[k]), k


def test_ship_alone_equals_ship_in_batch_run():
    """Closed loop (case 2, seed 3, 0.2 s, generic path): ship 0 alone vs in a batch of 3."""
    kw = dict(duration=0.2, seed=3)
    ra = simulate(case2('controller.learner.implementation="generic"', batch=1, **kw))
    rb = simulate(case2('controller.learner.implementation="generic"', batch=3, **kw))
    for key in ("u_ac", "J", "U", "n_critic_steps", "n_actor_steps"):
        np.testing.assert_array_equal(ra.arrays[key][:, 0], rb.arrays[key][:, 0], err_msg=key)
    fa, fb = ra.extra["weights_files"]["weights_final.npz"], rb.extra["weights_files"]["weights_final.npz"]
    for k in KEYS:
        np.testing.assert_array_equal(fa[k][0], fb[k][0], err_msg=k)
    assert not np.array_equal(fb["W_a2"][0], fb["W_a2"][1])    # the ships do have their own weights


# ============================================================================
# Frozen layers (D21, D29)
# ============================================================================

@pytest.mark.parametrize("rule, impl", [("paper", "generic"), ("paper", "auto"), ("backprop", "generic")])
def test_frozen_layers_bit_for_bit(rule, impl):
    """D21, D29: with `paper` W_a1 and W_c1 keep their initial values bit for bit; with `backprop` they learn."""
    res = simulate(case2(f'controller.learner.rule="{rule}"', f'controller.learner.implementation="{impl}"',
                         duration=0.1, batch=2))
    w0, w1 = res.extra["weights_files"]["weights_init.npz"], res.extra["weights_files"]["weights_final.npz"]
    from conftest import expected_implementation

    assert res.extra["learner_implementation"] == expected_implementation(res.config)
    assert impl == "generic" or res.extra["learner_implementation"] in ("fused", "fast")
    for k in KEYS:
        assert w0[k].shape == w1[k].shape == (2,) + SHAPES[k]
    # D21: the initial weights lie in [-0.2, 0.2]
    assert all(np.abs(w0[k]).max() <= 0.2 for k in KEYS)
    for k in ("W_a2", "W_c2"):
        assert (w1[k] != w0[k]).all(axis=(1, 2)).any() and not np.array_equal(w1[k], w0[k])
    for k in ("W_a1", "W_c1"):
        if rule == "paper":
            assert np.array_equal(w1[k], w0[k]), k
        else:
            assert not np.array_equal(w1[k][0], w0[k][0]) and not np.array_equal(w1[k][1], w0[k][1]), k
    # the recorded output weights over time end at the final weights
    assert res.arrays["W_c2_t"].shape == (5, 2, 12, 1) and res.arrays["W_a2_t"].shape == (5, 2, 10, 3)
    np.testing.assert_array_equal(res.arrays["W_c2_t"][-1], w1["W_c2"])
    np.testing.assert_array_equal(res.arrays["W_a2_t"][-1], w1["W_a2"])


# ============================================================================
# D28: learning-rate schedule
# ============================================================================

def test_learning_rate_schedule_function():
    expected = {0: 0.2, 4: 0.2, 5: 0.19, 9: 0.19, 10: 0.18, 95: 0.01, 99: 0.01, 100: 0.005, 101: 0.005, 5000: 0.005}
    for k, v in expected.items():
        assert learning_rate(k) == pytest.approx(v, abs=1e-15), k


def test_learning_rate_recorded_in_a_run():
    res = simulate(case2("controller.learner.n_c=1", "controller.learner.n_a=1", duration=2.1, batch=1))
    k = np.arange(105)
    expected = np.maximum(0.005, 0.2 - 0.01 * (k // 5))           # D28, written out here
    for key in ("rho_c", "rho_a"):
        rho = res.arrays[key][:, 0]
        np.testing.assert_allclose(rho, expected, rtol=0, atol=1e-15)
    rho = res.arrays["rho_c"][:, 0]
    assert rho[:5] == pytest.approx([0.2] * 5) and rho[5] == pytest.approx(0.19)
    assert rho[95:100] == pytest.approx([0.01] * 5) and (rho[100:] == 0.005).all()


# ============================================================================
# Every learner option is selectable from a config and runs
# ============================================================================

OPTION_CASES = [
    ("actor", '"fixed-pd"'), ("gain", '"mbar"'), ("action_scale", "2.0"), ("actor_hidden", "[6, 5]"),
    ("critic_hidden", "[7, 4]"), ("bias", "true"), ("init_range", "0.3"), ("rule", '"backprop"'),
    ("critic_target", '"direct-hdp"'), ("critic_step", '"plain"'), ("actor_step", '"nlms"'),
    ("actor_gradient", '"eq47-literal"'), ("weight_renorm", "true"), ("renorm_threshold", "0.5"),
    ("nlms_eps", "1e-6"), ("zeta", "0.5"), ("reward_weight", "0.2"), ("lr_start", "0.1"),
    ("lr_decrement", "0.02"), ("lr_every", "2"), ("lr_floor", "0.05"), ("implementation", '"generic"'),
    ("implementation", '"fast"'), ("early_exit", '"always"'), ("early_exit", '"never"'), ("tol_c", "1e-3"),
    ("tol_a", "1e-3"), ("fixed_gain", "[0.5, 0.5, 0.5]"),
]


@pytest.mark.parametrize("field, value", OPTION_CASES, ids=[f"{f}={v}" for f, v in OPTION_CASES])
def test_every_option_runs(field, value):
    over = [f"controller.learner.{field}={value}", "controller.learner.n_c=8", "controller.learner.n_a=8"]
    if field == "renorm_threshold":
        over.append("controller.learner.weight_renorm=true")
    cfg = case2(*over, duration=0.08, batch=2)
    assert getattr(cfg.controller.learner, field) != getattr(LearnerConfig(), field)   # really selected
    res = simulate(cfg)
    a = res.arrays
    for key in ("u_ac", "u_tdc", "J", "e_c", "e_a", "U"):
        assert np.isfinite(a[key]).all(), key
    assert (a["n_critic_steps"][0] == 0).all()                 # D23: no critic step at k = 0
    assert (a["n_critic_steps"][1:] >= 1).all()                 # e_c != 0 afterwards (case 2 starts moving)
    assert (a["n_critic_steps"] <= 8).all() and (a["n_actor_steps"] <= 8).all()
    lc = cfg.controller.learner
    if lc.actor == "fixed-pd":
        assert (a["n_actor_steps"] == 0).all()
    else:
        assert np.abs(a["u_ac"]).max() <= lc.action_scale      # D17: u_AC in scale * [-1, 1] (sigma saturates)
    from conftest import expected_implementation

    assert res.extra["learner_implementation"] == expected_implementation(cfg)
    rho0 = {"lr_start": 0.1}.get(field, 0.2)
    assert a["rho_c"][0] == pytest.approx([rho0, rho0])
    if field == "lr_every":                                     # rho_k = 0.2 - 0.01 floor(k / 2)
        assert a["rho_c"][:, 0] == pytest.approx([0.2, 0.2, 0.19, 0.19])
    w = res.extra["weights_files"]["weights_final.npz"]
    if field == "actor_hidden":
        assert w["W_a1"].shape == (2, 12, 6) and w["W_a2"].shape == (2, 6, 5) and w["W_a3"].shape == (2, 5, 3)
    if field == "bias":
        assert w["b_a1"].shape == (2, 10) and w["b_c2"].shape == (2, 1)


def test_bad_option_names_field():
    from acship.config import ConfigError

    with pytest.raises(ConfigError, match="controller.learner.critic_target"):
        case2('controller.learner.critic_target="td"')
    with pytest.raises(ConfigError, match="controller.learner.implementation"):
        case2('controller.learner.implementation="fast"', 'controller.learner.critic_target="direct-hdp"')


# ============================================================================
# Closed-loop checks from recorded arrays: D17 gain, D16 recursion, fixed-pd actor
# ============================================================================

MBAR2 = np.array([0.5, 0.4, 0.6])     # D12, case 2


@pytest.mark.parametrize("gain", ["inverse", "mbar"])
def test_gain_on_u_ac(gain):
    """D17: U - u_TDC = Mbar^-1 u_AC (`inverse`, eq. 23) or Mbar u_AC (`mbar`)."""
    a = simulate(case2(f'controller.learner.gain="{gain}"', duration=0.1, batch=2)).arrays
    assert np.abs(a["u_ac"]).max() > 1e-3
    G = 1.0 / MBAR2 if gain == "inverse" else MBAR2
    np.testing.assert_allclose(a["U"] - a["u_tdc"], G * a["u_ac"], rtol=0, atol=1e-14)


@pytest.mark.parametrize("recursion", ["own", "applied"])
def test_tde_recursion_by_hand(recursion):
    """D16 over two steps with nonzero u_AC: eq. 17-18 with u_prev = u_TDC(t-h) (`own`) or U(t-h) (`applied`)."""
    a = simulate(case2(f'controller.tde_recursion="{recursion}"', duration=0.06, batch=2)).arrays
    h, kp, kd = 0.02, 2.0, 2.0
    e, e_dot, eta, eta_d_ddot = errors_from_recording(a, h)
    assert np.abs(a["u_ac"][:2]).min() > 1e-4                   # the actor's term is not zero
    u_prev = np.zeros((2, 3))                                   # D14: u(-h) = 0
    hist = [eta[0], eta[0]]                                     # D14: eta(-h) = eta(-2h) = eta(0)
    for k in range(3):
        eta_ddot = (eta[k] - 2 * hist[-1] + hist[-2]) / h ** 2  # eq. 18
        u_tdc = u_prev - MBAR2 * eta_ddot + MBAR2 * (eta_d_ddot[k] + kd * e_dot[k] + kp * e[k])   # eq. 17
        np.testing.assert_allclose(a["u_tdc"][k], u_tdc, rtol=1e-10, atol=1e-10, err_msg=f"k={k}")
        U = u_tdc + a["u_ac"][k] / MBAR2                        # eq. 23
        np.testing.assert_allclose(a["U"][k], U, rtol=0, atol=1e-12)
        u_prev = u_tdc if recursion == "own" else U
        hist.append(eta[k])


def test_fixed_pd_actor():
    """Ablation (i), D20: u_AC = K (e + e_dot) per axis, from e recomputed from eta and eta_d; no learning."""
    K = np.array([0.3, 0.5, 0.7])
    res = simulate(case2('controller.learner.actor="fixed-pd"', "controller.learner.fixed_gain=[0.3, 0.5, 0.7]",
                         duration=0.2, batch=2))
    a = res.arrays
    e, e_dot, _, _ = errors_from_recording(a)
    np.testing.assert_allclose(a["u_ac"], K * (e + e_dot), rtol=0, atol=1e-10)
    assert (a["n_actor_steps"] == 0).all() and np.abs(a["u_ac"]).max() > 0.1
    w0, w1 = res.extra["weights_files"]["weights_init.npz"], res.extra["weights_files"]["weights_final.npz"]
    assert np.array_equal(w0["W_a2"], w1["W_a2"])              # the actor network never learns


# ============================================================================
# D23: over a full case-2 run, |J| stays bounded with hdp and blows up with direct-hdp
# ============================================================================

class _StopAtJ(Exception):
    pass


class _WatchJ:
    """A runner log hook that stops the run once |J| passes a bound (to keep direct-hdp short)."""

    def __init__(self, bound):
        self.bound, self.max, self.ship = bound, 0.0, None

    def step(self, k, e, U, info):
        J = info["J"].abs()
        if float(J.max()) > self.max:
            self.max, self.ship = float(J.max()), int(J.argmax())
        if self.max > self.bound:
            raise _StopAtJ(k)


# Seed 0, B = 7: ship 6 is the first of these ships whose |J| passes 1e3 under direct-hdp (at step 87); ships
# 0-5 pass it only after 150 steps or more (ship 0 never does in 30 s), and no ship 0 or 1 of seeds 1-8 passed it
# within 150 steps, so B = 1 or 2 would need hundreds of generic-path steps.  On the generic path a batch of 7
# costs about what one ship costs.
D23_SEED, D23_BATCH = 0, 7


@pytest.mark.slow
def test_hdp_keeps_J_bounded_over_case2():
    """D23, the full 30 s of case 2 (seed 0, B = 7, the default fast path): |J| < 100 with hdp."""
    res = simulate(case2(duration=30.0, batch=D23_BATCH, seed=D23_SEED))
    J = res.arrays["J"]
    assert J.shape == (1500, D23_BATCH) and np.isfinite(J).all() and not res.diverged
    assert np.abs(J).max() < 100.0


@pytest.mark.slow
def test_direct_hdp_J_passes_1e3_over_case2():
    """D23, the same ships with the printed direct-hdp target (generic path): |J| passes 1e3.

    The run is the full case-2 config (30 s) but is stopped, by a runner log hook, at the first
    step where some ship's |J| exceeds 1e3 (step 87 for ship 6), to keep the test short.
    """
    watch = _WatchJ(1e3)
    cfg = case2('controller.learner.critic_target="direct-hdp"', duration=30.0, batch=D23_BATCH, seed=D23_SEED)
    assert cfg.controller.learner.implementation == "auto"       # auto falls back to the generic path
    with pytest.raises(_StopAtJ) as stop:
        simulate(cfg, log=watch)
    k = stop.value.args[0]
    assert k < 1500 and watch.max > 1e3
    assert k < 300                                                # step 87 (ship 6) when written
