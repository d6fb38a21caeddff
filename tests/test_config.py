"""Typed config: presets reproduce D9-D12, documented error messages, --set parsing,
and the round trip config_to_toml -> load_config."""

import dataclasses
import math
from pathlib import Path

import pytest

from acship.config import (
    ConfigError,
    RunConfig,
    apply_overrides,
    config_to_toml,
    describe_schema,
    load_config,
    parse_value,
)

CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"


# --------------------------------------------------------------------------
# Presets (D9-D12)
# --------------------------------------------------------------------------

def test_case1_preset():
    cfg = load_config(CONFIGS / "case1_tdc.toml")
    assert cfg.steps == 1500 and cfg.sim.dt == 0.02                        # D10: 30 s
    assert cfg.plant.inertia == "paper" and cfg.plant.damping == "paper"     # D1, D3
    d = cfg.disturbance
    assert d.frame == "paper-eq1" and d.deterministic_windows == []          # D5, D9
    assert d.stochastic_windows == [[6.0, 12.0], [18.0, 26.0]]
    assert d.stochastic_delta == [[0.3] * 3, [0.6] * 3]
    assert cfg.path.kind == "circle"                                          # D10
    c = cfg.controller
    assert (c.mbar, c.kp, c.kd) == ([1.0] * 3, [2.0] * 3, [2.0] * 3)          # D12
    assert c.velocity == "difference" and c.tde_recursion == "own"           # D13, D16


def test_case2_preset():
    cfg = load_config(CONFIGS / "case2_tdc.toml")
    d = cfg.disturbance
    assert d.deterministic_windows == [[3.0, 6.0], [9.0, 12.0], [15.0, 18.0], [21.0, 24.0]]   # D9
    assert d.stochastic_windows == [[0.0, 30.0]] and d.stochastic_delta == [[0.3] * 3]
    assert cfg.path.kind == "sine" and cfg.steps == 1500
    assert cfg.controller.mbar == [0.5, 0.4, 0.6] and cfg.controller.kp == [2.0] * 3           # D12


def test_defaults_without_a_file():
    cfg = load_config(None)
    assert cfg == RunConfig()
    assert cfg.initial.offset == [0.0] * 3 and cfg.initial.nu0 == [0.0] * 3                    # D11
    assert cfg.sim.substeps == 1 and cfg.dtype == "float64"                                   # D6


# --------------------------------------------------------------------------
# Errors name the key or field and what is allowed
# --------------------------------------------------------------------------

@pytest.mark.parametrize("override, message", [
    # unknown keys: the key and the keys allowed there
    ("foo=1", "unknown key 'foo' in top level; allowed keys: name, seed, batch, device, dtype, threads, engine, "
              "sim, plant, disturbance, path, initial, controller, sensors, estimator, record, log, metrics"),
    ("sim.dtt=1", "unknown key 'sim.dtt' in sim; allowed keys: dt, duration, substeps, position_bound, "
                  "velocity_bound"),
    ("plant.damping_coefficients={d12 = [1, 2, 3]}",
     "unknown key 'plant.damping_coefficients.d12'; allowed keys: d11, d22, d23, d32, d33"),
    # out of range / not allowed: the field and the allowed range or values
    ("sim.dt=-1", "sim.dt: -1.0 is out of range; allowed (0.0, inf]"),
    ("batch=0", "batch: 0 is out of range; allowed [1, inf]"),
    ("controller.learner.zeta=1.5", "controller.learner.zeta: 1.5 is out of range; allowed (0.0, 1.0]"),
    ("controller.mbar=[1, 0, 1]", "controller.mbar[1]: 0 is out of range; allowed (0.0, inf]"),
    ("disturbance.frame='sideways'", "disturbance.frame: 'sideways' is not allowed; allowed values: "
                                     "'paper-eq1', 'inertial-force', 'body-force'"),
    ("dtype=float16", "dtype: 'float16' is not allowed; allowed values: 'float64', 'float32'"),
    ("sim.dt=nan", "sim.dt: must be a finite number, got nan"),
    # wrong type
    ("sim.substeps=1.5", "sim.substeps: expected an integer, got 1.5"),
    ("sim.dt=fast", "sim.dt: expected a number, got 'fast'"),
    ("record.trajectories=1", "record.trajectories: expected true or false, got 1"),
    ("controller.kp=['a', 1, 1]", "controller.kp[0]: expected a number, got 'a'"),
    ("initial.offset=[1, 2, 'x']", "initial.offset[2]: expected a number, got 'x'"),
    ("controller.kp=[1, 2]", "controller.kp: expected 3 values, got 2"),
    ("sim=3", "sim: expected a table, got int"),
    ("path.kind=1", "path.kind: expected a string, got 1"),
    # cross-field checks
    ("disturbance.stochastic_windows=[[1, 2]]",
     "disturbance.stochastic_delta: needs one [Du, Dv, Dr] per stochastic window (1), got 0"),
    ("plant.inertia_matrix=[[1, 0, 0], [0, 2, 1], [0, 0, 3]]",
     "plant.inertia_matrix: must be symmetric (D2 assumes a symmetric M)"),
    ("plant.inertia_matrix=[[1, 0, 0], [0, 2, 'x'], [0, 0, 3]]", "plant.inertia_matrix: expected a 3x3 list"),
    ("sim.duration=0.001", "sim.duration: must be at least one control step (sim.dt)"),
])
def test_error_messages(override, message):
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    assert str(info.value).startswith(message), str(info.value)
    assert "\n" not in str(info.value)


def test_window_order_error():
    with pytest.raises(ConfigError, match=r"disturbance.stochastic_windows\[0\]: expected \[t0, t1\] "
                                          r"with t0 < t1, got \[2, 1\]"):
        load_config(None, ["disturbance.stochastic_windows=[[2, 1]]", "disturbance.stochastic_delta=[[1, 1, 1]]"])


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sim\ndt = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[controller]\nkp = [1.0, 1.0, 1.0]\ngain = 2\n")
    with pytest.raises(ConfigError, match=r"unknown key 'controller.gain' in controller; allowed keys: kind, "
                                          r"mbar, kp, kd, velocity, tde_recursion, learner"):
        load_config(unknown)


# --------------------------------------------------------------------------
# --set parsing
# --------------------------------------------------------------------------

def test_parse_value():
    assert parse_value("3") == 3 and parse_value("2.5") == 2.5 and parse_value("true") is True
    assert parse_value("[1, 2]") == [1, 2] and parse_value('"s"') == "s"
    assert parse_value("line") == "line"                     # a bare word is a string
    assert parse_value("{radius = 3.0}") == {"radius": 3.0}
    assert parse_value("1e-3") == 0.001


def test_overrides_apply_and_validate():
    cfg = load_config(CONFIGS / "case1_tdc.toml", ["controller.kp=3", "sim.duration=1.5",
                                                   "controller.learner.zeta=0.9", "path.kind=line",
                                                   "record.trajectories=false"], batch=4, seed=7)
    assert cfg.controller.kp == [3, 3, 3]                    # a scalar is broadcast to the 3 axes
    assert cfg.steps == 75 and cfg.controller.learner.zeta == 0.9
    assert cfg.path.kind == "line" and cfg.record.trajectories is False
    assert cfg.batch == 4 and cfg.seed == 7
    assert cfg.controller.kd == [2.0] * 3                    # untouched keys keep the file's values
    # None top-level values leave the file's
    assert load_config(CONFIGS / "case1_tdc.toml", batch=None, seed=None).batch == 1


def test_override_errors():
    with pytest.raises(ConfigError, match=r"--set 'sim.dt': expected KEY=VALUE, e.g. controller.kp=3"):
        apply_overrides({}, ["sim.dt"])
    with pytest.raises(ConfigError, match=r"--set sim.dt: 'sim' is not a table"):
        apply_overrides({}, ["sim=3", "sim.dt=1"])
    raw = apply_overrides({"sim": {"dt": 0.02}}, ["sim.duration=2", "a.b.c=x"])
    assert raw == {"sim": {"dt": 0.02, "duration": 2}, "a": {"b": {"c": "x"}}}


def test_base_extension(tmp_path):
    child = tmp_path / "child.toml"
    child.write_text(f'base = "{(CONFIGS / "case2_tdc.toml").as_posix()}"\nname = "child"\n'
                     "[controller]\nkp = [3.0, 3.0, 3.0]\n")
    cfg = load_config(child)
    assert cfg.name == "child" and cfg.controller.kp == [3.0] * 3
    assert cfg.controller.mbar == [0.5, 0.4, 0.6] and cfg.path.kind == "sine"   # from the base


# --------------------------------------------------------------------------
# Round trip
# --------------------------------------------------------------------------

@pytest.mark.parametrize("preset", ["case1_tdc", "case2_tdc", None])
def test_round_trip(tmp_path, preset):
    path = CONFIGS / f"{preset}.toml" if preset else None
    cfg = load_config(path, ["controller.kd=[1.5, 2.5, 3.5]", "path.params={omega = 0.3}",
                             "plant.damping_coefficients={d11 = [1.0, 2.0, 3.0]}",
                             "plant.inertia_matrix=[[30.0, 0, 0], [0, 40.0, 0.5], [0, 0.5, 3.0]]",
                             "disturbance.delta_scale=0.5"], seed=11)
    text = config_to_toml(cfg, {"acship_version": "0.1.0", "seed": 11})
    f = tmp_path / "config.toml"
    f.write_text(text)
    back = load_config(f)                       # the [meta] table is information, not config
    assert back == cfg
    assert config_to_toml(back, {"acship_version": "0.1.0", "seed": 11}) == text


# --------------------------------------------------------------------------
# Schema description (the README table)
# --------------------------------------------------------------------------

def _leaves(cls, prefix=""):
    out = []
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        sub = f.default_factory() if f.default is dataclasses.MISSING else f.default
        out.extend(_leaves(type(sub), key) if dataclasses.is_dataclass(sub) else [key])
    return out


def test_describe_schema_covers_every_key():
    rows = describe_schema()
    keys = [r[0] for r in rows]
    assert keys == _leaves(RunConfig) and len(set(keys)) == len(keys)
    assert all(r[3] for r in rows)                     # every key documented
    row = dict((r[0], r) for r in rows)
    assert row["sim.dt"][1:3] == ("0.02", "D6")
    assert row["controller.tde_recursion"][2] == "D16" and "`applied`" in row["controller.tde_recursion"][3]
    assert row["disturbance.frame"][1] == "'paper-eq1'"
    assert math.isclose(float(row["sim.duration"][1]), 30.0)


def test_docs_config_table_is_complete():
    """docs/CONFIG.md holds the generated table between its schema:begin / schema:end markers;
    when a key, default or doc changes, replace it with the output of
    python -c "from acship.config import schema_markdown; print(schema_markdown(), end='')"."""
    from acship.config import schema_markdown

    doc = (Path(__file__).resolve().parent.parent / "docs" / "CONFIG.md").read_text()
    missing = [row for row in schema_markdown().splitlines() if row not in doc]
    assert not missing, "docs/CONFIG.md is out of date; first missing row: " + missing[0]
    assert "| `sim.dt` | `0.02` | D6 | Control sample time h in s. Range (0.0, inf]. |" in doc
