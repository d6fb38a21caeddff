"""stable-baselines3 baselines: the `[rl]` table, the native SB3 VecEnv,
`acship rl train` (bad input, the run folder, resume) and its policy evaluated by simulate."""

import importlib.util
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from acship.cli import main
from acship.config import ConfigError
from acship.rl.options import ENV_KEYS, PPO_KEYS, SAC_KEYS, keys_markdown, parse_rl

ROOT = Path(__file__).resolve().parent.parent
LEARN1 = ROOT / "research" / "learning" / "rl_case1.toml"
LEARN2 = ROOT / "research" / "learning" / "rl_case2.toml"
HAS_RL = all(importlib.util.find_spec(m) is not None for m in ("gymnasium", "stable_baselines3"))
needs_rl = pytest.mark.skipif(not HAS_RL, reason="needs the rl extra (gymnasium, stable-baselines3)")


# ------------------------------------------------------------------ the [rl] table (no SB3 needed)
def test_learning_configs_share_one_rl_table_with_the_zoo_values():
    t1, t2 = (tomllib.loads(p.read_text())["rl"] for p in (LEARN1, LEARN2))
    assert t1 == t2
    rl = parse_rl(t1)
    assert rl.algo == "ppo" and rl.env.mode == "residual" and rl.env.tde_recursion == "applied"
    # rl-baselines3-zoo hyperparams/ppo.yml and sac.yml, entry Pendulum-v1 (docs/RL.md)
    assert {k: rl.tables["ppo"][k] for k in ("n_envs", "n_steps", "gamma", "gae_lambda", "n_epochs",
                                            "learning_rate", "clip_range", "use_sde", "sde_sample_freq")} == \
        {"n_envs": 4, "n_steps": 1024, "gamma": 0.9, "gae_lambda": 0.95, "n_epochs": 10,
         "learning_rate": 1e-3, "clip_range": 0.2, "use_sde": True, "sde_sample_freq": 4}
    assert rl.tables["sac"]["learning_rate"] == 1e-3   # zoo; n_envs 8, n_timesteps 4e4: the study's deviation
    assert rl.tables["sac"]["n_envs"] == 8 and rl.tables["sac"]["n_timesteps"] == 40000
    assert rl.tables["sac"]["batch_size"] == 256 and rl.tables["sac"]["ent_coef"] == "auto"   # SB3 defaults


def test_rl_table_errors_name_the_key():
    cases = [({"ppo": {"gama": 0.9}}, "unknown key 'rl.ppo.gama' in rl.ppo"),
             ({"ppo": {"gamma": 1.5}}, r"rl.ppo.gamma: 1.5 is out of range; allowed \[0.0, 1.0\]"),
             ({"ppo": {"n_steps": 10.5}}, "rl.ppo.n_steps: expected an integer"),
             ({"ppo": {"learning_rate": "fast"}}, "rl.ppo.learning_rate: 'fast' is not allowed"),
             ({"sac": {"ent_coef": "auto_x"}}, "rl.sac.ent_coef: 'auto_x' is not allowed"),
             ({"env": {"mode": "sideways"}}, "rl.env.mode: 'sideways' is not allowed"),
             ({"env": {"scale_force": 0}}, "rl.env.scale_force: 0.0 is out of range"),
             ({"algo": "td3"}, "rl.algo: 'td3' is not allowed; allowed values: 'ppo', 'sac'"),
             ({"ppo": {"policy_kwargs": {"net_arch": {"pi": [64], "qf": [64]}}}},
              "unknown key 'rl.ppo.policy_kwargs.net_arch.qf' for ppo"),
             ({"sac": {"policy_kwargs": {"ortho_init": True}}}, "unknown key 'rl.sac.policy_kwargs.ortho_init'"),
             ({"ppo": {"policy_kwargs": {"net_arch": [64, 0]}}}, "rl.ppo.policy_kwargs.net_arch: expected a non-empty")]
    for raw, msg in cases:
        with pytest.raises(ConfigError, match=msg):
            parse_rl(raw)
    with pytest.raises(ConfigError, match="--algo: 'a2c' is not allowed"):
        parse_rl({}, algo="a2c")
    with pytest.raises(ConfigError, match=r"--steps: 0 is out of range"):
        parse_rl({}, steps=0)
    ok = parse_rl({"ppo": {"learning_rate": "lin_3e-4", "policy_kwargs": {"net_arch": {"pi": [32], "vf": [32]},
                                                                         "activation_fn": "relu"}},
                   "sac": {"ent_coef": "auto_0.1"}}, algo="sac", mode="direct", steps=500, envs=3)
    assert ok.algo == "sac" and ok.env.mode == "direct" and ok.hyper["n_timesteps"] == 500 and ok.hyper["n_envs"] == 3


def test_docs_rl_md_lists_every_rl_key():
    doc = (ROOT / "docs" / "RL.md").read_text()
    missing = [row for row in keys_markdown().splitlines() if row not in doc]
    assert not missing, "docs/RL.md is out of date; first missing row: " + missing[0]
    for prefix, keys in (("rl.env", ENV_KEYS), ("rl.ppo", PPO_KEYS), ("rl.sac", SAC_KEYS)):
        for name, key in keys.items():
            assert key.kind == "table" or f"`{prefix}.{name}`" in doc, name


# ------------------------------------------------------------------ SB3 parts
@needs_rl
def test_sb3_vecenv_is_native_and_follows_sb3_autoreset():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

    from acship.rl.sb3 import ShipsVecEnv

    env = ShipsVecEnv.make(3, case="case1", config={"sim": {"duration": 0.1}})
    assert isinstance(env, VecEnv) and not isinstance(env, DummyVecEnv) and env.num_envs == 3
    env.seed(5)
    obs0 = env.reset()
    assert obs0.shape == (3, 17) and obs0.dtype == np.float32
    assert list(env.venv.core.seeds) == [5, 6, 7]          # SB3's seed + i is the env's own rule
    for k in range(5):
        obs, rew, dones, infos = env.step(np.zeros((3, 3), np.float32))
        assert rew.dtype == np.float32 and dones.shape == (3,)
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True and info["terminal_observation"].shape == (17,)
        assert info["tracking"]["length"] == 5
    assert np.array_equal(obs, obs0)                      # already the next episode (SB3's convention)
    assert env.get_attr("horizon") == [5, 5, 5] and env.env_is_wrapped(object) == [False] * 3


# ------------------------------------------------------------------ the CLI
def run_cli(args, capsys):
    rc = main(args)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@needs_rl
@pytest.mark.parametrize("extra, field", [
    (["--algo", "td3"], "--algo: 'td3' is not allowed"),
    (["--mode", "sideways"], "--mode: 'sideways' is not allowed"),
    (["--set", "rl.ppo.gama=0.5"], "unknown key 'rl.ppo.gama'"),
    (["--set", "rl.env.w_e=-1"], "rl.env.w_e: -1.0 is out of range"),
    (["--set", "sim.dt=0"], "sim.dt: 0.0 is out of range"),
    (["--resume", "missing.zip"], "--resume: 'missing.zip' does not exist"),
    (["--steps", "0"], "--steps: 0 is out of range"),
])
def test_rl_train_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, extra, field):
    out = tmp_path / "out"
    rc, _, err = run_cli(["rl", "train", str(LEARN1), "--out", str(out), *extra], capsys)
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("acship rl: error: ") and field in err, err
    assert "Traceback" not in err and not out.exists()


@needs_rl
def test_rl_train_missing_config_file(tmp_path, capsys):
    rc, _, err = run_cli(["rl", "train", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.count("\n") == 1 and "does not exist" in err and not (tmp_path / "o").exists()


def _scalars(folder: Path) -> dict:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ev = EventAccumulator(str(folder))
    ev.Reload()
    return {tag: [s.value for s in ev.Scalars(tag)] for tag in ev.Tags()["scalars"]}


@needs_rl
@pytest.mark.slow
def test_ppo_smoke_train_then_simulate_the_policy_then_resume(tmp_path, capsys):
    """2000+ PPO steps on 4 ships (2 s episodes), checkpoints, TensorBoard, then the policy
    through `acship simulate`, then --resume for another rollout."""
    out = tmp_path / "ppo"
    common = ["--set", "sim.duration=2.0", "--set", "rl.ppo.n_steps=256", "--set", "rl.checkpoint_every=1024",
              "--no-progress"]
    rc, stdout, err = run_cli(["rl", "train", str(LEARN1), "--algo", "ppo", "--mode", "residual",
                               "--steps", "2000", "--envs", "4", "--seed", "3", "--out", str(out), *common], capsys)
    assert rc == 0, err
    assert "ppo residual, 2048 steps on 4 ship(s), 20 episode(s)" in stdout
    saved = tomllib.loads((out / "config.toml").read_text())
    assert saved["meta"]["seed"] == 3 and saved["meta"]["acship_version"] and saved["meta"]["algo"] == "ppo"
    import stable_baselines3

    assert saved["meta"]["stable_baselines3_version"] == stable_baselines3.__version__
    assert saved["rl"]["ppo"]["n_steps"] == 256 and saved["rl"]["env"]["mode"] == "residual"
    assert saved["seed"] == 3 and saved["sim"]["duration"] == 2.0
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["rl_model_1024_steps.zip",
                                                                        "rl_model_2048_steps.zip"]
    assert (out / "model_final.zip").is_file()
    tags = _scalars(out / "tensorboard" / "PPO_1")
    assert "rollout/ep_rew_mean" in tags and "train/value_loss" in tags
    for tag in ("tracking/rmse_pos", "tracking/rmse_x", "tracking/return", "tracking/diverged"):
        assert len(tags[tag]) == 5 and np.all(np.isfinite(tags[tag])), tag   # 20 episodes, 4 at a time
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 21 and rows[0].startswith("timesteps,ship,rmse_x")

    # the trained policy is a controller: simulate its run folder's policy.toml
    ev = tmp_path / "eval"
    rc, stdout, err = run_cli(["simulate", str(out / "policy.toml"), "--out", str(ev), "--batch", "3",
                               "--no-progress"], capsys)
    assert rc == 0, err
    metrics = json.loads((ev / "metrics.json").read_text())
    assert metrics["n_diverged"] == 0 and np.isfinite(metrics["aggregate"]["rmse_x_all"]["mean"])
    traj = np.load(ev / "trajectory.npz")
    assert traj["action"].shape == (100, 3, 3)

    # resume: the step counter and the TensorBoard run continue
    out2 = tmp_path / "resumed"
    rc, stdout, err = run_cli(["rl", "train", str(LEARN1), "--steps", "1000", "--envs", "4", "--out", str(out2),
                               "--resume", str(out / "checkpoints" / "rl_model_2048_steps.zip"), *common], capsys)
    assert rc == 0, err
    assert "3072 steps" in stdout
    assert tomllib.loads((out2 / "config.toml").read_text())["meta"]["resume"].endswith("rl_model_2048_steps.zip")
    rc, _, err = run_cli(["rl", "train", str(LEARN1), "--algo", "sac", "--steps", "10", "--out", str(tmp_path / "x"),
                          "--resume", str(out / "model_final.zip"), *common], capsys)
    assert rc == 2 and "--algo 'sac'" in err and "trained with 'ppo'" in err and err.count("\n") == 1


@needs_rl
@pytest.mark.slow
def test_sac_smoke_train(tmp_path, capsys):
    out = tmp_path / "sac"
    rc, stdout, err = run_cli(["rl", "train", str(LEARN2), "--algo", "sac", "--mode", "direct", "--steps", "300",
                               "--envs", "2", "--out", str(out), "--no-progress", "--set", "sim.duration=1.0",
                               "--set", "rl.sac.buffer_size=2000", "--set", "rl.sac.learning_starts=100",
                               "--set", "rl.sac.batch_size=64"], capsys)
    assert rc == 0, err
    assert "sac direct, 300 steps on 2 ship(s), 6 episode(s)" in stdout
    tags = _scalars(out / "tensorboard" / "SAC_1")
    assert "tracking/rmse_pos" in tags and "train/actor_loss" in tags
