"""The Gymnasium vector env on the kernel's per-step entry point (``fused_env_step``) equals the env on
the eager engine: a few hundred steps of B ships with random actions, autoresets after short episodes,
actions that are not finite and ships that diverge, in residual and direct mode (D4, eq. 23, D17),
both D16 recursions and both action frames; states, inputs and rewards to 1e-10, terminations and
truncations exactly, observations to float32 round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from acship.errors import ConfigError  # noqa: E402
from acship.rl.env import CyberShip2VectorEnv  # noqa: E402

TOL = 1e-10


def rollout(engine: str, B: int, n: int, mode: str, config: dict, seed: int = 3, **options):
    """(obs, reward, terminated, truncated, eta, nu, U) over n steps of the vector env on ``engine``."""
    env = CyberShip2VectorEnv(num_envs=B, case="case2", config={"engine": engine, **config}, mode=mode, **options)
    assert env.core.backend == engine
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = {k: [] for k in ("obs", "r", "term", "trunc", "eta", "nu", "U")}
    out["obs"].append(obs)
    out["eta"].append(info["eta"])
    out["nu"].append(info["nu"])
    for i in range(n):
        a = rng.uniform(-1.3, 1.3, (B, 3)).astype(np.float32)
        if i % 29 == 7:
            a[i % B, i % 3] = np.nan                           # terminated, its state kept
        if i % 41 == 11:
            a[(i + 1) % B] = np.inf
        obs, r, term, trunc, info = env.step(a)
        for key, v in (("obs", obs), ("r", r), ("term", term), ("trunc", trunc), ("eta", info["eta"]),
                       ("nu", info["nu"]), ("U", info["U"])):
            out[key].append(v)
    return {k: np.array(v) for k, v in out.items()}


def assert_same(a: dict, b: dict, input_tol: float = TOL):
    for key in ("r", "eta", "nu", "U"):
        x, y = a[key], b[key]
        assert np.array_equal(np.isnan(x), np.isnan(y)), key
        err = np.nanmax(np.abs(x - y) / np.maximum(1.0, np.abs(y)))
        assert err <= (input_tol if key == "U" else TOL), (key, err)
    for key in ("term", "trunc"):
        assert np.array_equal(a[key], b[key]), key
    np.testing.assert_allclose(a["obs"], b["obs"], rtol=1e-6, atol=1e-6)


CASES = [
    ("residual", {"tde_recursion": "applied"}),
    ("residual", {"tde_recursion": "own", "action_frame": "body", "include_last_action": True}),
    ("direct", {"tde_recursion": "applied"}),
    ("direct", {"action_frame": "body", "action_scale_direct": 35.0}),
]


@pytest.mark.parametrize("mode,options", CASES, ids=lambda x: x if isinstance(x, str) else "+".join(x) or "-")
def test_kernel_env_equals_eager_env(lib, mode, options):
    """300 steps of 6 ships, 2 s episodes (autoresets), the eq. 53 window at 1-2 s inside them."""
    config = {"sim": {"duration": 2.0}, "disturbance": {"deterministic_windows": [[1.0, 2.0]]}}
    a = rollout("eager", 6, 300, mode, config, **options)
    b = rollout("fused", 6, 300, mode, config, **options)
    assert_same(b, a)
    assert a["trunc"].any() and a["term"].any()               # episodes ended both ways
    assert np.abs(a["U"][1:]).max() > 1.0                     # the ships were driven


ACTUATED = [
    ("residual", "limits", {"tde_recursion": "applied"}),
    ("direct", "limits", {"tde_recursion": "own", "action_scale_direct": 40.0}),
    ("residual", "cybership2", {"tde_recursion": "applied"}),
    ("direct", "cybership2", {"action_scale_direct": 3.0}),
]
ACTUATOR_TABLES = {
    "limits": {"kind": "limits", "params": {"max": [20.0, 15.0, 4.0], "rate_max": [200.0, 150.0, 40.0],
                                            "time_constant": [0.1, 0.0, 0.3]}},
    "cybership2": {"kind": "cybership2", "params": {"n_rate_max": 20.0}},
}


@pytest.mark.parametrize("mode,actuator,options", ACTUATED, ids=lambda x: x if isinstance(x, str) else "")
def test_kernel_env_with_actuators_equals_eager(lib, mode, actuator, options):
    """The env with the limits model or CyberShip II's actuators between action and plant (per-ship
    actuator state, reset with each ship's episode): 300 steps, as the eager env.  CyberShip II's inputs
    to 1e-8 (the rudder angle's inverse at the lift peak, tests/test_kernel_actuators.py), the rest to 1e-10."""
    config = {"sim": {"duration": 2.0}, "actuators": ACTUATOR_TABLES[actuator]}
    a = rollout("eager", 5, 300, mode, config, **options)
    b = rollout("fused", 5, 300, mode, config, **options)
    assert_same(b, a, TOL if actuator == "limits" else 1e-8)
    assert a["trunc"].any()


def test_kernel_env_divergence_equals_eager(lib):
    """A tight velocity bound: ships diverge (terminated, their state kept), exactly as on the eager engine."""
    config = {"sim": {"duration": 3.0, "velocity_bound": 0.4}}
    a = rollout("eager", 5, 200, "direct", config, action_scale_direct=60.0)
    b = rollout("fused", 5, 200, "direct", config, action_scale_direct=60.0)
    assert_same(b, a)
    assert a["term"].sum() > 10


def test_kernel_env_float32_follows_eager(lib):
    """float32 runs the kernel's float instantiation; it follows the eager float32 env to float32 round-off
    over a short horizon (different operation orders round differently)."""
    config = {"dtype": "float32", "sim": {"duration": 1.0}}
    a = rollout("eager", 4, 40, "residual", config)
    b = rollout("fused", 4, 40, "residual", config)
    np.testing.assert_allclose(b["eta"], a["eta"], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(b["r"], a["r"], rtol=1e-3, atol=1e-3)


def test_engine_fused_where_the_env_kernel_cannot_run_is_one_line():
    """engine = 'fused' where the kernel's step cannot run (here a device other than the CPU) is refused
    naming engine and the reason; 'auto' takes the eager engine and says why."""
    import dataclasses

    from acship.engine.backend import choose_env_backend

    env = CyberShip2VectorEnv(num_envs=2, case="case1", config={"engine": "eager"})
    cuda = dataclasses.replace(env.cfg, device="cuda", engine="fused")
    with pytest.raises(ConfigError, match="engine: 'fused' is not possible for the vector env .device must be 'cpu'"):
        choose_env_backend(cuda, env.opts)
    auto = choose_env_backend(dataclasses.replace(cuda, engine="auto"), env.opts)
    assert auto.name == "eager" and "device" in auto.why


def test_auto_steps_the_env_on_the_kernel(lib):
    env = CyberShip2VectorEnv(num_envs=2, case="case1")
    assert env.core.backend == "fused"
    env = CyberShip2VectorEnv(num_envs=2, case="case1", config={"engine": "eager"})
    assert env.core.backend == "eager"
