"""The one parser of a part's ``Params`` table (acship.config.fields.parse_params): every kind of part reads
its table through it, with one-line errors naming the key; the built-in EKF and gaussian sensor declare
their settings as a plugin does and today's keys keep working."""

from __future__ import annotations

import dataclasses

import pytest

from acship.config import load_config
from acship.config.fields import opt, parse_params, part_params
from acship.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Declared:
    gain: float = opt(1.0, "a gain", lo=0.0, lo_open=True)
    mode: str = opt("a", "a mode", choices=("a", "b"))
    steps: int = opt(3, "a count", lo=1)
    arms: tuple = opt((1.0, 2.0), "two lever arms (m)")
    on: bool = opt(False, "a switch")


@dataclasses.dataclass
class Plain:
    kp: list = dataclasses.field(default_factory=lambda: [1.0, 2.0, 3.0])
    n: int = 2
    tol: float = 1e-6


@pytest.mark.parametrize("data, message", [
    ({"gian": 1.0}, "unknown key 'x.params.gian' for part 'p'; allowed keys: gain, mode, steps, arms, on"),
    ({"gain": 0.0}, r"x.params.gain: 0.0 is out of range; allowed (0.0, inf]"),
    ({"gain": "big"}, "x.params.gain: expected a finite number, got 'big'"),
    ({"gain": float("nan")}, "x.params.gain: expected a finite number, got nan"),
    ({"mode": "c"}, "x.params.mode: 'c' is not allowed; allowed values: 'a', 'b'"),
    ({"steps": 0}, "x.params.steps: 0 is out of range; allowed [1, inf]"),
    ({"steps": 1.5}, "x.params.steps: expected an integer, got 1.5"),
    ({"arms": [1.0]}, "x.params.arms: expected a list of 2 numbers, got [1.0]"),
    ({"on": 1}, "x.params.on: expected true or false, got 1"),
])
def test_declared_fields_are_checked_key_by_key(data, message):
    with pytest.raises(ConfigError) as e:
        parse_params(Declared, data, "x.params", "part 'p'")
    assert str(e.value) == message


def test_declared_values_are_typed():
    p = parse_params(Declared, {"gain": 2, "arms": [3, 4], "steps": 2.0}, "x.params", "part 'p'")
    assert p == Declared(gain=2.0, mode="a", steps=2, arms=(3.0, 4.0))
    assert isinstance(p.gain, float) and isinstance(p.steps, int) and isinstance(p.arms[0], float)
    assert parse_params(Declared, None, "x.params", "part 'p'") == Declared()


def test_plain_fields_take_their_type_from_the_default():
    p = parse_params(Plain, {"kp": 4, "tol": 1}, "controller.params", "controller 'c'")
    assert p.kp == [4.0, 4.0, 4.0] and isinstance(p.tol, float)          # a single number for all three
    with pytest.raises(ConfigError, match=r"^controller.params.kp: expected 3 values, got 2$"):
        parse_params(Plain, {"kp": [1.0, 2.0]}, "controller.params", "controller 'c'")
    with pytest.raises(ConfigError, match=r"^controller.params.n: expected a finite number, got inf$"):
        parse_params(Plain, {"n": float("inf")}, "controller.params", "controller 'c'")


def test_a_part_without_params_takes_no_keys():
    class Part:
        kind, Params = "bare", None
    assert part_params(Part, {}, "sea.params", "sea model") is None
    with pytest.raises(ConfigError, match=r"^unknown key 'sea.params.x' for sea model 'bare', which takes no "):
        part_params(Part, {"x": 1}, "sea.params", "sea model")


def test_check_method_runs_last_with_the_key():
    @dataclasses.dataclass
    class Ranged:
        lo: float = opt(0.0, "low")
        hi: float = opt(1.0, "high")

        def check(self, key):
            if self.lo >= self.hi:
                raise ConfigError(f"{key}.lo: must be below {key}.hi")
    with pytest.raises(ConfigError, match=r"^t.params.lo: must be below t.params.hi$"):
        parse_params(Ranged, {"lo": 2.0}, "t.params", "t")


def test_every_part_kind_uses_the_one_parser():
    from acship.config import fields
    from acship.control import base as control
    from acship.plant.actuators import params as actuators
    from acship.plant.vessels import base as vessels
    assert control.parse_dataclass is fields.parse_params
    assert actuators.parse_params is fields.parse_params and actuators.parse_part_params is fields.part_params
    assert vessels.parse_params is fields.parse_params


EKF = ["sensors.enabled=true", "estimator.kind='ekf'"]


def test_ekf_settings_from_either_place():
    from acship.estimation.observers import EKFEstimator
    old = EKFEstimator.settings(load_config(None, overrides=EKF + ["estimator.bias_noise=0.2"]))
    new = EKFEstimator.settings(load_config(None, overrides=EKF + ["estimator.params.bias_noise=0.2"]))
    assert old == new and new.bias_noise == 0.2
    d = EKFEstimator.settings(load_config(None, overrides=EKF))
    assert d.bias_noise == 0.05 and d.process_noise == [0.3, 0.3, 0.3]   # the schema's defaults


@pytest.mark.parametrize("overrides, message", [
    (EKF + ["estimator.params.bias_nois=0.2"], "unknown key 'estimator.params.bias_nois' for estimator 'ekf'; "
                                               "allowed keys: backend, process_noise"),
    (EKF + ["estimator.params.bias_noise=-1.0"], r"estimator.params.bias_noise: -1.0 is out of range; allowed [0.0"),
    (EKF + ["estimator.bias_noise=0.3", "estimator.params.bias_noise=0.2"],
     "estimator.params.bias_noise: estimator.bias_noise is set too; set it in one place"),
    (["estimator.params.bias_noise=0.2"], "unknown key 'estimator.params.bias_noise' for estimator 'none', which "
                                          "takes no parameters"),
    (["sensors.params.dropout=1.0"], r"sensors.params.dropout: 1.0 is out of range; allowed [0.0, 1.0)"),
    (["sensors.dropout=1.0"], r"sensors.dropout: 1.0 is out of range; allowed [0.0, 1.0)"),
    (["sensors.params.sigma_p=0.1"], "unknown key 'sensors.params.sigma_p' for sensor 'gaussian'"),
])
def test_estimation_params_errors(overrides, message):
    with pytest.raises(ConfigError) as e:
        load_config(None, overrides=overrides)
    assert str(e.value).startswith(message)


def test_sensor_settings_reach_the_sensors():
    import torch

    from acship.estimation.observers import build_sensor_observer
    from acship.plant.cybership2 import ShipParams
    p = ShipParams.build("paper", "paper", dtype=torch.float64)
    a = load_config(None, overrides=["sensors.enabled=true", "sensors.params.rate_divisor=3", "sim.duration=0.2"])
    b = load_config(None, overrides=["sensors.enabled=true", "sensors.rate_divisor=3", "sim.duration=0.2"])
    sa, sb = build_sensor_observer(a, p).sensors, build_sensor_observer(b, p).sensors
    assert sa.rate_divisor == sb.rate_divisor == 3


# ------------------------------------------------------------------ a plugin's Params, declared the one way

@pytest.fixture
def unregister():
    """Registries to clean: the test's plugin parts leave no name behind for the tests after it."""
    added = []
    yield added
    for reg, name in added:
        reg._items.pop(name, None)


def test_a_plugin_estimator_reads_its_params_table(unregister):
    from acship.estimation.base import ESTIMATORS, Estimator
    from acship.estimation.observers import NoEstimator
    unregister.append((ESTIMATORS, "spec-test-estimator"))

    @ESTIMATORS.register("spec-test-estimator", replace=True)
    class Mine(Estimator):
        @dataclasses.dataclass(frozen=True)
        class Params:
            window: int = opt(4, "samples averaged", lo=1)

        @classmethod
        def build(cls, cfg, params, sensors, sigma):
            return NoEstimator.build(cfg, params, sensors, sigma)

    cfg = load_config(None, overrides=["estimator.kind='spec-test-estimator'", "estimator.params.window=7"])
    assert Mine.settings(cfg).window == 7
    with pytest.raises(ConfigError, match=r"^estimator.params.window: 0 is out of range; allowed \[1, inf\]$"):
        load_config(None, overrides=["estimator.kind='spec-test-estimator'", "estimator.params.window=0"])


def test_a_plugin_step_rule_gets_its_params(unregister):
    import torch

    from acship.learning.hdp import HDPLearner
    from acship.learning.rules import STEP_RULES, PlainStep
    unregister.append((STEP_RULES, "spec-test-step"))

    @STEP_RULES.register("spec-test-step", replace=True)
    class Scaled(PlainStep):
        @dataclasses.dataclass(frozen=True)
        class Params:
            gain: float = opt(1.0, "multiplies the plain step", lo=0.0)

        def scale(self, e, grads):
            return self.params.gain * torch.ones_like(e)

    ov = ["controller.kind='actdc'", "controller.learner.implementation='generic'",
          "controller.learner.critic_step='spec-test-step'", "controller.learner.params.critic_step={gain = 0.5}"]
    cfg = load_config(None, overrides=ov)
    learner = HDPLearner(cfg.controller.learner, 2, 0, torch.float64, "cpu")
    assert learner.critic_step.params.gain == 0.5
    assert learner.critic_step.scale(torch.zeros(2), []).tolist() == [0.5, 0.5]
    with pytest.raises(ConfigError, match=r"^unknown key 'controller.learner.params.critic_step.gian' for step rule "
                                          r"'spec-test-step'; allowed keys: gain$"):
        load_config(None, overrides=ov[:3] + ["controller.learner.params.critic_step={gian = 0.5}"])
