"""The Gymnasium environments on a vessel other than CyberShip II: the supply vessel stepped as the runner steps
it (residual a = 0 equals ``simulate`` of the same config with TDC), ship i of the batch as ship i alone, per-ship
resets mid-episode, and the refusals (a TDC residual on the underactuated Otter, the kernel, CyberShip II-sized
[rl.env] options, the Otter's yaw scale elsewhere).  The Otter's own direct env: tests/test_rl_otter.py."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")

from conftest import vector_env_equals_single_envs, write_ppo_config  # noqa: E402

from acship.cli import main  # noqa: E402
from acship.config import ConfigError, load_config  # noqa: E402
from acship.engine.backend import choose_env_backend  # noqa: E402
from acship.engine.runner import Simulation  # noqa: E402
from acship.rl import ENV_ID  # noqa: E402
from acship.rl.core import ShipBatch  # noqa: E402
from acship.rl.options import EnvOptions  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PRESETS = ROOT / "acship" / "config" / "presets"
SUPPLY, SUPPLY_LIMITS, OTTER = (PRESETS / f"{n}.toml" for n in ("supply_dp", "supply_dp_limits", "otter_waypoints"))
H = 0.1
#: the supply vessel's [rl.env] force scales (docs/RL.md, Other vessels): u_TDC ~ 1e6 N at a 10 m offset, and a
#: residual G action_scale a with G = Mbar of 0.005 m/s^2 (3.4e4 N in surge, 5.7e4 N in sway, 2.2e7 N m in yaw)
SCALES = {"scale_force": 1.0e6, "gain": "mbar", "action_scale": 0.005, "action_scale_direct": 5.0e5}
#: a Gauss-Markov current (Fossen 2021 Sec. 10.3), so that every ship and episode sees its own sea
CURRENT = ("sea.params={speed=0.5, direction_deg=20.0, speed_mu=0.01, speed_sigma=0.05, direction_mu=0.01, "
           "direction_sigma_deg=2.0}")
HAS_SB3 = importlib.util.find_spec("stable_baselines3") is not None


def supply(preset, n, seed, *extra):
    """The preset shortened to n steps, one ship, its seed, the Gauss-Markov current."""
    ov = [f"sim.duration={n * H}", "batch=1", "metrics.t_after=0.0", CURRENT, *extra]
    return load_config(preset, ov, seed=seed)


def simulate_eta(cfg, episode=0):
    """(T + 1, 3): ship 0's eta of the eager runner's episode."""
    return Simulation(cfg, episode=episode).run().arrays["eta"][:, 0]


@pytest.mark.parametrize("preset, actuators", [(SUPPLY, "ideal"), (SUPPLY_LIMITS, "limits"), (SUPPLY, "vessel")])
def test_zero_residual_on_the_supply_vessel_equals_simulate_with_tdc(preset, actuators):
    """Residual mode, a = 0 (U = u_TDC, eq. 23): ship i of a 3-ship vector env with seed 4 + i follows the runner's
    TDC run of the same config with seed 4 + i to round-off, under the ideal, `limits` and the vessel's own
    actuators (its six thrusters, PVS supply.py) and a random current; so do the episode's RMSEs (D31)."""
    n = 150
    cfg = supply(preset, n, 4, *cfg_extra(actuators))
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", config=cfg, mode="residual",
                        tde_recursion=cfg.controller.tde_recursion, **SCALES)
    assert venv.unwrapped.core.backend == "eager"
    _, info = venv.reset(seed=4)
    etas = [info["eta"]]
    for _ in range(n):
        *_, info = venv.step(np.zeros((3, 3), np.float32))
        etas.append(info["eta"])
    etas = np.array(etas)
    runs = [Simulation(supply(preset, n, 4 + i, *cfg_extra(actuators))).run() for i in range(3)]
    for i, res in enumerate(runs):
        want = res.arrays["eta"][:, 0]
        assert np.abs(want[-1, :2] - want[0, :2]).max() > 1.0           # the ship moved: a real trajectory
        np.testing.assert_allclose(etas[:, i], want, rtol=0, atol=1e-10)
        for ax in ("x", "y", "psi"):
            assert math.isclose(info["tracking"][f"rmse_{ax}"][i], res.per_ship[f"rmse_{ax}_all"][0],
                                rel_tol=1e-10, abs_tol=0)
    assert np.abs(etas[:, 1] - etas[:, 0]).max() > 1e-4                 # the ships' seas differ


def cfg_extra(actuators):
    """The override that sets the actuators where the preset does not."""
    return [f"actuators.kind='{actuators}'"] if actuators == "vessel" else []


def test_ship_i_of_the_batch_equals_ship_i_alone_under_random_actions():
    """Random residual actions under the vessel's `limits` actuators: ship i of a 3-ship vector env with seed
    7 + i equals the single env with seed 7 + i fed ship i's actions, to round-off."""
    n = 80
    cfg = supply(SUPPLY_LIMITS, n, 7)
    acts = np.random.default_rng(0).uniform(-1, 1, (n, 3, 3)).astype(np.float32)
    vector_env_equals_single_envs(cfg, SCALES, acts, 7, atol=1e-10)


def test_a_ship_reset_mid_run_starts_its_own_episode():
    """ShipBatch on the supply vessel with the vessel's thrusters and a random current: ship 1 is reset into its
    episode 1 while ship 0 runs on; ship 0 still equals the runner's episode 0 (seed 3) and ship 1, from its
    reset on, the runner's episode 1 (seed 4): the reset ship's state, thruster state and sea are its own."""
    m, n = 20, 40
    cfg = supply(SUPPLY, m + n, 3, "actuators.kind='vessel'")
    opts = EnvOptions.from_dict({"tde_recursion": cfg.controller.tde_recursion, **SCALES})
    b = ShipBatch(cfg, opts, 2)
    b.reset(np.array([True, True]), np.array([3, 4]), np.array([0, 0]))
    b.observe()
    zero = torch.zeros(2, 3, dtype=torch.float64)
    e0, e1 = [b.eta[0].clone()], []
    for _ in range(m):
        b.step(zero)
        e0.append(b.eta[0].clone())
    b.reset(np.array([False, True]), np.array([3, 4]), np.array([0, 1]))
    b.observe()
    e1.append(b.eta[1].clone())
    for _ in range(n):
        b.step(zero)
        e0.append(b.eta[0].clone())
        e1.append(b.eta[1].clone())
    np.testing.assert_allclose(torch.stack(e0).numpy(), simulate_eta(cfg), rtol=0, atol=1e-10)
    cfg1 = supply(SUPPLY, m + n, 4, "actuators.kind='vessel'")
    np.testing.assert_allclose(torch.stack(e1).numpy(), simulate_eta(cfg1, episode=1)[:n + 1], rtol=0, atol=1e-10)
    assert np.abs(simulate_eta(cfg1, episode=1) - simulate_eta(cfg1))[-1].max() > 1e-4   # episodes differ


# ------------------------------------------------------------------ refusals
def test_a_tdc_residual_on_the_otter_is_refused_naming_rl_env_mode():
    cfg = load_config(OTTER, ["sim.duration=1.0"])
    with pytest.raises(ConfigError) as exc:
        gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=cfg, **SCALES)
    msg = str(exc.value)
    assert msg.startswith("rl.env.mode: 'residual' is not possible here: vessel.kind = 'otter' is underactuated")
    assert "needs a fully actuated vessel" in msg and "allowed: 'direct'" in msg and "\n" not in msg, msg


@pytest.mark.parametrize("preset", [SUPPLY, None])
def test_the_otters_yaw_scale_is_refused_on_a_fully_actuated_vessel(preset):
    """action_scale_direct_yaw sizes the Otter's (X, N) action only; on the supply vessel and CyberShip II it is
    refused in one line (their direct action has one scale for the three axes)."""
    cfg = supply(SUPPLY, 10, 0) if preset else load_config(ROOT / "research" / "configs" / "case1_tdc.toml",
                                                            ["sim.duration=1.0"])
    with pytest.raises(ConfigError, match=r"^rl.env.action_scale_direct_yaw: sizes the yaw moment"):
        ShipBatch(cfg, EnvOptions.from_dict({**SCALES, "mode": "direct", "action_scale_direct_yaw": 10.0}), 1)


def test_the_kernel_is_refused_for_the_supply_vessel_and_auto_picks_eager():
    cfg = supply(SUPPLY, 10, 0)
    opts = EnvOptions.from_dict(SCALES)
    with pytest.raises(ConfigError, match=r"^engine: 'fused' is not possible for the vector env \(vessel.kind = "
                                          r"'supply' runs on the eager engine"):
        ShipBatch(cfg, opts, 2, engine="fused")
    assert ShipBatch(cfg, opts, 2, engine="auto").backend == "eager"
    import dataclasses

    assert choose_env_backend(dataclasses.replace(cfg, engine="auto"), opts).name == "eager"
    with pytest.raises(ConfigError, match=r"^engine: 'fused' is not possible"):   # at load, as the runner
        load_config(SUPPLY, ["engine='fused'"])


@pytest.mark.parametrize("options, key", [
    ({"scale_force": 50.0}, "rl.env.scale_force: 50.0 is CyberShip II's default"),
    ({"action_scale": 1.0}, "rl.env.action_scale: 1.0 is CyberShip II's default"),
    ({"mode": "direct", "action_scale_direct": 20.0}, "rl.env.action_scale_direct: 20.0 is CyberShip II's default"),
])
def test_cybership2_sized_options_are_refused_on_the_supply_vessel(options, key):
    with pytest.raises(ConfigError) as exc:
        ShipBatch(supply(SUPPLY, 10, 0), EnvOptions.from_dict({**SCALES, **options}), 1)
    assert str(exc.value).startswith(key) and "vessel.kind = 'supply'" in str(exc.value), str(exc.value)
    # u_TDC left out of the observation: its scale is not needed
    ShipBatch(supply(SUPPLY, 10, 0), EnvOptions.from_dict({**SCALES, "scale_force": 50.0, "include_u_tdc": False}), 1)


# ------------------------------------------------------------------ acship rl train
def learning_config(tmp_path, base, env=SCALES):
    """A learning config on ``base``: a 5 s episode, PPO with 64-step rollouts."""
    return write_ppo_config(tmp_path / "rl_supply.toml", base, env,
                            head=["[sim]", "duration = 5.0", "[metrics]", "t_after = 0.0"],
                            rl=["checkpoint_every = 1000000"], n_timesteps=256)


@pytest.mark.skipif(not HAS_SB3, reason="needs the rl extra (stable-baselines3)")
def test_rl_train_ppo_on_the_supply_vessel_writes_its_folder(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["rl", "train", str(learning_config(tmp_path, SUPPLY_LIMITS)), "--out", str(out), "--seed", "1",
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert (out / "model_final.zip").is_file() and (out / "config.toml").is_file()
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) >= 3 and rows[0].startswith("timesteps,ship,rmse_x")   # 256 steps = 2 ships x 2.5 episodes
    ev = tmp_path / "eval"      # the trained policy as a controller of the same vessel, through simulate
    rc = main(["simulate", str(out / "policy.toml"), "--out", str(ev), "--batch", "2", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    assert (ev / "metrics.json").is_file() and np.load(ev / "trajectory.npz")["eta"].shape == (51, 2, 3)


@pytest.mark.skipif(not HAS_SB3, reason="needs the rl extra (stable-baselines3)")
@pytest.mark.parametrize("base, env, field", [
    (OTTER, SCALES, "rl.env.mode: 'residual' is not possible here: vessel.kind = 'otter' is underactuated"),
    (SUPPLY, {**SCALES, "scale_force": 50.0}, "rl.env.scale_force: 50.0 is CyberShip II's default"),
])
def test_rl_train_refusals_are_one_line_exit_2_nothing_written(tmp_path, capsys, base, env, field):
    out = tmp_path / "out"
    rc = main(["rl", "train", str(learning_config(tmp_path, base, env)), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and field in err and "Traceback" not in err, err
    assert not out.exists()
