"""Bad actuator, sea and vessel settings: one line naming the key and what is allowed, exit status 2, no
traceback, nothing written (the --out folder does not exist afterwards); an allocation that cannot meet a
demand is saturation, not an error."""

from __future__ import annotations

import pytest

from acship.cli import main
from acship.config import ConfigError, load_config, preset_path

CASE1 = str(preset_path("case1_tdc"))

BAD = [
    ("unknown actuator", ['actuators.kind="thrusters"'], r"^actuators\.kind: 'thrusters' is not allowed; allowed "
     r"values: 'cybership2', 'ideal', 'limits'"),
    ("unknown sea", ['sea.kind="storm"'], r"^sea\.kind: 'storm' is not allowed; allowed values: .*'current'"),
    ("unknown vessel", ['vessel.kind="titanic"'], r"^vessel\.kind: 'titanic' is not allowed; allowed values: "
     r".*'cybership2'"),
    ("negative limit", ['actuators.kind="limits"', "actuators.params={max=[-1.0, 1.0, 1.0]}"],
     r"^actuators\.params\.max\[0\]: -1\.0 is out of range; allowed \(0\.0, inf\]"),
    ("negative rate", ['actuators.kind="limits"', "actuators.params={rate_max=[1.0, -2.0, 1.0]}"],
     r"^actuators\.params\.rate_max\[1\]: -2\.0 is out of range"),
    ("negative shaft speed", ['actuators.kind="cybership2"', "actuators.params={n_max=-3.0}"],
     r"^actuators\.params\.n_max: -3\.0 is out of range"),
    ("unknown actuator key", ['actuators.kind="limits"', "actuators.params={maxx=[1.0, 1.0, 1.0]}"],
     r"^unknown key 'actuators\.params\.maxx' for actuator 'limits'; allowed keys: max, rate_max, time_constant"),
    ("params on ideal", ["actuators.params={max=[1.0, 1.0, 1.0]}"],
     r"^unknown key 'actuators\.params\.max' for actuator 'ideal', which takes no parameters"),
    ("Hs < 0", ['sea.kind="waves"', "sea.params={Hs=-0.5}"], r"^sea\.params\.Hs: -0\.5 is out of range; "
     r"allowed \[0\.0, inf\]"),
    ("Tp = 0", ['sea.kind="waves"', "sea.params={Hs=0.04, Tp=0.0}"], r"^sea\.params\.Tp: 0\.0 is out of range; "
     r"allowed \(0\.0, inf\]"),
    ("Hs < 0 in a composite", ['sea.kind="composite"', 'sea.params={parts=[{kind="waves", params={Hs=-1.0}}]}'],
     r"^sea\.params\.parts\[0\]\.params\.Hs: -1\.0 is out of range"),
    ("negative current", ['sea.kind="current"', "sea.params={speed=-0.1}"], r"^sea\.params\.speed: -0\.1 is out"),
    ("params on the paper sea", ["sea.params={speed=1.0}"],
     r"^unknown key 'sea\.params\.speed' for sea model 'paper', which takes its settings from \[disturbance\]"),
    ("underactuated vessel", ['vessel.kind="otter"'], r"^vessel\.kind: 'otter' is underactuated \(force only in "
     r"surge, yaw.*controller 'tdc' needs a fully actuated vessel; allowed vessel\.kind for it: 'cybership2', "
     r"'supply'"),
    ("CyberShip II's actuators on another vessel", ['vessel.kind="supply"', 'actuators.kind="cybership2"'],
     r"^actuators\.kind: 'cybership2' is CyberShip II's actuator model; allowed for vessel\.kind = 'supply': "
     r"'ideal', 'limits', 'vessel'"),
    ("vessel params in the engine", ["vessel.params={inertia=\"paper\"}"],
     r"^unknown key 'vessel\.params\.inertia' for vessel 'cybership2' in the engine"),
    ("fused with the qp allocation", ['actuators.kind="cybership2"', 'actuators.params={allocation="qp"}',
                                      'engine="fused"'],
     r"^engine: 'fused' is not possible here \(actuators\.params\.allocation = 'qp' .* runs on the eager engine"),
    ("fused with a sea", ['sea.kind="current"', 'engine="fused"'],
     r"^engine: 'fused' is not possible here \(sea\.kind = 'current' runs on the eager engine"),
]


@pytest.mark.parametrize("what,sets,pattern", BAD, ids=[b[0] for b in BAD])
def test_cli_refuses_with_one_line_exit_2_nothing_written(what, sets, pattern, tmp_path, capsys):
    import re

    out = tmp_path / "out"
    argv = ["simulate", CASE1, "--out", str(out), "--no-progress", "--set", "sim.duration=0.1"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    msg = err[0].split("error: ", 1)[1]
    assert re.match(pattern, msg), msg
    assert not out.exists()


@pytest.mark.parametrize("what,sets,pattern", BAD[:6], ids=[b[0] for b in BAD[:6]])
def test_api_refuses_with_the_same_line(what, sets, pattern):
    with pytest.raises(ConfigError, match=pattern):
        load_config(CASE1, sets)


def test_scenario_refuses_an_unknown_name_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "sc"
    assert main(["reproduce", "--scenario", "case3_cs2act", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["acship reproduce: error: --scenario: 'case3_cs2act' is not a scenario; allowed: case1_cs2act, "
                   "case2_cs2act, seastate_cs2act"]
    assert not out.exists()


def test_a_demand_the_actuators_cannot_meet_is_saturation_not_an_error():
    from acship.engine.runner import simulate

    cfg = load_config(CASE1, ["sim.duration=0.2", 'actuators.kind="cybership2"', 'engine="eager"'])
    res = simulate(cfg)
    assert res.per_ship["saturation_all"][0] == 1.0 and not res.diverged
