"""Golden vectors per function: each piece of the fused kernel (csrc/fused.cpp), called alone through
its exported ``fused_golden_*`` function at seeded random inputs, against the Python function it
mirrors, to 1e-13 in float64 (relative to max(1, |value|)); the D26 critic count bit for bit.

The plant derivative and one RK4 step (eq. 1, D1-D6: acship/plant/cybership2.py), the TDC law
with every D12-D16 option (acship/control/tdc.py), the held disturbance with eq. 53
(acship/plant/disturbance.py), the critic count and one learner step with its critic and actor
loops (acship/learning/fast.py) and the divergence test (the runner's rule, with the reason of
acship/engine/divergence.py).  Samples are not a multiple of the kernel's lane count, so padded
blocks are covered too.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
import torch

from acship.config import load_config
from acship.control.base import Observation, Reference
from acship.control.tdc import TDCController
from acship.engine.divergence import divergence_reason
from acship.engine.step import crossed, divergence_bounds
from acship.fused import abi
from acship.learning.fast import FastHDPLearner, closed_form_steps
from acship.plant.cybership2 import ShipParams, derivative, rk4_step
from acship.plant.disturbance import Disturbance

TOL = 1e-13
N = 37                     # samples per call: several lane blocks and a padded one
FRAMES = ("paper-eq1", "inertial-force", "body-force")


def close(got, want, tol=TOL):
    """|got - want| <= tol max(1, |want|) elementwise, NaN where NaN."""
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    assert got.shape == want.shape, (got.shape, want.shape)
    assert np.array_equal(np.isnan(got), np.isnan(want))
    ok = np.isnan(want) | (np.abs(got - want) <= tol * np.maximum(1.0, np.abs(want)))
    assert ok.all(), f"max error {np.nanmax(np.abs(got - want))} at {np.argwhere(~ok)[:5].tolist()}"


def call(lib, name, *args):
    """``lib.name(*args)``: arrays by pointer (made contiguous by the caller), ints as int64, floats as double."""
    fn = getattr(lib, name)
    types, values = [], []
    for a in args:
        if isinstance(a, np.ndarray):
            assert a.flags.c_contiguous
            types.append(ctypes.c_void_p)
            values.append(a.ctypes.data)
        elif isinstance(a, (bool, int, np.integer)):
            types.append(ctypes.c_int64)
            values.append(int(a))
        else:
            types.append(ctypes.c_double)
            values.append(float(a))
    fn.argtypes, fn.restype = types, ctypes.c_int
    return fn(*values)


def arrays(**values):
    """(ip, dp): fused_run's integer and float parameter arrays (acship/fused/abi.py order); unnamed
    entries 0."""
    ip = np.zeros(len(abi.INT_PARAMS), dtype=np.int64)
    dp = np.zeros(sum(size for _, size in abi.FLOAT_PARAMS), dtype=np.float64)
    sizes = dict(abi.FLOAT_PARAMS)
    for name, v in values.items():
        if name in abi.INT_PARAMS:
            ip[abi.INT_PARAMS.index(name)] = int(v)
        else:
            off = abi.float_offset(name)
            dp[off:off + sizes[name]] = np.asarray(v, dtype=np.float64).ravel()
    return ip, dp


def plant_arrays(params: ShipParams, frame: str, **more):
    return arrays(frame=FRAMES.index(frame), M=params.M.numpy(), Minv=params.Minv.numpy(),
                  damping=params.damping.numpy(), **more)


def ship(preset: str, scale: float) -> ShipParams:
    return ShipParams.build(preset, preset, inertia_scale=scale)


def states(rng, n=N):
    """(eta, nu, U, Gamma): (n, 3) each, psi over several turns, speeds of either sign."""
    eta = rng.uniform(-3, 3, (n, 3)) * [1, 1, 4]
    nu = rng.uniform(-1.5, 1.5, (n, 3))
    U = rng.normal(0, 5, (n, 3))
    G = rng.normal(0, 2, (n, 3))
    return eta, nu, U, G


T64 = torch.float64


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("preset,scale", [("paper", 1.0), ("skjetne2004", 1.7)])
def test_plant_derivative(lib, frame, preset, scale):
    rng = np.random.default_rng(101)
    params = ship(preset, scale)
    ip, dp = plant_arrays(params, frame)
    eta, nu, U, G = states(rng)
    ke, kn = np.empty((N, 3)), np.empty((N, 3))
    call(lib, "fused_golden_derivative", ip, dp, N, eta, nu, U, G, ke, kn)
    want_e, want_n = derivative(params, frame, *(torch.from_numpy(x) for x in (eta, nu, U, G)))
    close(ke, want_e.numpy())
    close(kn, want_n.numpy())


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("substeps,h", [(1, 0.02), (3, 0.05)])
def test_rk4_step_with_the_held_input(lib, frame, substeps, h):
    rng = np.random.default_rng(202 + substeps)
    params = ship("paper", 1.0)
    ip, dp = plant_arrays(params, frame, substeps=substeps, h=h)
    eta, nu, U, G = states(rng)
    eo, no = np.empty((N, 3)), np.empty((N, 3))
    call(lib, "fused_golden_rk4", ip, dp, N, eta, nu, U, G, eo, no)
    want_e, want_n = rk4_step(params, frame, *(torch.from_numpy(x) for x in (eta, nu, U, G)), h, substeps)
    close(eo, want_e.numpy())
    close(no, want_n.numpy())


@pytest.mark.parametrize("velocity", ["difference", "measured"])      # D13
@pytest.mark.parametrize("tde", ["own", "applied"])                   # D16
@pytest.mark.parametrize("first", [True, False])                      # D14
def test_tdc_law(lib, velocity, tde, first):
    """eq. 17-18 with random diagonal gains (D12), yaw errors over several turns (D15)."""
    rng = np.random.default_rng(303 + 2 * first + (tde == "applied"))
    h = 0.02
    mbar, kp, kd = rng.uniform(5, 40, 3), rng.uniform(0.5, 10, 3), rng.uniform(0.5, 10, 3)
    ip, dp = arrays(kind=1, velocity=("difference", "measured").index(velocity), tde=("own", "applied").index(tde),
                    h=h, mbar=mbar, kp=kp, kd=kd)
    eta = rng.uniform(-2, 2, (N, 3)) * [1, 1, 6]
    nu = rng.uniform(-1, 1, (N, 3))
    eta1 = eta - h * rng.normal(0, 1, (N, 3))
    eta2 = eta1 - h * rng.normal(0, 1, (N, 3))
    uprev = rng.normal(0, 5, (N, 3))
    U = uprev + rng.normal(0, 1, (N, 3))
    ref = rng.uniform(-2, 2, 9) * [1, 1, 12, 1, 1, 1, 1, 1, 1]
    ctrl = TDCController(h, mbar, kp, kd, velocity, tde)
    ctrl.reset(N, T64, "cpu")
    if not first:
        ctrl.eta_1, ctrl.eta_2 = torch.from_numpy(eta1.copy()), torch.from_numpy(eta2.copy())
        ctrl.u_prev = torch.from_numpy(uprev.copy())
    else:
        uprev = np.zeros((N, 3))                                       # D14: u_TDC(-h) = 0
    r = torch.from_numpy(ref).view(3, 1, 3)
    u, e, e_dot = ctrl.tdc(Observation(torch.from_numpy(eta), torch.from_numpy(nu)), Reference(r[0], r[1], r[2]))
    ctrl.commit(u, torch.from_numpy(U))
    x1, x2, up = eta1.copy(), eta2.copy(), uprev.copy()
    ge, ged, gu = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
    call(lib, "fused_golden_tdc", ip, dp, N, first, eta, nu, x1, x2, up, ref, U, ge, ged, gu)
    close(ge, e.numpy())
    assert (np.abs(ge[:, 2]) <= np.pi).all() and np.abs(ref[2] - eta[:, 2]).max() > 2 * np.pi   # D15 exercised
    close(ged, e_dot.numpy())
    close(gu, u.numpy())
    close(up, ctrl.u_prev.numpy())                                     # D16: what the recursion remembers
    close(x1, ctrl.eta_1.numpy())
    close(x2, ctrl.eta_2.numpy())


def test_held_disturbance_eq53(lib):
    """Gamma_k inside and outside the eq. 53 windows, on Disturbance itself (its Gamma_tilde replaced
    by random values), at many steps k."""
    rng = np.random.default_rng(404)
    cfg = load_config("research/configs/case2_actdc.toml", ["disturbance.deterministic_scale=1.7"], batch=N)
    h, T = cfg.sim.dt, cfg.steps
    dist = Disturbance(cfg.disturbance, T, h, N, 0, T64, "cpu")
    dist.stochastic = torch.from_numpy(rng.normal(0, 3, (T, N, 3)))
    ip, dp = arrays(h=h, deterministic_scale=dist.det_scale)
    inside = 0
    for k in sorted(rng.choice(T, 25, replace=False)) + [0, T - 1]:
        nu = rng.uniform(-1.5, 1.5, (N, 3))
        G, gt = dist(int(k), torch.from_numpy(nu))
        got = np.empty((N, 3))
        call(lib, "fused_golden_gamma", ip, dp, N, int(k), int(dist.det_mask[k]), nu,
             np.ascontiguousarray(gt.numpy()), got)
        close(got, G.numpy())
        inside += dist.det_mask[k]
    assert 0 < inside < 27                                              # both branches taken


@pytest.mark.parametrize("cap", [0, 1, 7, 100])
def test_critic_step_count_bit_for_bit(lib, cap):
    """The D26 count and e_n: the kernel forms the products as closed_form_steps' cumprod does."""
    rng = np.random.default_rng(505 + cap)
    e0 = rng.normal(0, 1, 400) * 10.0 ** rng.uniform(-4, 1, 400)
    a = np.concatenate([rng.uniform(-1.2, 1.2, 300), [0.0, 1.0, -1.0, 0.999999, np.nan] * 20])
    e0[::37] = np.nan
    tol = 1e-6
    steps, en = np.empty(400), np.empty(400)
    call(lib, "fused_golden_critic_steps", 400, e0, a, tol, cap, steps, en)
    n, e_n = closed_form_steps(torch.from_numpy(e0), torch.from_numpy(a), tol, cap, with_errors=True)
    np.testing.assert_array_equal(steps, n.numpy().astype(np.float64))
    np.testing.assert_array_equal(en, e_n.numpy())
    if cap >= 7:
        assert len(np.unique(steps)) > 3                                # counts of many sizes


# The nlms actor step d = -rho J g / (eps + ||h||^2 ||g||^2) (D25) is ill-conditioned where g -> 0
# (d ~ J / (||h||^2 g)): with the default eps = 1e-8 a last-bit difference in tanh can move a ship's
# step by far more than 1e-13 at random weights; eps = 1e-3 bounds that amplification.
LEARNER_OPTIONS = [
    ["controller.learner.critic_step='nlms'", "controller.learner.actor_step='plain'"],
    ["controller.learner.critic_step='plain'", "controller.learner.actor_step='nlms'",
     "controller.learner.lr_start=0.05", "controller.learner.nlms_eps=1e-3"],
    ["controller.learner.actor_gradient='eq47-literal'"],
    ["controller.learner.actor='fixed-pd'"],
    ["controller.learner.action_scale=2.5", "controller.learner.zeta=0.7", "controller.learner.reward_weight=0.3"],
]


@pytest.mark.parametrize("k", [0, 1])
@pytest.mark.parametrize("options", LEARNER_OPTIONS, ids=lambda o: "+".join(x.split(".")[-1] for x in o))
def test_learner_step(lib, options, k):
    """One control step of the learner: the critic loop (k > 0, a stored c(t - h)) and the actor loop,
    u_AC and the recorded statistics; two ships diverged (they learn nothing)."""
    rng = np.random.default_rng(606 + k + 10 * len(options[0]))
    cfg = load_config("research/configs/case1_actdc.toml", options, batch=N)
    lc = cfg.controller.learner
    learner = FastHDPLearner(lc, N, 5, T64, "cpu")
    Wa1, Wa2 = learner.actor.W1, learner.actor.W2
    Wc1, Wc2 = learner.critic.W1, learner.critic.W2
    with torch.no_grad():
        for w, scale in ((Wa1, 1.0), (Wa2, 1.0), (Wc1, 1.0), (Wc2, 0.5)):
            w.copy_(torch.from_numpy(rng.uniform(-scale, scale, tuple(w.shape))))
    learner.k_global = 7
    rho = learner.rates()
    q = rng.normal(0, 0.6, (N, 12))
    c_prev = rng.normal(0, 0.6, (N, 15))
    alive = np.ones(N, dtype=bool)
    alive[[3, 20]] = False
    learner.alive = torch.from_numpy(alive)
    if k > 0:
        learner.c_prev = torch.from_numpy(c_prev.copy())
    a1, c1 = np.ascontiguousarray(Wa1.detach().numpy()), np.ascontiguousarray(Wc1.detach().numpy())
    a2, c2 = Wa2.detach().numpy().copy(), Wc2.detach().numpy()[:, :, 0].copy()
    cp = c_prev.copy()
    a2_init, c2_init = a2.copy(), c2.copy()
    u_ac, stats = np.empty((N, 3)), np.empty((N, 5))
    Na, Nc = a1.shape[2], c1.shape[2]
    ip, dp = arrays(Na=Na, Nc=Nc, kind=1, actor=("network", "fixed-pd").index(lc.actor),
                    critic_step=("nlms", "plain").index(lc.critic_step),
                    actor_step=("plain", "nlms").index(lc.actor_step),
                    actor_gradient=("exact", "eq47-literal").index(lc.actor_gradient), learning=1, n_c=lc.n_c,
                    n_a=lc.n_a, fixed_gain=lc.fixed_gain, action_scale=lc.action_scale, nlms_eps=lc.nlms_eps,
                    tol_c=lc.tol_c, tol_a=lc.tol_a, zeta=lc.zeta, reward_weight=lc.reward_weight, h=cfg.sim.dt)
    rc = call(lib, "fused_golden_learner", ip, dp, N, k, rho, q, alive.astype(np.uint8), a1, a2, c1, c2, cp,
              u_ac, stats)
    assert rc == 0
    u, info = learner.step(torch.from_numpy(q))
    close(u_ac, u.numpy())
    close(a2, Wa2.detach().numpy())                    # every ship: a diverged one's weights unchanged
    close(c2, Wc2.detach().numpy()[:, :, 0])
    for j, name in enumerate(("J", "e_c", "e_a", "n_critic_steps", "n_actor_steps")):
        close(stats[alive, j], info[name].numpy()[alive])
    close(cp[alive], learner.c_prev.numpy()[alive])   # c(t) = [q; u_AC] for the next step
    assert (info["n_actor_steps"].numpy()[alive] > 0).any() == (lc.actor == "network")
    assert np.array_equal(a2[~alive], a2_init[~alive]) and np.array_equal(c2[~alive], c2_init[~alive])
    assert (a2[alive] != a2_init[alive]).any() == (lc.actor == "network")     # the actor loop moved W_a2
    if k > 0:                                                                  # the critic loop moved W_c2
        assert (info["n_critic_steps"].numpy()[alive] > 0).all()
        assert (c2[alive] != c2_init[alive]).any(-1).all()


def test_divergence_test(lib):
    """Diverged when a component is not finite (code 1) or beyond sim.position_bound / velocity_bound
    (code 2), the runner's rule; the code agrees with the reason the runner reports."""
    rng = np.random.default_rng(707)
    pb, vb = 5.0, 2.0
    ip, dp = arrays(position_bound=pb, velocity_bound=vb)
    state = rng.uniform(-1, 1, (200, 6)) * [pb, pb, pb, vb, vb, vb] * 1.08
    state[rng.random((200, 6)) < 0.03] = np.nan
    state[rng.random((200, 6)) < 0.02] = np.inf
    state[rng.random((200, 6)) < 0.02] = -np.inf
    state[:5] = [pb, -pb, pb, vb, -vb, vb]                             # on the bounds: not beyond
    eta, nu = np.ascontiguousarray(state[:, :3]), np.ascontiguousarray(state[:, 3:])
    code = np.empty(200, dtype=np.int64)
    call(lib, "fused_golden_divergence", ip, dp, 200, eta, nu, code)
    s = torch.from_numpy(state)
    bad = crossed(s[:, :3], s[:, 3:], divergence_bounds(pb, vb, T64, "cpu"))[0].numpy()   # the engine's test
    np.testing.assert_array_equal(code != 0, bad)
    for b in np.nonzero(bad)[0]:
        why = divergence_reason(state[b], pb, vb)
        assert ("not finite" in why) == (code[b] == 1), (state[b], why, code[b])
    assert set(code.tolist()) == {0, 1, 2}
