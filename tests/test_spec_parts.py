"""The parts that declare their settings like every other part: the D5 disturbance frames (``Params`` read from
``disturbance.frame_params``, built in one place), the learner implementations (``Params`` read from
``controller.learner.params.implementation``), and the structure of a sweep file (``[[cells]]``, axis tables,
``[baseline]``) declared as field specs with one-line errors."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
import torch

from acship.cli import main
from acship.config import load_config, preset_path
from acship.config.fields import build_section, opt
from acship.errors import ConfigError
from acship.learning import LEARNERS, build_learner
from acship.learning.hdp import HDPLearner
from acship.learning.implementations import register_learner
from acship.plant import FRAMES, DisturbanceFrame, ShipParams, build_frame, derivative
from acship.plant.frames import register_frame, rotate_to_body

ROOT = Path(__file__).resolve().parent.parent


# ------------------------------------------------------------------ D5 frames

class ScaledBodyForce(DisturbanceFrame):
    """tau_env = k Gamma, a body-frame force scaled by the frame's own setting (a plugin's frame with Params)."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        gain: float = opt(1.0, "k: multiplies Gamma", lo=0.0, lo_open=True)

    def tau(self, c, s, U, gamma, M_T):
        return rotate_to_body(c, s, U) + self.params.gain * gamma

    def env_force(self, M, psi, gamma):
        return self.params.gain * gamma


@pytest.fixture
def scaled_frame():
    """The plugin frame registered for one test (no name is left behind for the tests after it)."""
    register_frame("spec-test-scaled-body", replace=True)(ScaledBodyForce)
    yield ScaledBodyForce
    FRAMES._items.pop("spec-test-scaled-body", None)


@pytest.mark.parametrize("sets, message", [
    (["disturbance.frame_params={x = 1}"],
     "unknown key 'disturbance.frame_params.x' for disturbance frame 'paper-eq1'; allowed keys: none"),
    (["disturbance.frame='body-force'", "disturbance.frame_params={x = 1}"],
     "unknown key 'disturbance.frame_params.x' for disturbance frame 'body-force'; allowed keys: none"),
    (["disturbance.frame='spec-test-scaled-body'", "disturbance.frame_params={gian = 2.0}"],
     "unknown key 'disturbance.frame_params.gian' for disturbance frame 'spec-test-scaled-body'; allowed keys: gain"),
    (["disturbance.frame='spec-test-scaled-body'", "disturbance.frame_params={gain = 0.0}"],
     "disturbance.frame_params.gain: 0.0 is out of range; allowed (0.0, inf]"),
])
def test_frame_params_are_checked_key_by_key_at_load(scaled_frame, sets, message):
    with pytest.raises(ConfigError) as e:
        load_config(None, overrides=sets)
    assert str(e.value) == message


def test_frame_params_reach_the_plant(scaled_frame):
    """A frame's Params reach the plant through ``[disturbance]``: at nu = 0 (C(0) = 0, D(0) 0 = 0, eq. 1)
    nu_dot = M^-1 (R(psi)^T U + k Gamma), written out here by hand for the scaled body force."""
    cfg = load_config(None, overrides=["disturbance.frame='spec-test-scaled-body'",
                                       "disturbance.frame_params={gain = 2.5}"])
    assert build_frame(cfg.disturbance).params.gain == 2.5
    p = ShipParams.build("paper", "paper")
    psi = 0.7
    eta = torch.tensor([[1.0, -2.0, psi]], dtype=torch.float64)
    nu = torch.zeros(1, 3, dtype=torch.float64)
    U = torch.tensor([[3.0, -1.0, 0.5]], dtype=torch.float64)
    gamma = torch.tensor([[0.2, 0.4, -0.1]], dtype=torch.float64)
    c, s = math.cos(psi), math.sin(psi)
    tau = torch.tensor([[c * 3.0 + s * -1.0 + 2.5 * 0.2, -s * 3.0 + c * -1.0 + 2.5 * 0.4, 0.5 + 2.5 * -0.1]],
                       dtype=torch.float64)
    want = torch.linalg.solve(p.M, tau[0])
    eta_dot, nu_dot = derivative(p, cfg.disturbance, eta, nu, U, gamma)
    torch.testing.assert_close(nu_dot[0], want, rtol=1e-14, atol=1e-14)
    torch.testing.assert_close(eta_dot, torch.zeros(1, 3, dtype=torch.float64))
    # the default gain is 1: the body-force frame's numbers
    _, one = derivative(p, "spec-test-scaled-body", eta, nu, U, gamma)
    _, body = derivative(p, "body-force", eta, nu, U, gamma)
    torch.testing.assert_close(one, body, rtol=0, atol=0)


def test_every_builtin_frame_declares_params_and_is_built_in_one_place():
    for name in FRAMES.builtin_names():
        cls = FRAMES.get(name)
        assert dataclasses.is_dataclass(cls.Params) and dataclasses.fields(cls.Params) == ()
        assert build_frame(name).params == cls.Params()
    assert FRAMES.params_key == "disturbance.frame_params"
    # no caller builds a frame from its name by hand (FRAMES.get(name)()): every one goes through build_frame
    for path in (ROOT / "acship").rglob("*.py"):
        if path.name != "frames.py":
            assert not re.search(r"FRAMES\.get\([^()]*\)\(", path.read_text()), path


def test_the_kernel_takes_a_frame_only_where_it_has_its_maths():
    """The fused kernel codes the three built-in frames (csrc/fused.cpp); a plugin's frame registered under a
    built-in name is not the kernel's maths, so the kernel does not apply (the eager engine runs it)."""
    from acship.engine.fused_backend import fused_supported, kernel_frame
    from acship.engine.fused_env import env_kernel_supported
    from acship.rl.options import EnvOptions

    cfg = load_config(None, overrides=["disturbance.frame='body-force'"])
    assert fused_supported(cfg) == (True, "") and kernel_frame(cfg) == (2, "")
    assert env_kernel_supported(cfg, EnvOptions())[0]
    original = FRAMES.get("body-force")

    class Shadow(original):
        """A plugin's reading under the built-in name."""

    register_frame("body-force", replace=True)(Shadow)
    try:
        ok, why = fused_supported(cfg)
        assert not ok and why.startswith("disturbance.frame 'body-force' is a plugin's frame")
        assert env_kernel_supported(cfg, EnvOptions())[1] == why
    finally:
        register_frame("body-force", replace=True)(original)
    assert FRAMES.get("body-force") is original


def test_bad_frame_params_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["simulate", str(preset_path("case1_tdc")), "--out", str(out), "--no-progress",
                 "--set", "disturbance.frame_params={k = 1}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and not out.exists()
    assert "unknown key 'disturbance.frame_params.k' for disturbance frame 'paper-eq1'; allowed keys: none" in err[0]


# ------------------------------------------------------------------ learner implementations

class NotedLearner(HDPLearner):
    """The generic learner under another name, with a setting of its own (a plugin's implementation)."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        note: int = opt(1, "a count the implementation keeps", lo=0)


@pytest.fixture
def noted_learner():
    """The plugin implementation registered for one test."""
    register_learner("spec-test-impl", replace=True)(NotedLearner)
    yield NotedLearner
    LEARNERS._items.pop("spec-test-impl", None)


ACTDC = ["controller.kind='actdc'"]


@pytest.mark.parametrize("sets, message", [
    (["controller.learner.params.implementation={x = 1}"],
     "unknown key 'controller.learner.params.implementation.x' for learner implementation 'fast'; allowed keys: none"),
    (["controller.learner.implementation='generic'", "controller.learner.params.implementation={x = 1}"],
     "unknown key 'controller.learner.params.implementation.x' for learner implementation 'generic'; "
     "allowed keys: none"),
    (["controller.learner.implementation='spec-test-impl'", "controller.learner.params.implementation={note = -1}"],
     "controller.learner.params.implementation.note: -1 is out of range; allowed [0, inf]"),
    (["controller.learner.params.implementaton={}"],
     "unknown key 'controller.learner.params.implementaton'; allowed keys: rule, critic_target, critic_step, "
     "actor_step, implementation"),
])
def test_learner_implementation_params_are_checked_at_load(noted_learner, sets, message):
    with pytest.raises(ConfigError) as e:
        load_config(None, overrides=ACTDC + sets)
    assert str(e.value) == message


def test_learner_implementations_declare_params_and_receive_them(noted_learner):
    for name in LEARNERS.builtin_names():
        cls = LEARNERS.get(name)
        assert dataclasses.is_dataclass(cls.Params) and dataclasses.fields(cls.Params) == ()
    cfg = load_config(None, overrides=ACTDC + ["controller.learner.implementation='spec-test-impl'",
                                               "controller.learner.params.implementation={note = 3}"])
    learner = build_learner(cfg.controller.learner, 2, 0, torch.float64, "cpu")
    assert isinstance(learner, NotedLearner) and learner.implementation_params == NotedLearner.Params(note=3)
    generic = build_learner(load_config(None, overrides=ACTDC).controller.learner, 2, 0, torch.float64, "cpu")
    assert generic.implementation_params == type(generic).Params()


# ------------------------------------------------------------------ the structure types of the field specs

@dataclasses.dataclass
class Entry:
    unknown_hint = " (a hint)"
    name: str = opt("", "a name", nonempty=True, required=True)
    gains: list = opt([], "numbers", item=float)
    tables: list = opt([], "tables", item=dict, nonempty=True)


@dataclasses.dataclass
class Holder:
    entries: list = opt([], "entries", item=Entry)


@pytest.mark.parametrize("data, message", [
    ({"entries": [{"gains": [1.0]}]}, "entries[0].name: required (a name)"),
    ({"entries": [{"name": ""}]}, "entries[0].name: expected a non-empty string"),
    ({"entries": [{"name": "a", "gains": [1.0, "x"]}]}, "entries[0].gains[1]: expected a number, got 'x'"),
    ({"entries": [{"name": "a", "tables": []}]}, "entries[0].tables: expected a non-empty list"),
    ({"entries": [{"name": "a", "tables": [{}, 3]}]}, "entries[0].tables[1]: expected a table, got 3"),
    ({"entries": [{"name": "a"}, 3]}, "entries[1]: expected a table, got int"),
    ({"entries": [{"name": "a", "nmae": 1}]},
     "unknown key 'entries[0].nmae' in entries[0]; allowed keys: name, gains, tables (a hint)"),
])
def test_declared_structure_is_checked_with_one_line_naming_the_key(data, message):
    with pytest.raises(ConfigError) as e:
        build_section(Holder, data)
    assert str(e.value) == message


def test_declared_structure_builds_typed_entries():
    h = build_section(Holder, {"entries": [{"name": "a", "gains": [1, 2]}]})
    assert h.entries == [Entry(name="a", gains=[1.0, 2.0])] and isinstance(h.entries[0].gains[0], float)


# ------------------------------------------------------------------ sweep files

def _sweep(tmp_path, body: str) -> Path:
    (tmp_path / "base.toml").write_text("")
    p = tmp_path / "s.toml"
    p.write_text('base = "base.toml"\n' + body)
    return p


KP = '[grid]\n"controller.kp" = [1.0, 2.0]\n'


@pytest.mark.parametrize("body, message", [
    ("[[cells]]\ncontroller.kp = 2\n", "unknown key 'cells[0].controller' in cells[0]; allowed keys: label, set, grid "
     "(put config overrides under 'set')"),
    ("cells = []\n", "cells: expected a non-empty list"),
    ("cells = [1]\n", "cells[0]: expected a table, got int"),
    ('[[cells]]\nlabel = ""\n', "cells[0].label: expected a non-empty string"),
    ("[[cells]]\nlabel = 3\n", "cells[0].label: expected a string, got 3"),
    ("[[cells]]\nset = 3\n", "cells[0].set: expected a table, got 3"),
    ('[[cells]]\ngrid = {"controller.kp" = []}\n', "cells[0].grid.controller.kp: expected a non-empty list of values"),
    ('[grid]\nf = {values = [1.0], kee = "a"}\n',
     "unknown key 'grid.f.kee' in grid.f; allowed keys: values, key, times, set"),
    ("[grid]\nf = {values = []}\n", "grid.f.values: expected a non-empty list"),
    ("[grid]\nf = {values = [1.0], key = 3}\n", "grid.f.key: expected a string, got 3"),
    ('[grid]\nf = {values = [1.0], key = "controller.kp", times = ["a"]}\n',
     "grid.f.times[0]: expected a number, got 'a'"),
    ("[grid]\nf = {values = [1.0], set = [3]}\n", "grid.f.set[0]: expected a table, got 3"),
    ("[grid]\nf = {values = [1.0, 2.0], set = [{}]}\n", "grid.f.set: expected one table of overrides per value (2)"),
    (KP + "[baseline]\nby = []\n", "baseline.match: required ({column = value, ...}: the result columns and values "
     "that name the baseline cell(s))"),
    (KP + '[baseline]\nmatch = {"controller.kp" = 1.0}\nbyy = 1\n',
     "unknown key 'baseline.byy' in baseline; allowed keys: match, by"),
    (KP + '[baseline]\nmatch = {"controller.kp" = 1.0}\nby = [1]\n', "baseline.by[0]: expected a string, got 1"),
    (KP + "[baseline]\nmatch = {}\n", "baseline.match: expected a non-empty table"),
])
def test_sweep_structure_errors_name_the_key(tmp_path, body, message):
    from acship.sweeps.sweep_spec import load_sweep
    with pytest.raises(ConfigError) as e:
        load_sweep(_sweep(tmp_path, body), progress=False)
    assert str(e.value).startswith(message), str(e.value)


def test_sweep_structure_is_declared_as_field_specs():
    from acship.sweeps.spec_file import AxisSpec, BaselineSpec, CellSpec, SweepFile
    for cls in (AxisSpec, BaselineSpec, CellSpec):
        assert all(f.metadata["doc"] for f in dataclasses.fields(cls))
    meta = {f.name: f.metadata for f in dataclasses.fields(SweepFile)}
    assert meta["cells"]["item"] is CellSpec
    assert dataclasses.fields(SweepFile)[[f.name for f in dataclasses.fields(SweepFile)].index("baseline")].type \
        in ("BaselineSpec", BaselineSpec)


def test_sweep_structure_still_expands(tmp_path):
    from acship.sweeps.sweep_spec import load_sweep
    s = load_sweep(_sweep(tmp_path, KP + 'm = {values = [1.0, 2.0], key = "controller.mbar", times = [1, 2, 3]}\n'
                          '[baseline]\nmatch = {"controller.kp" = 1.0}\n[[cells]]\nlabel = "a"\n[[cells]]\n'
                          'set = {"controller.kd" = [3.0, 3.0, 3.0]}\n'), progress=False)
    assert [c.label for c in s.cells] == ["a"] * 4 + ["cell1"] * 4
    assert s.cells[1].overrides == {"controller.kp": 1.0, "controller.mbar": [2.0, 4.0, 6.0]}
    assert s.baseline == {"match": {"controller.kp": 1.0}, "by": ["label", "m", "controller.kd"]}


def test_bad_sweep_structure_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    p = _sweep(tmp_path, KP + "[baseline]\nby = []\n")
    out = tmp_path / "out"
    code = main(["sweep", str(p), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and not out.exists()
    assert re.search(r"baseline\.match: required", err[0])


# ------------------------------------------------------------------ written once: a policy's checkpoint key

@pytest.mark.parametrize("kind, params, message", [
    ("policy", {"checkpiont": "x"}, "unknown key 'controller.params.checkpiont' for controller.kind 'policy'; "
     "allowed keys: checkpoint, algo, run_config"),
    ("policy", {}, "controller.params.checkpoint: controller.kind 'policy' needs the path of an SB3 checkpoint "
     "(.zip), e.g. params = {checkpoint = 'runs/rl/model_final.zip'}"),
    ("apg", {"checkpoint": ""}, "controller.params.checkpoint: controller.kind 'apg' needs the path of a policy "
     "file written by acship apg train, e.g. params = {checkpoint = 'runs/apg/policy.pt'}"),
])
def test_policy_checkpoint_params_keep_their_messages(kind, params, message):
    from acship.apg.policy import policy_settings as apg_settings
    from acship.rl.policy import policy_settings as rl_settings
    with pytest.raises(ConfigError) as e:
        {"policy": rl_settings, "apg": apg_settings}[kind](params)
    assert str(e.value).startswith(message)


@pytest.mark.parametrize("name", ["rl", "apg"])
def test_training_tables_split_alike(name):
    from acship.apg.options import split_apg_table
    from acship.rl.options import split_rl_table
    split = {"rl": split_rl_table, "apg": split_apg_table}[name]
    assert split({"seed": 1, name: {"a": 1}}) == ({"seed": 1}, {"a": 1})
    with pytest.raises(ConfigError, match=rf"^{name}: expected a table, got 3$"):
        split({name: 3})
