"""acship tune: search spaces, their bad input, the Optuna study (resume, budget) and the gradient
tuner's derivative against central finite differences."""

import json
import math
import sys

import pytest
import torch
from conftest import CONFIGS, ROOT

from acship.cli import main
from acship.config.load import config_to_dict
from acship.errors import ConfigError

CASE1 = str(CONFIGS / "case1_tdc.toml")
PID = str(ROOT / "examples" / "pid_controller.py")
SHORT = ["sim.duration=1.0", "metrics.t_after=0.2", "disturbance.stochastic_windows=[[0.0, 1.0]]",
         "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"]


def _space(tmp_path, body: str, head: str = "[tuning]\nseeds = [0, 1]\nships = 4\n"):
    p = tmp_path / "space.toml"
    p.write_text(head + body)
    return str(p)


KP = '[params."controller.kp"]\nlow = 0.5\nhigh = 8.0\nlog = true\n'


def _cfg(over=(), plugins=None):
    import acship

    return acship.load_config(CASE1, list(over), plugins=plugins)


def test_apply_values_broadcast_and_index(tmp_path):
    from acship.tuning import apply_values, load_space

    sp = load_space(_space(tmp_path, KP + '[params."controller.kd[2]"]\nlow = 1\nhigh = 4\n'), _cfg())
    d = apply_values(config_to_dict(_cfg()), sp, {"controller.kp": 3.0, "controller.kd[2]": 1.5})
    assert d["controller"]["kp"] == [3.0, 3.0, 3.0]       # a list key takes one value for every element
    assert d["controller"]["kd"] == [2.0, 2.0, 1.5]       # the preset's kd = 2 (D12), element 2 set
    assert sp.ships_per_seed() == [2, 2]


def test_params_of_a_plugin_controller(tmp_path):
    from acship.tuning import apply_values, load_space

    cfg = _cfg(['controller.kind="pid_ff"'], [PID])
    sp = load_space(_space(tmp_path, '[params."controller.params.kp[2]"]\nlow = 1\nhigh = 40\nlog = true\n'), cfg)
    d = apply_values(config_to_dict(cfg), sp, {"controller.params.kp[2]": 7.0})
    assert d["controller"]["params"]["kp"] == [40.0, 40.0, 7.0]   # the plugin's declared default, element 2 set


@pytest.mark.parametrize("body,message", [
    ('[params."controller.kp"]\nlow = 4.0\nhigh = 4.0\n', "empty or inverted range [4, 4]"),
    ('[params."controller.kp"]\nlow = 8.0\nhigh = 1.0\n', "empty or inverted range [8, 1]"),
    ('[params."controller.params.zeta"]\nlow = 1\nhigh = 2\n', "does not declare parameter 'zeta'"),
    ('[params."controller.kq"]\nlow = 1\nhigh = 2\n', "'controller.kq' is not a config key"),
    ('[params."controller.kp"]\nlow = 0\nhigh = 2\nlog = true\n', "a log scale needs low > 0"),
    ('[cost]\nrmse_pos = 1.0\n' + KP, "cost.rmse_pos: not a metric"),
])
def test_bad_space_one_line_exit_2_nothing_written(tmp_path, capsys, body, message):
    out = tmp_path / "out"
    code = main(["tune", CASE1, "--space", _space(tmp_path, body), "--budget", "2", "--out", str(out), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert "space.toml" in err and not out.exists()


def test_evaluation_seed_refused(tmp_path, capsys):
    space = _space(tmp_path, KP, head="[tuning]\nseeds = [0, 1000]\nships = 4\n")
    assert main(["tune", CASE1, "--space", space, "--budget", "2", "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "1000 is an evaluation seed" in capsys.readouterr().err


def test_budget_zero_and_missing_extra(tmp_path, capsys, monkeypatch):
    space = _space(tmp_path, KP)
    out = tmp_path / "o"
    assert main(["tune", CASE1, "--space", space, "--budget", "0", "--out", str(out), "-q"]) == 2
    assert "--budget: expected an integer >= 1, got 0" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "optuna", None)          # as if the extra were not installed
    assert main(["tune", CASE1, "--space", space, "--budget", "2", "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'acship[tune]'" in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_optuna_budget_resume_and_tuned_config(tmp_path):
    pytest.importorskip("optuna")   # the 'tune' extra: CI installs it (scripts/install.sh)
    import optuna

    space = _space(tmp_path, KP + '[params."controller.kd"]\nlow = 1\nhigh = 8\nlog = true\n')
    out = tmp_path / "o"
    sets = sum((["--set", s] for s in SHORT), [])
    assert main(["tune", CASE1, "--space", space, "--budget", "3", "--out", str(out), "-q", *sets]) == 0
    assert main(["tune", CASE1, "--space", space, "--budget", "5", "--out", str(out), "-q", *sets]) == 0
    study = optuna.load_study(study_name="acship-tune", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 5                       # resumed: 3 + 2, not 3 + 5
    s = json.loads((out / "tuning.json").read_text())
    assert s["trials"] == 5 and s["budget_ship_episodes"] == 5 * 4
    assert s["ship_episodes"] <= 20 and s["ship_episodes"] >= 2 * 5   # a pruned trial stops after one seed
    best = study.best_params
    assert s["best_params"] == best and s["best_value"] == study.best_value
    import acship

    tuned = acship.load_config(str(out / "tuned.toml"))
    assert tuned.controller.kp == [pytest.approx(best["controller.kp"])] * 3
    assert f"controller.kd={json.dumps(tuned.controller.kd)}" in s["overrides"]
    other = _space(tmp_path, KP)                        # another space: not a resume of this study
    assert main(["tune", CASE1, "--space", other, "--budget", "6", "--out", str(out), "-q", *sets]) == 2


def _assert_gradient_is_central_differences(sp, d, at: dict) -> None:
    """The backpropagated d cost / d theta of a 2-ship episode (seed 3) at the gains ``at`` equals central
    differences (step 1e-6, rel 1e-5) for every tuned parameter, each derivative large enough to check."""
    from acship.tuning.gradient import GainVector, episode_cost

    g = GainVector(sp, d, at)
    c, res = episode_cost(d, sp, g, seed=3, ships=2)
    c.backward()
    assert not res.diverged
    eps = 1e-6
    for name, theta in g.theta.items():
        vals = []
        for sgn in (1, -1):
            h = GainVector(sp, d, at)
            with torch.no_grad():
                h.theta[name] += sgn * eps
            vals.append(float(episode_cost(d, sp, h, seed=3, ships=2)[0].detach()))
        fd = (vals[0] - vals[1]) / (2 * eps)
        assert theta.grad.item() == pytest.approx(fd, rel=1e-5), name
        assert abs(fd) > 1e-4                                # a derivative that is there to check


def test_gradient_matches_central_differences(tmp_path):
    """d cost / d log kp and d log kd of a 1 s episode (2 ships, stochastic disturbance on, float64),
    backpropagated through plant, RK4, disturbance and TDC, against central differences."""
    from acship.tuning import load_space

    cfg = _cfg(SHORT)
    sp = load_space(_space(tmp_path, '[cost]\nrmse_pos_after = 1.0\neffort_all = 1e-3\ntv_all = 1e-2\n' + KP
                           + '[params."controller.kd[1]"]\nlow = 0.5\nhigh = 8.0\nlog = true\n'), cfg)
    _assert_gradient_is_central_differences(sp, config_to_dict(cfg), {"controller.kp": 2.5, "controller.kd[1]": 1.7})


def test_gradient_of_the_builtin_pid_matches_central_differences(tmp_path):
    """The built-in PID's gains (its ``gains`` list, GAIN_SLOTS) are tuned by backpropagation: d cost / d log Kp[0]
    and d cost / d log Kd[2] of a 1 s, 2-ship episode against central differences (float64)."""
    from acship.tuning import load_space

    cfg = _cfg([*SHORT, 'controller.kind="pid"'])
    body = ('[cost]\nrmse_pos_after = 1.0\neffort_all = 1e-3\ntv_all = 1e-2\n'
            '[params."controller.params.kp[0]"]\nlow = 1.0\nhigh = 500.0\nlog = true\n'
            '[params."controller.params.kd[2]"]\nlow = 0.5\nhigh = 300.0\nlog = true\n')
    sp = load_space(_space(tmp_path, body), cfg)
    _assert_gradient_is_central_differences(sp, config_to_dict(cfg),
                                            {"controller.params.kp[0]": 60.0, "controller.params.kd[2]": 7.0})


def test_gradient_cost_effort_equals_d31(tmp_path):
    """The cost tap's effort h sum ||U_k||^2 over k = 0..T-1 is D31's effort_all of the same run."""
    from acship.tuning import load_space
    from acship.tuning.gradient import GainVector, episode_cost

    cfg = _cfg(SHORT)
    sp = load_space(_space(tmp_path, '[cost]\neffort_all = 1.0\n' + KP), cfg)
    d = config_to_dict(cfg)
    c, res = episode_cost(d, sp, GainVector(sp, d), seed=5, ships=3)
    assert float(c.detach()) == pytest.approx(res.per_ship["effort_all"].mean(), rel=1e-12)


def test_gradient_refuses_what_it_cannot_tune(tmp_path, capsys):
    space = _space(tmp_path, '[cost]\nmax_abs_x_all = 1.0\n' + KP)
    assert main(["tune", CASE1, "--space", space, "--budget", "2", "--method", "gradient",
                 "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "--method gradient takes only" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="integer parameter"):
        from acship.tuning import load_space
        from acship.tuning.gradient import check_gradient_space

        check_gradient_space(load_space(_space(tmp_path, '[params."controller.kp"]\nlow = 1\nhigh = 8\nint = true\n'),
                                        _cfg()))


def test_gradient_cli_steps_downhill_and_writes_the_tuned_config(tmp_path):
    """Two Adam steps of 1% (lr 0.01 on log kp, log kd): the first lowers the cost of the 1 s episode
    (a smooth cost, a step along minus the gradient); the budget in ship-episodes is recorded."""
    space = _space(tmp_path, '[cost]\nrmse_pos_after = 1.0\neffort_all = 1e-3\n' + KP
                   + '[params."controller.kd"]\nlow = 0.5\nhigh = 8.0\nlog = true\n',
                   head="[tuning]\nseeds = [0]\nships = 2\n")
    out = tmp_path / "g"
    sets = sum((["--set", s] for s in SHORT), [])
    assert main(["tune", CASE1, "--space", space, "--budget", "2", "--method", "gradient", "--lr", "0.01",
                 "--out", str(out), "-q", *sets]) == 0
    s = json.loads((out / "tuning.json").read_text())
    h = s["history"]
    assert len(h) == 2 and s["ship_episodes"] == 4 and s["budget_ship_episodes"] == 4
    assert h[1]["cost"] < h[0]["cost"]
    assert h[1]["controller.kp"] == pytest.approx(2.0 * math.exp(0.01), rel=1e-3) or \
        h[1]["controller.kp"] == pytest.approx(2.0 * math.exp(-0.01), rel=1e-3)    # Adam's first step: lr
    import acship

    kd = s["best_params"]["controller.kd"]
    assert acship.load_config(str(out / "tuned.toml")).controller.kd == [pytest.approx(kd)] * 3


@pytest.mark.parametrize("space", sorted((ROOT / "research/leaderboard/spaces").glob("*.toml")), ids=lambda p: p.stem)
def test_every_committed_space_loads_against_its_controller(space):
    """Each search space of the leaderboard names only keys its controller declares, with ranges its
    controller accepts at both ends (a mistyped key or an inverted range fails here, not mid-tuning)."""
    import tomllib

    from acship import load_config
    from acship.tuning.space import apply_values, load_space

    kind = tomllib.loads(space.read_text())["controller"]
    cfg_file = {"tdc": "case1_tdc.toml", "pid_ff": "../../examples/pid.toml"}.get(kind, f"case1_{kind}.toml")
    plugins = ["examples/pid_controller.py"] if kind == "pid_ff" else None
    cfg = load_config(ROOT / "research/configs" / cfg_file, plugins=plugins)
    sp = load_space(space, cfg)
    assert sp.params, space
    for end in ("low", "high"):
        values = {p.name: getattr(p, end) for p in sp.params}
        d = apply_values(config_to_dict(cfg), sp, values)
        load_config(d, plugins=plugins)      # the controller accepts every end of every range
