"""The Gymnasium environments: API, shapes, seeding, autoreset, the
documented reward and observation recomputed by hand, and residual TDC = the runner's TDC."""

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

from acship.config import load_config  # noqa: E402
from acship.engine.runner import Simulation  # noqa: E402
from acship.rl import ENV_ID, register_envs  # noqa: E402
from acship.rl.env import CyberShip2Env, CyberShip2VectorEnv  # noqa: E402


def simulate(cfg):
    """The eager runner: the env steps the same torch code (the fused kernel agrees to 1e-10, not bit for bit)."""
    return Simulation(cfg).run()

H = 0.02
CASE2 = Path(__file__).resolve().parent.parent / "research" / "configs" / "case2_tdc.toml"


def short(duration):
    return {"sim": {"duration": duration}}


def make_vec(n, **kw):
    return gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)


def rollout_single(env, seed, actions):
    """obs, rewards, etas (incl. the reset state) of one episode under the given actions."""
    obs, info = env.reset(seed=seed)
    Obs, R, E = [obs], [], [info["eta"]]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        Obs.append(obs)
        R.append(r)
        E.append(info["eta"])
        if term or trunc:
            break
    return np.array(Obs), np.array(R), np.array(E)


# ------------------------------------------------------------------ API
def test_ids_registered_and_single_env_passes_check_env():
    assert register_envs() is False          # acship's import registered it already
    assert ENV_ID in gym.registry
    for mode in ("residual", "direct"):
        env = gym.make(ENV_ID, case="case2", config=short(1.0), mode=mode, include_last_action=True)
        assert isinstance(env.unwrapped, CyberShip2Env)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert [str(w.message) for w in caught] == []
        env.close()


def test_vector_env_shapes_dtypes_and_metadata():
    venv = make_vec(3, case="case1", config=short(0.5))
    assert isinstance(venv, CyberShip2VectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.single_observation_space.shape == (17,) and venv.single_action_space.shape == (3,)
    assert venv.observation_space.shape == (3, 17) and venv.action_space.shape == (3, 3)
    assert venv.single_action_space.dtype == np.float32
    assert np.all(venv.single_action_space.low == -1) and np.all(venv.single_action_space.high == 1)
    obs, info = venv.reset(seed=1)
    assert obs.dtype == np.float32 and obs.shape == (3, 17) and obs in venv.observation_space
    assert info["eta"].shape == (3, 3) and info["_eta"].all()
    obs, r, term, trunc, info = venv.step(np.zeros((3, 3), np.float32))
    assert obs.dtype == np.float32 and obs.shape == (3, 17)
    assert r.dtype == np.float64 and r.shape == (3,)
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_ and term.shape == trunc.shape == (3,)
    assert info["U"].shape == (3, 3)
    # the observation flags: 14 base entries, + u_TDC, + the last action
    assert make_vec(2, include_u_tdc=False).single_observation_space.shape == (14,)
    assert make_vec(2, include_last_action=True).single_observation_space.shape == (20,)


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="rl.env.mode"):
        CyberShip2VectorEnv(2, mode="sideways")
    with pytest.raises(ValueError, match="unknown key 'rl.env.w_x'"):
        CyberShip2VectorEnv(2, w_x=1.0)
    with pytest.raises(ValueError, match="case: 'case3'"):
        CyberShip2VectorEnv(2, case="case3")
    with pytest.raises(ValueError, match="sensors.enabled"):
        CyberShip2VectorEnv(2, config={"sensors": {"enabled": True}})
    with pytest.raises(ValueError, match="actions: expected shape"):
        venv = CyberShip2VectorEnv(2)
        venv.reset(seed=0)
        venv.step(np.zeros(3))


# ------------------------------------------------------------------ seeding
def test_vector_env_seeding_is_deterministic_and_episodes_differ():
    acts = np.random.default_rng(0).uniform(-1, 1, (30, 2, 3)).astype(np.float32)

    def run(seed):
        venv = make_vec(2, case="case2", config=short(2.0))   # case 2: noise from t = 0 (D9)
        out = [venv.reset(seed=seed)[0]]
        out += [venv.step(a)[0] for a in acts]
        return np.array(out)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a[:, 0], a[:, 1])          # ships draw their own noise (D8)
    # reset() without a seed starts the next episode of each ship's seed: new noise
    venv = make_vec(1, case="case2", config=short(2.0))
    venv.reset(seed=7)
    first = [venv.step(acts[i, :1])[0] for i in range(10)]
    venv.reset()
    second = [venv.step(acts[i, :1])[0] for i in range(10)]
    assert not np.array_equal(np.array(first), np.array(second))


def test_ship_i_of_the_vector_env_equals_the_single_env_with_seed_plus_i():
    """Two episodes (autoreset in between) of B = 3 ships against the single env reset with
    seed 11 + i, then reset() for its second episode: exactly equal."""
    B, T, seed = 3, 25, 11
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (2 * T + 1, B, 3)).astype(np.float32)
    venv = make_vec(B, case="case2", config=short(T * H), mode="residual")
    obs0, _ = venv.reset(seed=seed)
    Obs, R = [obs0], []
    for a in acts:
        o, r, *_ = venv.step(a)
        Obs.append(o)
        R.append(r)
    Obs, R = np.array(Obs), np.array(R)
    for i in range(B):
        env = gym.make(ENV_ID, case="case2", config=short(T * H), mode="residual")
        o1, r1, _ = rollout_single(env, seed + i, acts[:T, i])
        assert len(r1) == T
        assert np.array_equal(Obs[:T + 1, i], o1) and np.array_equal(R[:T, i], r1)
        # step T + 1 of the vector env is the autoreset: the single env's reset() (next episode)
        obs, _ = env.reset()
        assert np.array_equal(Obs[T + 1, i], obs) and R[T, i] == 0.0
        for k in range(T):
            obs, r, *_ = env.step(acts[T + 1 + k, i])
            assert np.array_equal(Obs[T + 2 + k, i], obs) and R[T + 1 + k, i] == r


# ------------------------------------------------------------------ autoreset and termination
def test_next_step_autoreset_and_truncation_at_the_horizon():
    venv = make_vec(2, case="case1", config=short(5 * H))
    obs0, _ = venv.reset(seed=3)
    a = np.full((2, 3), 0.5, np.float32)
    for k in range(5):
        obs, r, term, trunc, info = venv.step(a)
        assert not term.any()
        assert trunc.all() == (k == 4)
    assert info["_tracking"].all() and np.all(info["tracking"]["length"] == 5)
    assert np.all(np.isfinite(info["tracking"]["rmse_pos"]))
    obs, r, term, trunc, info = venv.step(a)                 # the reset step: action ignored
    assert np.array_equal(obs, obs0) and np.all(r == 0.0) and not (term | trunc).any()
    assert np.all(info["k"] == 0) and not info["_U"].any() and "tracking" not in info
    for k in range(5):
        obs, r, term, trunc, info = venv.step(a)
    assert trunc.all()


def test_divergence_terminates_with_the_penalty_and_same_step_autoreset():
    # the ships start at rest (nu0 = 0): a velocity bound of 1e-9 m/s is crossed on the first step
    cfg = {"sim": {"duration": 1.0, "velocity_bound": 1e-9}}
    venv = CyberShip2VectorEnv(2, case="case1", config=cfg, autoreset_mode="SameStep", w_e=0.0, w_u=0.0)
    obs0, info0 = venv.reset(seed=0)
    obs, r, term, trunc, info = venv.step(np.zeros((2, 3), np.float32))
    assert term.all() and not trunc.any()
    assert np.all(r == -100.0)                                # w_e = w_u = 0: the penalty alone
    assert info["tracking"]["diverged"].all() and info["_final_obs"].all()
    assert np.array_equal(info["eta"], info0["eta"])         # SAME_STEP: already the next episode
    assert np.array_equal(obs, obs0) and np.all(np.isfinite(info["final_obs"]))


def test_disabled_autoreset_refuses_a_step_after_the_end():
    env = gym.make(ENV_ID, case="case1", config=short(2 * H))
    env.reset(seed=0)
    env.step(np.zeros(3, np.float32))
    *_, trunc, _ = env.step(np.zeros(3, np.float32))
    assert trunc
    with pytest.raises(RuntimeError, match="reset it first"):
        env.step(np.zeros(3, np.float32))


# ------------------------------------------------------------------ reward and observation by hand
def circle(t):
    """Case 1's reference (eq. 54, D10) in numpy."""
    w = math.pi / 15
    eta_d = np.stack([5 * np.cos(w * t), 5 * np.sin(w * t), 0.01 * math.pi * t], -1)
    d = np.stack([-5 * w * np.sin(w * t), 5 * w * np.cos(w * t), 0.01 * math.pi + 0 * t], -1)
    dd = np.stack([-5 * w * w * np.cos(w * t), -5 * w * w * np.sin(w * t), 0 * t], -1)
    return eta_d, d, dd


def wrap(x):
    return np.remainder(x + math.pi, 2 * math.pi) - math.pi


def rot_t(psi, v):
    """R(psi)^T v for rows v: (N, 3)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], -1)


@pytest.mark.parametrize("mode", ["residual", "direct"])
def test_reward_and_observation_recomputed_by_hand(mode):
    """r_k = -(w_e (||e_(k+1)||^2 + ||e_dot_(k+1)||^2) + w_u ||a_k||^2), e = eta_d - eta (psi wrapped),
    e_dot = eta_d_dot - (eta_(k+1) - eta_k) / h (D13): docs/RL.md, in numpy from info['eta']."""
    n = 400                                                  # to t = 8 s: through case 1's first noise stage
    w_e, w_u = 0.3, 0.05
    env = gym.make(ENV_ID, case="case1", config=short(n * H), mode=mode, w_e=w_e, w_u=w_u,
                   include_last_action=True)
    acts = np.random.default_rng(2).uniform(-1.3, 1.3, (n, 3)).astype(np.float32)  # clipped by the env
    Obs, R, E = rollout_single(env, 4, acts)
    a = np.clip(acts, -1, 1).astype(np.float64)
    t = np.arange(n + 1) * H
    eta_d, d, dd = circle(t)
    e = eta_d - E
    e[:, 2] = wrap(e[:, 2])
    eta_dot = np.vstack([np.zeros((1, 3)), np.diff(E, axis=0) / H])     # D14: eta(-h) = eta(0)
    e_dot = d - eta_dot
    cost = w_e * ((e[1:] ** 2).sum(-1) + (e_dot[1:] ** 2).sum(-1)) + w_u * (a ** 2).sum(-1)
    np.testing.assert_allclose(R, -cost, rtol=1e-10, atol=1e-12)
    # observation (scales 1 m, 1 m/s, 1 m/s^2; u_TDC entries 14:17 are checked elsewhere)
    psi = E[:, 2]
    want = np.concatenate([rot_t(psi, e), rot_t(psi, e_dot), np.sin(e[:, 2:3]), np.cos(e[:, 2:3]),
                           rot_t(psi, d), rot_t(psi, dd)], -1)
    np.testing.assert_allclose(Obs[:, :14], want, rtol=2e-6, atol=2e-6)
    np.testing.assert_array_equal(Obs[1:, 17:20], acts.clip(-1, 1))         # the last action
    assert np.all(Obs[0, 17:20] == 0)


def test_direct_and_body_frame_inputs():
    env = CyberShip2Env(case="case1", config=short(1.0), mode="direct", action_scale_direct=7.0)
    env.reset(seed=0)
    a = np.array([0.5, -1.0, 0.25], np.float32)
    *_, info = env.step(a)
    np.testing.assert_array_equal(info["U"], 7.0 * a.astype(np.float64))      # U = s a (D4)
    env = CyberShip2Env(case="case1", config=short(1.0), mode="direct", action_frame="body")
    env.reset(seed=0)
    env.step(np.zeros(3, np.float32))
    *_, info = env.step(a)
    psi = env.core.tdc.eta_1[0, 2].item()                    # the heading the input was formed with
    c, s = math.cos(psi), math.sin(psi)
    want = 20.0 * np.array([c * 0.5 + s * 1.0, s * 0.5 - c * 1.0, 0.25])
    np.testing.assert_allclose(info["U"], want, rtol=1e-12)


# ------------------------------------------------------------------ residual with a = 0 is the TDC
@pytest.mark.parametrize("recursion", ["own", "applied"])
def test_residual_zero_action_equals_tdc_through_simulate(recursion):
    """Case 2 to t = 7 s (deterministic window [3, 6) and the stochastic part, D9), seed 5: the
    eta trajectory of the env under a = 0 equals the TDC run through acship.engine.runner.simulate
    with the same seed, bit for bit, and so do the episode's RMSEs (D31)."""
    n = 350
    env = gym.make(ENV_ID, case="case2", config=short(n * H), mode="residual", tde_recursion=recursion)
    _, _, E = rollout_single(env, 5, np.zeros((n, 3), np.float32))
    overrides = [f"sim.duration={n * H}", f"controller.tde_recursion='{recursion}'"]
    res = simulate(load_config(CASE2, overrides, seed=5))
    assert np.array_equal(E, res.arrays["eta"][:, 0])
    # the vector env: ship i with seed 5 + i equals simulate with seed 5 + i
    venv = make_vec(3, case="case2", config=short(n * H), mode="residual", tde_recursion=recursion)
    _, info = venv.reset(seed=5)
    etas = [info["eta"]]
    for _ in range(n):
        *_, info = venv.step(np.zeros((3, 3), np.float32))
        etas.append(info["eta"])
    etas = np.array(etas)
    assert np.array_equal(etas[:, 0], E)
    track = info["tracking"]
    for i in (1, 2):
        res_i = simulate(load_config(CASE2, overrides, seed=5 + i))
        assert np.array_equal(etas[:, i], res_i.arrays["eta"][:, 0])
        for ax in ("x", "y", "psi"):
            assert track[f"rmse_{ax}"][i] == res_i.per_ship[f"rmse_{ax}_all"][0]
