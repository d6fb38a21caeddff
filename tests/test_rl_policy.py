"""A trained SB3 policy as a controller: the batch-invariant actor, batch
invariance and determinism through acship.engine.runner.simulate, and the same trajectory as the env."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from acship.config import ConfigError, config_from_dict, load_raw, merge  # noqa: E402
from acship.control import CONTROLLERS  # noqa: E402
from acship.engine.runner import simulate  # noqa: E402
from acship.plant.disturbance import Disturbance  # noqa: E402
from acship.rl.actor import BatchInvariantActor  # noqa: E402
from acship.rl.configs import load_learning_config  # noqa: E402
from acship.rl.env import CyberShip2Env  # noqa: E402
from acship.rl.options import parse_rl  # noqa: E402
from acship.rl.policy import PolicyController, load_actor, policy_settings  # noqa: E402
from acship.rl.sb3 import ShipsVecEnv, build_model  # noqa: E402
from acship.rl.train import saved_config_text  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CASE2 = ROOT / "research" / "configs" / "case2_tdc.toml"
LEARN2 = ROOT / "research" / "learning" / "rl_case2.toml"
DURATION = 3.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """An (untrained) PPO and SAC saved as `acship rl train` saves them: model + config.toml.
    The output layers are scaled up so that the actions are far from zero (an untrained PPO
    acts about 0.01)."""
    out = {}
    for algo in ("ppo", "sac"):
        d = tmp_path_factory.mktemp(algo)
        cfg, rl_raw = load_learning_config(LEARN2, [f"sim.duration={DURATION}"])
        rl = parse_rl(rl_raw, algo=algo, envs=2)
        hyper = dict(rl.hyper, buffer_size=1000) if algo == "sac" else rl.hyper
        model = build_model(algo, hyper, ShipsVecEnv.make(2, config=cfg, **rl.env.to_dict()), 0, "cpu", None)
        with torch.no_grad():
            out_layer = model.policy.action_net if algo == "ppo" else model.policy.actor.mu
            out_layer.weight.mul_(60.0 if algo == "ppo" else 10.0)
        model.save(d / "model_final.zip")
        (d / "config.toml").write_text(saved_config_text(cfg, rl, {"seed": 0}))
        out[algo] = (d / "model_final.zip", model)
    return out


def policy_cfg(checkpoint, batch=1, seed=0, **extra):
    raw = merge(load_raw(CASE2), {"sim": {"duration": DURATION}, "batch": batch, "seed": seed,
                                  "controller": {"kind": "policy", "params": {"checkpoint": str(checkpoint)}}})
    return config_from_dict(merge(raw, extra))


def test_policy_kind_is_registered_with_its_params():
    assert CONTROLLERS["policy"] is PolicyController


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_actor_matches_predict_and_is_batch_invariant(runs, algo):
    path, model = runs[algo]
    actor = BatchInvariantActor.from_sb3(model)
    obs = np.random.default_rng(0).uniform(-2, 2, (64, 17)).astype(np.float32)
    a = actor(torch.from_numpy(obs)).numpy()
    want, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(a, want, atol=2e-5)
    assert np.abs(a).max() > 0.3                     # the test policy does act
    for i in range(64):                                 # row i alone == row i of the batch, bit for bit
        assert np.array_equal(actor(torch.from_numpy(obs[i:i + 1])).numpy()[0], a[i])


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_simulate_batch_invariance_and_determinism(runs, algo):
    """Ship i of B = 5 equals ship i run alone (B = 1, handed ship i's noise stream), exactly;
    two runs of the same config are equal."""
    path, _ = runs[algo]
    res5 = simulate(policy_cfg(path, batch=5, seed=3))
    assert not res5.diverged
    again = simulate(policy_cfg(path, batch=5, seed=3))
    assert np.array_equal(res5.arrays["eta"], again.arrays["eta"])
    assert np.array_equal(res5.arrays["action"], again.arrays["action"])
    assert np.abs(res5.arrays["action"]).max() > 0.3
    for i in range(5):
        def ship_i(cfg, T, h, B, seed, dtype, device, episode=0, i=i):
            d = Disturbance(cfg, T, h, i + 1, seed, dtype, device, episode)
            d.stochastic = d.stochastic[:, i:i + 1]
            return d

        alone = simulate(policy_cfg(path, batch=1, seed=3), disturbance=ship_i)
        for name in ("eta", "U", "action", "u_tdc"):
            assert np.array_equal(alone.arrays[name][:, 0], res5.arrays[name][:, i]), (name, i)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_policy_in_simulate_follows_the_env_rollout(runs, algo):
    """The controller forms the env's observation and input map: simulate(seed s, B = 1) and the
    single env reset with seed s, driven by the same actor, give the same eta trajectory."""
    path, model = runs[algo]
    actor = BatchInvariantActor.from_sb3(model)
    env = CyberShip2Env(case="case2", config={"sim": {"duration": DURATION}})   # rl_case2's [rl.env] = defaults
    obs, info = env.reset(seed=4)
    etas = [info["eta"]]
    done = False
    while not done:
        a = actor(torch.from_numpy(obs[None])).numpy()[0]
        obs, r, term, trunc, info = env.step(a)
        etas.append(info["eta"])
        done = term or trunc
    res = simulate(policy_cfg(path, batch=1, seed=4))
    assert np.array_equal(np.array(etas), res.arrays["eta"][:, 0])


def test_policy_runs_under_sensors(runs):
    path, _ = runs["ppo"]
    res = simulate(policy_cfg(path, batch=2, seed=1, sensors={"enabled": True}))
    assert np.all(np.isfinite(res.arrays["eta"]))


def test_bad_policy_params_name_the_field(runs, tmp_path):
    path, _ = runs["ppo"]
    with pytest.raises(ConfigError, match="unknown key 'controller.params.chekpoint'"):
        policy_settings({"chekpoint": str(path)})
    with pytest.raises(ConfigError, match="controller.params.checkpoint: 'nope.zip' does not exist"):
        policy_settings({"checkpoint": "nope.zip"})
    with pytest.raises(ConfigError, match="controller.params.checkpoint: controller.kind 'policy' needs"):
        policy_settings({})
    lone = tmp_path / "lone.zip"                        # no training config.toml beside it
    lone.write_bytes(path.read_bytes())
    with pytest.raises(ConfigError, match="controller.params.algo: None is not allowed"):
        policy_settings({"checkpoint": str(lone)})
    assert policy_settings({"checkpoint": str(lone), "algo": "ppo", "mode": "direct"})[2].mode == "direct"
    with pytest.raises(ConfigError, match="controller.params.gain: 'half'"):
        policy_settings({"checkpoint": str(path), "gain": "half"})
    with pytest.raises(ConfigError, match="the policy takes 17 inputs"):
        simulate(policy_cfg(path, controller={"params": {"checkpoint": str(path), "include_u_tdc": False}}))
    with pytest.raises(ConfigError, match="cannot load"):
        load_actor(runs["sac"][0], "ppo")
