"""One field-spec mechanism for every settings file, and one validation per run.

The `[rl]` table, the sweep file and the robustness study file are declared with the run config's field
specs (acship.config.fields.opt) and checked by the same builder; a `simulate` of a config validates it
once, however many layers (simulate, the simulation, the runner, the observer) ask."""

from __future__ import annotations

import dataclasses

import pytest

import acship
from acship.config import load as load_mod
from acship.config.fields import build_section
from acship.errors import ConfigError


def _count_checks(monkeypatch) -> list:
    calls = []
    real = load_mod.check_config

    def counting(cfg):
        calls.append(1)
        return real(cfg)
    monkeypatch.setattr(load_mod, "check_config", counting)
    return calls


def test_simulate_validates_a_loaded_config_not_again(monkeypatch):
    calls = _count_checks(monkeypatch)
    cfg = acship.load_config("case1_tdc", overrides=["sim.duration=0.2", "engine='eager'"])
    assert len(calls) == 1
    acship.simulate(cfg)
    assert len(calls) == 1                      # simulate, Simulation and Runner found it checked


def test_simulate_validates_a_config_built_in_code_once(monkeypatch):
    calls = _count_checks(monkeypatch)
    cfg = acship.RunConfig()
    cfg.sim.duration, cfg.engine = 0.2, "eager"
    acship.simulate(cfg)
    assert len(calls) == 1


def test_a_config_changed_after_loading_is_validated_again(monkeypatch):
    calls = _count_checks(monkeypatch)
    cfg = acship.load_config(None, overrides=["sim.duration=0.2"])
    cfg.sim.dt = -1.0
    with pytest.raises(ConfigError, match=r"^sim.dt: -1.0 is out of range; allowed \(0.0, inf\]$"):
        acship.simulate(cfg)
    assert len(calls) == 1                      # the load; the changed config failed before its cross checks


def test_the_estimation_check_runs_for_a_changed_config():
    from acship.estimation import build_observer
    from acship.plant.cybership2 import ShipParams
    cfg = acship.load_config(None, overrides=["sensors.enabled=true", "estimator.kind='ekf'"])
    cfg.estimator.p0_velocity = 0.0
    with pytest.raises(ConfigError, match="estimator.p0_velocity: must be > 0"):
        build_observer(cfg, ShipParams.build("paper", "paper"))


# ------------------------------------------------------------------ the other settings files use the same specs

def _spec_fields(cls):
    return [f for f in dataclasses.fields(cls) if "doc" in f.metadata]


@pytest.mark.parametrize("spec", ["rl", "env", "ppo", "sac", "policy_kwargs", "sweep", "study"])
def test_every_key_is_a_field_spec(spec):
    from acship.rl.options import EnvOptions, PolicyKwargs, PPOHyper, RLTable, SACHyper
    from acship.studies.robustness.study import StudySpec
    from acship.sweeps.sweep_spec import SweepFile
    cls = {"rl": RLTable, "env": EnvOptions, "ppo": PPOHyper, "sac": SACHyper, "policy_kwargs": PolicyKwargs,
           "sweep": SweepFile, "study": StudySpec}[spec]
    assert _spec_fields(cls) == list(dataclasses.fields(cls))
    assert all(f.metadata["doc"] for f in dataclasses.fields(cls))


@pytest.mark.parametrize("raw, message", [
    ({"ppo": {"gamma": 1.5}}, r"rl.ppo.gamma: 1.5 is out of range; allowed [0.0, 1.0]"),
    ({"ppo": {"n_steps": 10.5}}, "rl.ppo.n_steps: expected an integer, got 10.5"),
    ({"env": {"w_e": -1}}, "rl.env.w_e: -1.0 is out of range; allowed [0.0, inf]"),
    ({"env": {"w_x": 1.0}}, "unknown key 'rl.env.w_x' in rl.env; allowed keys: mode, action_frame"),
    ({"ppo": {"learning_rate": "lin_0"}}, "rl.ppo.learning_rate: 'lin_0' is not allowed; expected 'lin_<number > 0>'"),
    ({"sac": {"ent_coef": -0.1}}, "rl.sac.ent_coef: -0.1 is out of range; allowed [0.0, inf]"),
    ({"ppo": {"policy_kwargs": {"n_critics": 2}}}, "unknown key 'rl.ppo.policy_kwargs.n_critics' in "
                                                   "rl.ppo.policy_kwargs"),
    ({"sac": {"policy_kwargs": {"n_critics": 0}}},
     "rl.sac.policy_kwargs.n_critics: 0 is out of range; allowed [1, inf]"),
])
def test_rl_table_errors_are_the_config_s(raw, message):
    from acship.rl.options import parse_rl
    with pytest.raises(ConfigError) as e:
        parse_rl(raw)
    assert str(e.value).startswith(message)


def test_rl_defaults_come_from_the_specs():
    from acship.rl.options import ENV_KEYS, PPO_KEYS, parse_rl
    s = parse_rl({})
    assert s.hyper["gamma"] == 0.99 and s.hyper["n_steps"] == 2048 and s.env.w_e == 0.1   # SB3 2.x, D22
    assert PPO_KEYS["learning_rate"].kind == "schedule" and ENV_KEYS["mode"].choices == ("residual", "direct")


def _sweep(tmp_path, text):
    (tmp_path / "base.toml").write_text("")
    p = tmp_path / "s.toml"
    p.write_text('base = "base.toml"\n[grid]\n"controller.kp" = [1.0, 2.0]\n' if not text else text)
    return p


@pytest.mark.parametrize("text, message", [
    ('base = "base.toml"\nships = 0\n', r"ships: 0 is out of range; allowed [1, inf]"),
    ('base = "base.toml"\nships = 2.0\n', "ships: expected an integer, got 2.0"),
    ('base = "base.toml"\nseed = -1\n', r"seed: -1 is out of range; allowed [0, inf]"),
    ('base = "base.toml"\nthreads = 0\n', r"threads: 0 is out of range; allowed [1, inf]"),
    ('base = "base.toml"\nshipz = 2\n', "sweep file: unknown key 'shipz'; allowed keys: name, description, base"),
])
def test_sweep_file_errors(tmp_path, text, message):
    from acship.sweeps.sweep_spec import load_sweep
    with pytest.raises(ConfigError) as e:
        load_sweep(_sweep(tmp_path, text), progress=False)
    assert str(e.value).startswith(message)


@pytest.mark.parametrize("text, message", [
    ("ships = 1\n", r"ships: 1 is out of range; allowed [2, inf]"),
    ('observers = ["kalman"]\n', "observers: 'kalman' is not allowed; allowed values: 'raw', 'ekf'"),
    ("sigma_p = [0.1, -0.1]\n", "sigma_p: expected a non-empty list of numbers >= 0"),
    ("speed = 1\n", "unknown key 'speed' in "),
])
def test_study_file_errors(tmp_path, text, message):
    from acship.studies.robustness.study import StudySpec
    p = tmp_path / "study.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        StudySpec.load(p)
    assert str(e.value).startswith(message)


def test_study_file_defaults():
    from acship.studies.robustness.study import StudySpec
    s = build_section(StudySpec, {"ships": 3})
    assert s.ships == 3 and s.observers == ["raw", "ekf"] and s.sigma_p[3] == 0.05


def test_a_value_of_another_type_is_a_change():
    from acship.config.load import is_validated
    cfg = acship.load_config(None)
    assert is_validated(cfg)
    cfg.sim.dt = 1                     # equal to 1.0, but not what the loader gave: checked (and typed) again
    assert not is_validated(cfg)
    assert isinstance(acship.validate_config(cfg).sim.dt, float)
