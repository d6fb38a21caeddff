"""The Otter USV in the Gymnasium environments: a direct policy whose action is its body force (X, N).

A constant action equals ``simulate`` of the same config under an open-loop controller that demands the same body
force (U = R(psi) (X, 0, N), as the guidance controller forms its demand), bit for bit on the eager engine; ship i
of a batch equals ship i alone; a ship's reset restarts its whole 6-DOF state while the others run on; diverged and
non-finite ships are frozen whole and terminated; the env passes gymnasium's checker; ``acship rl train`` trains a
PPO policy on examples/rl_otter.toml, which runs as ``controller.kind = "policy"`` through simulate and follows the
env's rollout there; and each refusal is one line with exit status 2."""

import importlib.util
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")

from conftest import vector_env_equals_single_envs, write_ppo_config  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from acship.cli import main  # noqa: E402
from acship.config import ConfigError, load_config  # noqa: E402
from acship.config.fields import opt  # noqa: E402
from acship.control.base import Controller, register_controller  # noqa: E402
from acship.engine.runner import Simulation  # noqa: E402
from acship.plant import body_to_inertial  # noqa: E402
from acship.rl import ENV_ID  # noqa: E402
from acship.rl.core import ShipBatch  # noqa: E402
from acship.rl.options import EnvOptions  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OTTER = ROOT / "acship" / "config" / "presets" / "otter_waypoints.toml"
EXAMPLE = ROOT / "examples" / "rl_otter.toml"
H = 0.05
#: the Otter's [rl.env] (examples/rl_otter.toml): a direct body-force action, X = 150 a_X N, N = 40 a_N N m
OPTS = {"mode": "direct", "action_frame": "body", "include_u_tdc": False, "action_scale_direct": 150.0,
        "action_scale_direct_yaw": 40.0}
#: a Gauss-Markov current (Fossen 2021 Sec. 10.3), so that every ship and episode sees its own sea
CURRENT = ("sea.params={speed=0.3, direction_deg=90.0, speed_mu=0.01, speed_sigma=0.05, direction_mu=0.01, "
           "direction_sigma_deg=5.0}")
HAS_SB3 = importlib.util.find_spec("stable_baselines3") is not None
KIND = "test-constant-body-force"


@pytest.fixture
def open_loop(registries_restored):
    """An open-loop controller demanding the constant body force (X, 0, N): U = R(psi) (X, 0, N) (D4)."""

    @register_controller(KIND, replace=True)
    class ConstantBodyForce(Controller):
        needs_full_actuation = False

        @dataclass(frozen=True)
        class Params:
            X: float = opt(0.0, "surge force (N)")
            N: float = opt(0.0, "yaw moment (N m)")

        def __init__(self, params=None):
            self.p = params or self.Params()

        def reset(self, batch, dtype, device, episode=0):
            self.tau = torch.tensor([self.p.X, 0.0, self.p.N], dtype=dtype, device=device).expand(batch, 3)

        def act(self, k, obs, ref):
            return body_to_inertial(obs.eta[:, 2], self.tau), {}

    return ConstantBodyForce


def otter(n, seed, *extra, action=(0.0, 0.0)):
    """The Otter preset, n steps, one ship, the Gauss-Markov current, the open-loop controller of the body force
    that ``action`` asks for under OPTS."""
    X, N = OPTS["action_scale_direct"] * action[0], OPTS["action_scale_direct_yaw"] * action[1]
    ov = [f"sim.duration={n * H}", "batch=1", "metrics.t_after=0.0", CURRENT, f"controller.kind='{KIND}'",
          f"controller.params={{X={X!r}, N={N!r}}}", *extra]
    return load_config(OTTER, ov, seed=seed)


def run(cfg, episode=0):
    """(eta, nu): (T + 1, 3) each, ship 0 of the eager runner's episode."""
    r = Simulation(cfg, episode=episode).run()
    return r.arrays["eta"][:, 0], r.arrays["nu"][:, 0]


def rollout(env, actions, seed):
    """(eta, nu): (n + 1, [B,] 3) of an env reset with ``seed`` and stepped with ``actions``: (n, [B,] 2)."""
    _, info = env.reset(seed=seed)
    etas, nus = [info["eta"]], [info["nu"]]
    for a in actions:
        *_, info = env.step(a)
        etas.append(info["eta"])
        nus.append(info["nu"])
    return np.array(etas), np.array(nus)


# ------------------------------------------------------------------ the env against simulate
@pytest.mark.parametrize("actuators", ["vessel", "ideal"])
@pytest.mark.parametrize("action", [(0.0, 0.0), (0.5, -0.25)])
def test_a_constant_action_equals_simulate_open_loop_bit_for_bit(open_loop, actuators, action):
    """Single env (seed 4) against the runner's one-ship run (seed 4) of the same config with the open-loop
    controller of the same body force: eta and nu equal bit for bit over 120 steps, under the Otter's propellers
    (PVS's allocation, limits and lag) and under ideal actuation, in a Gauss-Markov current."""
    n = 120
    cfg = otter(n, 4, f"actuators.kind='{actuators}'", action=action)
    env = gym.make(ENV_ID, config=cfg, **OPTS)
    assert env.unwrapped.core.backend == "eager" and env.action_space.shape == (2,)
    etas, nus = rollout(env, np.tile(np.float32(action), (n, 1)), 4)
    want_eta, want_nu = run(cfg)
    assert np.abs(want_eta[-1, :2] - want_eta[0, :2]).max() > 0.5     # the ship moved: a real trajectory
    assert np.array_equal(etas, want_eta) and np.array_equal(nus, want_nu)


def test_ship_i_of_the_vector_env_equals_simulate_with_seed_s_plus_i(open_loop):
    """Three ships, seed 4: ship i follows the runner's run with seed 4 + i (its own current) to round-off."""
    n, action = 100, (0.5, -0.25)
    cfg = otter(n, 4, action=action)
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", config=cfg, **OPTS)
    etas, _ = rollout(venv, np.tile(np.float32(action), (n, 3, 1)), 4)
    for i in range(3):
        np.testing.assert_allclose(etas[:, i], run(otter(n, 4 + i, action=action))[0], rtol=0, atol=1e-12)
    assert np.abs(etas[:, 1] - etas[:, 0]).max() > 1e-3                 # the ships' currents differ


def test_ship_i_of_the_batch_equals_ship_i_alone_under_random_actions(open_loop):
    """Random (X, N) actions: ship i of a 3-ship vector env with seed 7 + i equals the single env with seed 7 + i
    fed ship i's actions, state and reward, to round-off."""
    n = 80
    cfg = otter(n, 7)
    acts = np.random.default_rng(0).uniform(-1, 1, (n, 3, 2)).astype(np.float32)
    etas = vector_env_equals_single_envs(cfg, OPTS, acts, 7, atol=1e-12)
    assert np.abs(np.diff(etas[:, :, 2], axis=0)).max() > 1e-3        # the random moments turn the ships


def test_a_ship_reset_mid_run_restarts_its_whole_6dof_state(open_loop):
    """ShipBatch of 2 Otters, a constant action: ship 1 is reset into its episode 1 at step 30 while ship 0 runs
    on.  Its full state is then the initial one (heave, roll, pitch and their rates 0, VesselPlant.start) while
    ship 0's heave and roll are not; ship 0 equals the runner's episode 0 (seed 3), ship 1 from its reset on the
    runner's episode 1 (seed 4): the reset ship's 6-DOF state, shaft speeds and current are its own."""
    m, n, action = 30, 60, (0.5, -0.25)
    cfg = otter(m + n, 3, action=action)
    b = ShipBatch(cfg, EnvOptions.from_dict(OPTS), 2)
    b.reset(np.array([True, True]), np.array([3, 4]), np.array([0, 0]))
    b.observe()
    a = torch.tensor([action, action], dtype=torch.float64)
    e0, e1 = [b.eta[0].clone()], []
    for _ in range(m):
        b.step(a)
        e0.append(b.eta[0].clone())
    before = [x[0].clone() for x in b.plant.full]
    b.reset(np.array([False, True]), np.array([3, 4]), np.array([0, 1]))
    eta0, nu0 = b.plant.full[0][1], b.plant.full[1][1]
    start = torch.tensor([0.0, -8.0, 0.0, 0.0, 0.0, 0.0], dtype=torch.float64)   # the preset's offset, upright
    assert torch.equal(eta0, start) and torch.equal(nu0, torch.zeros(6, dtype=torch.float64))
    assert all(torch.equal(x[0], y) for x, y in zip(b.plant.full, before))            # ship 0 untouched
    assert before[0][2:5].abs().min() > 1e-6 and before[1][2:5].abs().max() > 1e-6    # ship 0 heaves and rolls
    b.observe()
    e1.append(b.eta[1].clone())
    for _ in range(n):
        b.step(a)
        e0.append(b.eta[0].clone())
        e1.append(b.eta[1].clone())
    np.testing.assert_allclose(torch.stack(e0).numpy(), run(cfg)[0], rtol=0, atol=1e-12)
    cfg1 = otter(m + n, 4, action=action)
    np.testing.assert_allclose(torch.stack(e1).numpy(), run(cfg1, episode=1)[0][:n + 1], rtol=0, atol=1e-12)
    assert np.abs(run(cfg1, episode=1)[0] - run(cfg1)[0])[-1].max() > 1e-4           # the episodes differ


def test_diverged_and_non_finite_ships_are_frozen_whole_and_reset(open_loop):
    """sim.velocity_bound = 0.5 m/s: ship 1 at full thrust crosses it, ship 2 gets a NaN action at step 3, ship 0
    drifts.  Each of ships 1 and 2 is terminated on that step with its whole 6-DOF state frozen at the last finite
    one; the next step (NEXT_STEP autoreset) restarts it upright at the initial state; ship 0 runs on."""
    cfg = otter(200, 1, "sim.velocity_bound=0.5")
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", config=cfg, **OPTS)
    core = venv.unwrapped.core
    venv.reset(seed=1)
    ended = {}
    for k in range(80):
        a = np.array([[0.0, 0.0], [1.0, 0.0], [np.nan if k == 3 else 0.0, 0.0]], np.float32)
        full = [x.clone() for x in core.plant.full]
        _, r, term, trunc, info = venv.step(a)
        for i in (1, 2):
            if term[i] and i not in ended:
                ended[i] = k
                assert all(torch.equal(x[i], y[i]) for x, y in zip(core.plant.full, full)), i   # frozen whole
                assert r[i] < -OPTS.get("termination_penalty", 100.0) + 1e-9
        if 1 in ended and k == ended[1] + 1:           # reset on the next step
            assert torch.equal(core.plant.full[0][1], torch.tensor([0.0, -8.0, 0, 0, 0, 0], dtype=torch.float64))
            assert torch.equal(core.plant.full[1][1], torch.zeros(6, dtype=torch.float64))
            break
    assert ended.get(2) == 3 and ended.get(1, 0) > 3
    assert not term[0] and core.k[0] == ended[1] + 2


def test_the_otter_env_passes_gymnasiums_checker(open_loop):
    """check_env without a warning, with and without the last action; the observation's sizes."""
    cfg = otter(40, 0)
    for last, size in ((False, 17), (True, 19)):                     # 14 + nu, + (a_X, a_N) of the last step
        env = gym.make(ENV_ID, config=cfg, **OPTS, include_last_action=last)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        assert [str(w.message) for w in caught] == []
        assert env.observation_space.shape == (size,) and env.action_space.shape == (2,)
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs[14:17], info["nu"].astype(np.float32))   # nu / scale_velocity (1 m/s)


# ------------------------------------------------------------------ refusals
@pytest.mark.parametrize("options, head", [
    ({"mode": "residual"}, "rl.env.mode: 'residual' is not possible here: vessel.kind = 'otter' is underactuated"),
    ({"include_u_tdc": True}, "rl.env.include_u_tdc: true is not possible here"),
    ({"action_frame": "inertial"}, "rl.env.action_frame: 'inertial' is not possible here"),
    ({"action_scale_direct_yaw": None}, "rl.env.action_scale_direct_yaw: not set"),
    ({"action_scale_direct": 20.0}, "rl.env.action_scale_direct: 20.0 is CyberShip II's default"),
])
def test_bad_env_options_on_the_otter_are_one_line(open_loop, options, head):
    opts = {k: v for k, v in {**OPTS, **options}.items() if v is not None}
    with pytest.raises(ConfigError) as exc:
        ShipBatch(otter(10, 0), EnvOptions.from_dict(opts), 1)
    assert str(exc.value).startswith(head) and "\n" not in str(exc.value), str(exc.value)


def learning_config(tmp_path, env):
    """A learning config on the Otter preset with the [rl.env] table ``env``: PPO, 64-step rollouts."""
    return write_ppo_config(tmp_path / "rl_otter_bad.toml", OTTER, env)


@pytest.mark.skipif(not HAS_SB3, reason="needs the rl extra (stable-baselines3)")
@pytest.mark.parametrize("options, field", [
    ({"mode": "residual"}, "rl.env.mode: 'residual' is not possible here"),
    ({"action_scale_direct_yaw": None}, "rl.env.action_scale_direct_yaw: not set"),
    ({"action_scale_direct": None}, "rl.env.action_scale_direct: 20.0 is CyberShip II's default"),
])
def test_rl_train_refusals_on_the_otter_exit_2_nothing_written(tmp_path, capsys, options, field):
    env = {k: v for k, v in {**OPTS, **options}.items() if v is not None}
    out = tmp_path / "out"
    rc = main(["rl", "train", str(learning_config(tmp_path, env)), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and field in err and "Traceback" not in err, err
    assert not out.exists()


# ------------------------------------------------------------------ acship rl train, then simulate
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """examples/rl_otter.toml trained by ``acship rl train``: PPO, 2 ships, 256 steps of 2 s episodes."""
    if not HAS_SB3:
        pytest.skip("needs the rl extra (stable-baselines3)")
    out = tmp_path_factory.mktemp("rl_otter") / "run"
    rc = main(["rl", "train", str(EXAMPLE), "--out", str(out), "--seed", "1", "--steps", "256", "--envs", "2",
               "--set", "sim.duration=2.0", "--set", "rl.ppo.n_steps=64", "--set", "rl.ppo.batch_size=64",
               "--set", "rl.ppo.n_epochs=1", "--no-progress"])
    assert rc == 0
    return out


def test_rl_train_ppo_on_the_otter_writes_its_folder(trained):
    """A short SB3 PPO run end to end: model, config, episodes (256 steps = 2 ships x 3.2 episodes of 40 steps)."""
    assert (trained / "model_final.zip").is_file() and (trained / "policy.toml").is_file()
    rows = (trained / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("timesteps,ship,rmse_x") and len(rows) == 1 + 6
    import tomllib

    saved = tomllib.loads((trained / "config.toml").read_text())
    assert saved["vessel"]["kind"] == "otter" and saved["rl"]["env"]["action_scale_direct_yaw"] == 40.0


def test_the_trained_policy_runs_through_simulate_and_follows_the_env(trained, tmp_path, capsys):
    """``acship simulate policy.toml`` (controller.kind = "policy") on the Otter: a batch of 2 runs, and the
    one-ship run with seed 5 equals the single env reset with seed 5 driven by the same actor, bit for bit."""
    ev = tmp_path / "eval"
    rc = main(["simulate", str(trained / "policy.toml"), "--out", str(ev), "--batch", "2", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    with np.load(ev / "trajectory.npz") as z:
        assert z["eta"].shape == (41, 2, 3) and z["action"].shape == (40, 2, 2) and np.isfinite(z["eta"]).all()
    from acship.rl.policy import load_actor

    actor = load_actor(trained / "model_final.zip", "ppo")
    cfg = load_config(trained / "policy.toml", ["batch=1"], seed=5)
    env = gym.make(ENV_ID, config=cfg, **_trained_env(trained))      # the run's [rl.env], as the controller's
    obs, info = env.reset(seed=5)
    etas, acts, done = [info["eta"]], [], False
    while not done:
        a = actor(torch.from_numpy(obs[None])).numpy()[0]
        acts.append(a)
        obs, r, term, trunc, info = env.step(a)
        etas.append(info["eta"])
        done = term or trunc
    res = Simulation(cfg).run()
    assert np.abs(np.array(acts)).max() > 1e-3                          # the policy acts
    assert np.array_equal(np.array(etas), res.arrays["eta"][:, 0])
    assert np.array_equal(np.array(acts, dtype=np.float64), res.arrays["action"][:, 0])


@pytest.mark.parametrize("config, extra, head", [
    ("policy", ["controller.params.mode='residual'"], "controller.params.mode: 'residual' is not possible here"),
    ("supply", [], "controller.params.action_scale_direct_yaw: sizes the yaw moment"),
])
def test_the_otters_policy_refused_where_its_action_does_not_fit(trained, tmp_path, capsys, config, extra, head):
    """Through simulate, exit 2, one line, nothing written: the Otter's policy as a TDC residual, and on the fully
    actuated supply vessel (its (X, N) yaw scale has no meaning there)."""
    ck = (trained / "model_final.zip").as_posix()
    if config == "policy":
        args = [str(trained / "policy.toml")]
    else:
        args = [str(ROOT / "acship" / "config" / "presets" / "supply_dp.toml"), "--set", "controller.kind='policy'",
                "--set", f"controller.params={{checkpoint='{ck}'}}"]
    out = tmp_path / "eval"
    rc = main(["simulate", *args, *sum((["--set", e] for e in extra), []), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and head in err and "Traceback" not in err, err
    assert not out.exists()


def _trained_env(run_folder):
    """The [rl.env] of the training run (config.toml)."""
    import tomllib

    return tomllib.loads((run_folder / "config.toml").read_text())["rl"]["env"]
