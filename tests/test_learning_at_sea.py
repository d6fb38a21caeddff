"""The learning-at-sea study scaffold (research/learning_at_sea/): its statistics by hand, the "beats" rule,
what each learner trains under, the scenarios, and the quick mode end to end (it reaches no verdict)."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
HERE = ROOT / "research" / "learning_at_sea"


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod          # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


study = _load("learning_at_sea_study", HERE / "study.py")


def test_paired_interval_by_hand_and_against_scipy():
    """d = [1, 2, 3, 4]: mean 2.5, s = sqrt(5/3), se = s / 2, t_0.975(3) = 3.182446305 (tables)."""
    from scipy import stats

    a, b = np.array([2.0, 4.0, 6.0, 8.0]), np.array([1.0, 2.0, 3.0, 4.0])
    p = study.paired(a, b)
    se = math.sqrt(5 / 3) / 2
    assert p["n"] == 4 and p["mean"] == pytest.approx(2.5, abs=1e-15)
    assert p["lo"] == pytest.approx(2.5 - 3.182446305 * se, abs=1e-8)
    assert p["hi"] == pytest.approx(2.5 + 3.182446305 * se, abs=1e-8)
    ci = stats.ttest_rel(a, b).confidence_interval(0.95)
    assert (p["lo"], p["hi"]) == pytest.approx((ci.low, ci.high), abs=1e-12)
    # a diverged ship (NaN) drops out of the pair
    assert study.paired(np.array([2.0, np.nan, 6.0, 8.0]), b)["n"] == 3


def _vals(pos, eff, tv, cost=0.0):
    n = len(pos)
    return {"rmse_pos_after": np.asarray(pos, float), "effort_all": np.asarray(eff, float),
            "tv_all": np.asarray(tv, float), "cost": np.full(n, cost)}


def test_beats_rule():
    """Resolved lower position RMSE on every scenario, effort and TV not resolved higher."""
    mode = study.load_mode("full")
    mode.scenarios = ["s1", "s2"]
    ref = _vals([1.0, 1.1, 0.9, 1.0], [10, 11, 9, 10], [5, 5, 5, 5])
    base = {s: {"best": ref, "worse": _vals([2, 2, 2, 2], [1, 1, 1, 1], [1, 1, 1, 1], cost=9.0)} for s in ("s1", "s2")}
    better = _vals([0.5, 0.62, 0.41, 0.5], [10.1, 10.9, 9.1, 9.9], [5.1, 4.9, 5.0, 5.0])
    worse_effort = _vals([0.5, 0.62, 0.41, 0.5], [12, 13, 11, 12.2], [5, 5, 5, 5])
    worse_tv = _vals([0.5, 0.62, 0.41, 0.5], [10, 11, 9, 10], [6, 6.1, 6.2, 6])
    unresolved = _vals([0.5, 1.6, 0.3, 1.4], [10, 11, 9, 10], [5, 5, 5, 5])
    learned = {"s1": {"a": better, "b": better, "c": worse_effort, "d": worse_tv, "e": better},
               "s2": {"a": better, "b": unresolved, "c": better, "d": better}}
    assert study.best_classical(base["s1"]) == "best"
    assert study.verdict(mode, base, learned) == {"a": True, "b": False, "c": False, "d": False}
    # a run resolved behind in position on one scenario is False even where it was not evaluated on the others
    learned["s1"]["f"] = _vals([1.5, 1.6, 1.4, 1.5], [10, 11, 9, 10], [5, 5, 5, 5])
    assert study.verdict(mode, base, learned)["f"] is False and "e" not in study.verdict(mode, base, learned)


def test_quick_mode_refuses_a_verdict():
    mode = study.load_mode("quick")
    assert not mode.verdict
    with pytest.raises(RuntimeError, match="no verdict"):
        study.verdict(mode, {}, {})
    text = study.tables(mode, {}, {}, {})
    assert "no verdict is drawn" in text


def test_what_each_learner_trains_under():
    """The true ship's shift is never trained on; PPO/SAC train on the true state (their env refuses sensors), APG
    on ideal actuators in the paper's sea (its rollout models neither); AC-TDC in the whole world; randomisation
    comes last.  Checked on the resolved training configs."""
    from acship.config import load_config

    def trained(name, learner, dr=False):
        sc = study.scenario(name)
        return load_config(sc.base, study.training_set(sc, learner, dr))

    for learner in ("actdc", "ppo-residual", "sac-direct", "apg-residual"):
        assert trained("shifted-model", learner).randomise.kind == "none"
        r = trained("shifted-model", learner, dr=True).randomise
        assert r.kind == "uniform" and r.params == {}       # the default ranges, not the scenario's shift
    assert trained("sensors-ekf", "actdc").sensors.enabled and trained("sensors-ekf", "apg-direct").sensors.enabled
    ppo = trained("sensors-ekf", "ppo-direct")
    assert not ppo.sensors.enabled and ppo.estimator.kind == "none"
    assert trained("sea-state", "actdc").sea.kind == "composite" == trained("sea-state", "sac-residual").sea.kind
    assert trained("sea-state", "sac-residual").actuators.kind == "cybership2"
    apg = trained("sea-state", "apg-residual")
    assert apg.sea.kind == "paper" and apg.actuators.kind == "ideal" and apg.path.kind == "line"


@pytest.mark.parametrize("name", ["cs2-actuators", "sea-state", "sensors-ekf", "shifted-model"])
def test_scenarios_load(name):
    from acship.config import load_config

    sc = study.scenario(name)
    cfg = load_config(sc.base, sc.set)
    assert sc.name == name and cfg.name
    world = {"cs2-actuators": ("cybership2", "paper"), "sea-state": ("cybership2", "composite")}
    assert (cfg.actuators.kind, cfg.sea.kind) == world.get(name, ("ideal", "paper"))
    if name == "shifted-model":
        import torch

        from acship.engine.build import build_parts

        plant = build_parts(cfg).plant
        plant.reset(1, 0)
        M = plant.params.M[0]      # the paper preset: m = 23.8, m x_g = 1.0115, I_z = 1.76, M_A = diag(2, 10, 1)
        hand = torch.tensor([[23.8 * 1.2 + 1.4, 0, 0], [0, 23.8 * 1.2 + 7.0, 1.0115 * 1.2],
                             [0, 1.0115 * 1.2, 1.76 * 1.2 + 0.7]], dtype=torch.float64)
        torch.testing.assert_close(M, hand, rtol=1e-14, atol=1e-13)


@pytest.mark.slow
def test_quick_run_trains_every_learner_and_reaches_no_verdict(tmp_path, capsys):
    script = _load("learning_at_sea_script", ROOT / "scripts" / "learning_at_sea.py")
    assert script.main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "no verdict" in out and "beats" not in out and "True" not in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "verdict" not in summary
    mode = study.load_mode("quick")
    want = {f"{s}/{study.run_name(lr, dr, seed)}" for s in mode.train_scenarios for lr in mode.learners
            for dr in (False, True) for seed in mode.seeds}
    assert set(summary["trained"]) == want and len(want) == 14
    for run in want:
        s, name = run.split("/")
        (folder,) = (tmp_path / "eval" / s).glob(f"{name}-*")          # <run>-<training world's key>
        vals = json.loads((folder / "values.json").read_text())["values"]
        assert len(vals["rmse_pos_after"]) == mode.ships and all(map(math.isfinite, vals["rmse_pos_after"]))
    assert len(summary["training_runs"]) == 14                             # every world of the plan is its own
    import tomllib

    for name in ("ppo-residual-dr-s0", "apg-direct-nodr-s0", "actdc-dr-s0"):   # evaluated on the scenario's ship
        (folder,) = (tmp_path / "eval" / "shifted-model").glob(f"{name}-*")
        cfg = tomllib.loads((folder / "config.toml").read_text())
        assert cfg["randomise"]["params"]["mass"] == [1.2, 1.2] and cfg["batch"] == mode.ships
        assert cfg["controller"]["kind"] == {"ppo": "policy", "apg": "apg", "actdc": "actdc"}[name.split("-")[0]]
    text = (tmp_path / "tables.md").read_text()
    assert "no verdict is drawn" in text
    for s in mode.scenarios:
        assert f"## {s}" in text


def test_a_partial_full_run_reaches_no_verdict(tmp_path, monkeypatch):
    """--full restricted (here: no learner trained, the baseline stubbed) writes tables and no verdict."""
    monkeypatch.setattr(study, "baseline", lambda mode, out, log: {s: {"tdc": _vals([1, 2], [1, 1], [1, 1])}
                                                                    for s in mode.scenarios})
    summary = study.run("full", tmp_path, log=lambda s: None, baseline_only=True)
    assert summary["partial"] and "verdict" not in summary
    assert "no verdict is drawn" in (tmp_path / "tables.md").read_text()
    with pytest.raises(SystemExit, match="--seeds: 7 is not a seed"):
        study.run("full", tmp_path, log=lambda s: None, seeds=[7])


def test_scenarios_that_train_alike_share_one_training_run(tmp_path):
    """The training world is the resolved config the trainer reads (less name and description): PPO/SAC train on
    nominal case 1 for sensors-ekf (sensors and EKF removed) and shifted-model (shift removed) alike, APG on nominal
    case 1 for cs2-actuators (ideal actuators) and shifted-model; AC-TDC models all four worlds, so four keys."""
    mode = study.load_mode("full")
    mode.seeds, mode.dr = [0], [False]
    mode.learners = ["actdc", "ppo-residual", "sac-direct", "apg-residual"]
    keys = {(r["learner"], r["scenario"]): r["key"] for r in study.plan(mode, tmp_path)}
    for learner in ("ppo-residual", "sac-direct"):
        assert keys[learner, "sensors-ekf"] == keys[learner, "shifted-model"]
        assert len({keys[learner, s] for s in mode.train_scenarios}) == 3
    assert keys["apg-residual", "cs2-actuators"] == keys["apg-residual", "shifted-model"]
    assert len({keys["apg-residual", s] for s in mode.train_scenarios}) == 3
    assert len({keys["actdc", s] for s in mode.train_scenarios}) == 4
    assert keys["ppo-residual", "shifted-model"] != keys["sac-direct", "shifted-model"]
    # the key changes with what the trainer is given: the seed, the randomisation, the budget
    sc = study.scenario("shifted-model")
    def key(dr=False, seed=0):
        return study.training_key(study.training_world(mode, "ppo-residual", sc, dr, seed, tmp_path))

    assert key() == keys["ppo-residual", "shifted-model"]
    assert len({key(), key(seed=1), key(dr=True)}) == 3
    mode.rl_steps = {**mode.rl_steps, "ppo": 5}
    assert key() != keys["ppo-residual", "shifted-model"]


def test_a_shared_training_run_trains_once_and_is_evaluated_on_each_of_its_scenarios(tmp_path, monkeypatch):
    """run(): two scenarios mapping to one training world call the trainer once; the run is evaluated on both."""
    calls, evals = [], []
    monkeypatch.setattr(study, "baseline", lambda mode, out, log: {s: {"tdc": _vals([1, 2], [1, 1], [1, 1])}
                                                                    for s in mode.scenarios})

    def fake_train(mode, learner, sc, dr, seed, folder, log):
        calls.append((learner, sc.name, folder.name))
        return {"wall_s": 1.0, "cpu_s": 1.0, "ship_steps": 10, "policy": "p", "trained_on": sc.name}

    def fake_eval(mode, learner, sc, info, folder, log):
        evals.append((learner, sc.name, info["trained_on"], folder.name))
        return _vals([0.5, 0.6], [1, 1], [1, 1])

    monkeypatch.setattr(study, "train", fake_train)
    monkeypatch.setattr(study, "evaluate_learner", fake_eval)
    summary = study.run("full", tmp_path, log=lambda s: None, learners=["ppo-residual"], seeds=[0],
                        train_scenarios=["sensors-ekf", "shifted-model"])
    nodr = [c for c in calls if "-nodr-" in c[2]]
    assert len(nodr) == 1 and nodr[0][1] == "sensors-ekf"       # trained once, by the first scenario
    got = {(sc, trained_on) for learner, sc, trained_on, f in evals if "-nodr-" in f}
    assert got == {("sensors-ekf", "sensors-ekf"), ("shifted-model", "sensors-ekf")}
    assert len(calls) == 2 and len(summary["training_runs"]) == 2 and len(summary["trained"]) == 4
    assert summary["partial"] and "verdict" not in summary


def test_the_core_plan_trains_once_evaluates_everywhere_and_words_its_verdict(tmp_path, monkeypatch):
    """The core plan: one training world per learner and seed (nominal case 1), each run evaluated on all four
    scenarios; its verdict (every planned run exists) is worded as the core plan's."""
    mode = study.load_mode("core")
    assert mode.transfer and mode.dr == [False] and mode.verdict and mode.train_scenarios == ["shifted-model"]
    assert mode.rl_steps["ppo"] == 10_000_000 and mode.seeds == [0, 1, 2] and mode.ships >= 32
    monkeypatch.setattr(study, "baseline", lambda mode, out, log, only=None: {
        s: {"tdc": _vals([1, 1.1, 0.9], [1, 1, 1], [1, 1, 1])} for s in (only or mode.scenarios)})
    trained = []
    monkeypatch.setattr(study, "train", lambda mode, learner, sc, dr, seed, folder, log: trained.append(folder.name)
                        or {"wall_s": 1.0, "cpu_s": 1.0, "ship_steps": 10, "policy": "p", "trained_on": sc.name})

    def fake_eval(mode, learner, sc, info, folder, log):     # ppo wins everywhere; sac loses on sea-state
        if learner == "ppo-residual":
            return _vals([0.5, 0.6, 0.4], [1, 1, 1], [1, 1, 1])
        if learner == "sac-residual" and sc.name == "sea-state":
            return _vals([2.0, 2.1, 1.9], [1, 1, 1], [1, 1, 1])
        return _vals([1, 1.1, 0.9], [1, 1, 1], [1, 1, 1])

    monkeypatch.setattr(study, "evaluate_learner", fake_eval)
    summary = study.run("core", tmp_path, log=lambda s: None)
    assert len(trained) == len(mode.learners) * 3 == len(summary["training_runs"])
    assert summary["verdict"] == {f"{lr}-nodr-s{s}": lr == "ppo-residual" for lr in mode.learners for s in (0, 1, 2)}
    text = summary["verdict_text"]
    assert text.startswith("among the learners run in the core plan")
    assert "ppo-residual-nodr-s0, ppo-residual-nodr-s1, ppo-residual-nodr-s2 beat the best" in text
    assert "sac-residual is resolved behind in position on sea-state (3 of 3 runs), so it cannot beat" in text
    # decide_early: a run behind on sea-state is not evaluated on the scenario after it
    assert mode.decide_early and mode.scenarios.index("sea-state") < mode.scenarios.index("sensors-ekf")
    assert summary["not_evaluated"] == [f"sensors-ekf/sac-residual-nodr-s{s}" for s in (0, 1, 2)]
    assert not any(name.startswith("sac-") for name in study.read_per_ship(tmp_path / "per_ship.csv")[1]
                   ["sensors-ekf"])
    # a restricted core run is partial: no verdict
    assert "verdict" not in study.run("core", tmp_path, log=lambda s: None, seeds=[0])
    # --evaluate-all: every scenario evaluated, the same verdict
    whole = study.run("core", tmp_path, log=lambda s: None, evaluate_all=True)
    assert whole["not_evaluated"] == [] and whole["verdict"] == summary["verdict"]


@pytest.mark.slow
def test_the_core_plan_end_to_end_at_toy_budgets(tmp_path, monkeypatch):
    """The core plan's paths at the quick mode's toy budgets: each learner trained once on nominal case 1 and its
    policy evaluated in every scenario's whole world (actuators, sea, sensors and EKF, the shifted ship)."""
    import tomllib

    quick, core = study.load_mode("quick"), study.load_mode("core")
    toy = study.Mode(**{**vars(quick), "name": "core", "learners": core.learners, "seeds": [0], "dr": [False],
                        "train_scenarios": core.train_scenarios, "transfer": True, "verdict": True, "plan": "core",
                        "rl_set": quick.rl_set})
    monkeypatch.setattr(study, "load_mode", lambda name, path=None: study.Mode(**vars(toy)))
    summary = study.run("core", tmp_path, log=lambda s: None)
    assert len(summary["training_runs"]) == len(core.learners)
    assert summary["verdict_text"].startswith("among the learners run in the core plan")
    for s in toy.scenarios:
        for learner in core.learners:
            (folder,) = (tmp_path / "eval" / s).glob(f"{learner}-nodr-s0-*")
            cfg = tomllib.loads((folder / "config.toml").read_text())
            world = tomllib.loads((tmp_path / "eval" / s / "tdc-paper" / "config.toml").read_text())
            for table in ("actuators", "sea", "sensors", "estimator", "randomise", "path"):
                assert cfg[table] == world[table], (s, learner, table)   # the scenario's whole world
            vals = json.loads((folder / "values.json").read_text())["values"]
            assert len(vals["rmse_pos_after"]) == toy.ships


def test_bad_plan_or_seed_is_one_line_and_exit_2(tmp_path, capsys):
    script = _load("learning_at_sea_script", ROOT / "scripts" / "learning_at_sea.py")
    assert script.main(["--plan", "nope", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("learning_at_sea: --plan: 'nope' is not a mode") and "core" in err and "\n" not in err
    assert script.main(["--plan", "core", "--seeds", "7", "--out", str(tmp_path / "b")]) == 2
    assert "--seeds: 7 is not a seed of mode 'core'" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_an_evaluation_is_reused_only_for_the_same_config(tmp_path, monkeypatch):
    """The evaluation cache is keyed by the resolved config: the same config reuses values.json; another (an
    entry whose gains or kind changed) is evaluated again; a plugin file in another checkout is the same."""
    import acship
    import acship.engine.runner as runner
    import acship.leaderboard.board as board

    calls = []
    monkeypatch.setattr(runner, "simulate", lambda cfg, controller=None, episode=0: calls.append(cfg) or cfg)
    monkeypatch.setattr(board, "per_ship", lambda res: {"cost": np.full(res.batch, res.controller.kp[0])})
    cfg = acship.load_config("case1_tdc", ["controller.kp=[1.0, 1.0, 1.0]"], batch=2)
    got = study.evaluate(cfg, tmp_path / "e", lambda s: None)
    assert len(calls) == 1 and got["cost"].tolist() == [1.0, 1.0]
    assert study.evaluate(cfg, tmp_path / "e", lambda s: None)["cost"].tolist() == [1.0, 1.0] and len(calls) == 1
    other = acship.load_config("case1_tdc", ["controller.kp=[2.0, 2.0, 2.0]"], batch=2)
    assert study.evaluate(other, tmp_path / "e", lambda s: None)["cost"].tolist() == [2.0, 2.0] and len(calls) == 2
    a = study._comparable({"plugins": ["/a/x/examples/p.py"], "name": "n1", "t": {}, "k": 1})
    assert a == study._comparable({"plugins": ["/b/examples/p.py"], "name": "n2", "k": 1}) == {"plugins": ["p.py"],
                                                                                                 "k": 1}


def test_verdict_words_when_every_run_lost_on_the_first_scenario():
    """decide_early: every run behind on the first scenario, so no run reached the others (no baseline there)."""
    mode = study.load_mode("core")
    mode.learners, mode.seeds = ["ppo-residual"], [0]
    base = {"shifted-model": {"tdc": _vals([1, 1.1, 0.9], [1, 1, 1], [1, 1, 1])}}
    learned = {"shifted-model": {"ppo-residual-nodr-s0": _vals([2, 2.1, 1.9], [1, 1, 1], [1, 1, 1])}}
    runs = study.verdict(mode, base, learned)
    assert runs == {"ppo-residual-nodr-s0": False}
    assert study.verdict_text(mode, runs, base, learned) == (
        "among the learners run in the core plan (ppo-residual; without randomisation, seeds 0), no learner beats "
        "the best classical controller on every scenario: ppo-residual is resolved behind in position on "
        "shifted-model (1 of 1 runs), so it cannot beat.")


def test_the_transfer_plan_is_the_whole_learner_list_at_the_core_budgets_and_reuses_its_runs(tmp_path):
    """The transfer plan: all seven learners x without and with randomisation x 3 seeds on the core plan's single
    training world and budgets, so its training runs (42 less those cut) include the core plan's 12 under the same
    keys."""
    core, tr = study.load_mode("core"), study.load_mode("transfer")
    assert tr.learners == ["actdc", "ppo-residual", "ppo-direct", "sac-residual", "sac-direct", "apg-residual",
                           "apg-direct"]
    assert tr.dr == [False, True] and tr.seeds == [0, 1, 2] and tr.transfer and tr.decide_early and tr.verdict
    for k in ("ships", "duration", "t_after", "scenarios", "train_scenarios", "actdc_episodes", "actdc_ships",
              "rl_steps", "rl_envs", "rl_set", "apg_iterations", "apg_set"):
        assert getattr(tr, k) == getattr(core, k), k
    assert tr.baseline_entries == [] and core.baseline_entries     # every classical entry; core's are pinned
    assert tr.leave_out == []                           # every run of the learner list
    rows = {r["name"]: r["key"] for r in study.plan(tr, tmp_path / "t")}
    assert len(rows) == len(set(rows.values())) == 7 * 2 * 3 and sum(n.startswith("actdc-dr") for n in rows) == 3
    assert {r["name"]: r["key"] for r in study.plan(core, tmp_path / "c")}.items() <= rows.items()


def test_a_training_key_ignores_empty_tables():
    """An empty table is the config's default: a world gaining one keeps its key; any value changes it."""
    world = {"learner": "ppo-residual", "seed": 0, "dr": False, "trainer": {"steps": 5},
             "run": {"vessel": {"kind": "cs2"}, "sensors": {}}}
    key = study.training_key(world)
    grown = json.loads(json.dumps(world))
    grown["run"]["vessel"]["frame_params"] = {}
    grown["run"]["estimator"] = {"params": {}}
    assert study.training_key(grown) == key
    grown["run"]["vessel"]["frame_params"] = {"a": 1}
    assert study.training_key(grown) != key
    assert study._drop_empty({"a": {"b": {}}, "c": [{}], "d": 0}) == {"c": [{}], "d": 0}


def test_bad_dr_or_plan_keys_are_one_line_and_exit_2(tmp_path, capsys):
    """--dr off|on restricted to the plan's settings; a plan's dr and baseline_entries checked when it loads."""
    script = _load("learning_at_sea_script", ROOT / "scripts" / "learning_at_sea.py")
    assert script.main(["--plan", "core", "--dr", "on", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("learning_at_sea: --dr: 'on' is not a randomisation setting of mode 'core'; allowed: off")
    assert script.main(["--plan", "transfer", "--dr", "maybe", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("learning_at_sea: --dr: 'maybe' is not off") and "\n" not in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    import tomllib

    import tomli_w

    core = tomllib.loads((HERE / "study.toml").read_text())["mode"]["core"]
    for bad, msg in (({"dr": ["yes"]}, "[mode.x] dr: expected a non-empty list of true/false"),
                     ({"dr": []}, "[mode.x] dr: expected a non-empty list"),
                     ({"baseline_entries": ["nope"]}, "[mode.x] baseline_entries: 'nope' is not an entry of")):
        path = tmp_path / "study.toml"
        path.write_text(tomli_w.dumps({"mode": {"x": {**core, **bad}}}))
        with pytest.raises(SystemExit) as exc:
            study.load_mode("x", path)
        assert msg in str(exc.value.code) and "\n" not in str(exc.value.code)


def test_runs_left_out_of_a_plan_are_neither_trained_nor_counted(tmp_path, monkeypatch):
    """leave_out: a learner's randomised runs cut from the plan are not planned, the verdict names the cut and
    counts the runs each learner has; a leave_out naming no run of the plan is refused on load."""
    import tomllib

    import tomli_w

    mode = study.load_mode("core")
    mode.learners, mode.seeds, mode.dr = ["actdc", "ppo-residual"], [0, 1], [False, True]
    mode.leave_out = ["actdc-dr", "ppo-residual-dr-s1"]
    monkeypatch.setattr(study, "training_world", lambda mode, learner, sc, dr, seed, folder: [learner, dr, seed])
    names = [r["name"] for r in study.plan(mode, tmp_path)]
    assert names == ["actdc-nodr-s0", "actdc-nodr-s1", "ppo-residual-nodr-s0", "ppo-residual-nodr-s1",
                     "ppo-residual-dr-s0"]
    base = {"shifted-model": {"tdc": _vals([1, 1.1, 0.9], [1, 1, 1], [1, 1, 1])}}
    learned = {"shifted-model": {n: _vals([2, 2.1, 1.9], [1, 1, 1], [1, 1, 1]) for n in names}}
    text = study.verdict_text(mode, study.verdict(mode, base, learned), base, learned)
    assert "seeds 0, 1; left out: actdc-dr, ppo-residual-dr-s1)" in text
    assert "actdc is resolved behind in position on shifted-model (2 of 2 runs)" in text
    assert "ppo-residual is resolved behind in position on shifted-model (3 of 3 runs)" in text
    core = tomllib.loads((HERE / "study.toml").read_text())["mode"]["core"]
    path = tmp_path / "study.toml"
    path.write_text(tomli_w.dumps({"mode": {"x": {**core, "leave_out": ["actdc-dr"]}}}))   # core has no dr runs
    with pytest.raises(SystemExit, match=r"\[mode.x\] leave_out: 'actdc-dr' is not a run"):
        study.load_mode("x", path)


def test_the_baseline_is_every_classical_entry_of_the_leaderboard(monkeypatch):
    """classical(): the entries whose controller does not learn and that run no trained policy or checkpoint; the
    board's RL residuals (kind "policy") and AC-TDC entries are learners, MPC and the D16-applied TDC classical."""
    from acship.control.base import CONTROLLERS
    from acship.leaderboard.spec import load_entries

    monkeypatch.chdir(ROOT)        # an entry's board scenarios are checked against research/leaderboard/scenarios
    entries = {e.name: e for e in load_entries(study.ENTRIES)}
    import acship.rl.policy  # noqa: F401  (registers controller.kind = "policy")
    from acship.config.plugins import load_plugins

    load_plugins([str(ROOT / p) for e in entries.values() for p in e.plugins])   # the plugin PID, as baseline()

    got = {n for n, e in entries.items() if study.classical(e, CONTROLLERS)}
    assert {"tdc-paper", "tdc-tuned", "tdc-applied", "tdc-applied-tuned", "mpc", "adrc-tuned", "stsmc-tuned",
            "backstepping-tuned", "pid-tuned", "pid-plugin-tuned"} <= got
    learners = {n for n, e in entries.items() if e.kind in ("policy", "actdc")}
    assert {"ppo-residual", "sac-residual", "actdc-fresh", "actdc-trained"} <= learners
    assert not got & learners


def test_decide_early_shows_evaluations_already_on_disk(tmp_path, monkeypatch):
    """A run behind on its first scenario is not evaluated further, but its evaluations of the later scenarios
    already on disk (an --evaluate-all run) are shown, with those scenarios' baselines; the verdict is unchanged."""
    mode = study.load_mode("core")
    monkeypatch.setattr(study, "load_mode", lambda name, path=None: study.Mode(**{
        **vars(mode), "learners": ["ppo-residual"], "seeds": [0]}))
    bases = []

    def fake_baseline(mode, out, log, only=None):
        bases.extend(only or mode.scenarios)
        return {s: {"tdc": _vals([1, 1.1, 0.9], [1, 1, 1], [1, 1, 1])} for s in (only or mode.scenarios)}

    monkeypatch.setattr(study, "baseline", fake_baseline)
    monkeypatch.setattr(study, "train", lambda *a: {"wall_s": 1.0, "cpu_s": 1.0, "ship_steps": 10, "policy": "p",
                                                     "trained_on": "shifted-model"})
    calls = []

    def fake_eval(mode, learner, sc, info, folder, log, cached_only=False):
        calls.append((sc.name, cached_only))
        if cached_only and sc.name != "sea-state":
            return None
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "values.json").write_text('{"wall_s": 1.0}')
        return _vals([2, 2.1, 1.9], [1, 1, 1], [1, 1, 1])

    monkeypatch.setattr(study, "evaluate_learner", fake_eval)
    first = study.run("core", tmp_path, log=lambda s: None)
    assert first["verdict"] == {"ppo-residual-nodr-s0": False} and bases == ["shifted-model"]
    assert len(first["not_evaluated"]) == 3
    for s in ("cs2-actuators", "sea-state"):        # on disk, as an --evaluate-all run leaves them
        (tmp_path / "eval" / s / "ppo-residual-nodr-s0-x").mkdir(parents=True)
    monkeypatch.setattr(study, "plan", lambda mode, out: [{
        "scenario": "shifted-model", "learner": "ppo-residual", "dr": False, "seed": 0, "name": "ppo-residual-nodr-s0",
        "key": "x", "folder": out / "train" / "ppo-residual-nodr-s0-x", "evaluate_on": list(mode.scenarios)}])
    for s in ("cs2-actuators", "sea-state"):
        (tmp_path / "eval" / s / "ppo-residual-nodr-s0-x" / "values.json").write_text('{"wall_s": 1.0}')
    calls.clear()
    again = study.run("core", tmp_path, log=lambda s: None)
    assert again["verdict"] == first["verdict"]
    assert again["not_evaluated"] == ["cs2-actuators/ppo-residual-nodr-s0", "sensors-ekf/ppo-residual-nodr-s0"]
    assert ("sea-state", True) in calls and ("cs2-actuators", True) in calls and ("sensors-ekf", True) not in calls
    assert "## sea-state" in (tmp_path / "tables.md").read_text()


def test_the_randomisation_table_pairs_each_run_with_its_unrandomised_twin():
    """tables(): dr - nodr of the same learner and seed per ship; here the differences 0.1, 0.2, 0.3: mean 0.2,
    95% interval 0.2 -+ t(0.975, 2) 0.1 / sqrt(3) = [-0.04841, 0.4484] (t = 4.302653, by hand)."""
    mode = study.load_mode("transfer")
    mode.scenarios = ["shifted-model"]
    base = {"shifted-model": {"tdc": _vals([1, 1, 1], [1, 1, 1], [1, 1, 1])}}
    learned = {"shifted-model": {"ppo-residual-nodr-s0": _vals([1.0, 1.0, 1.0], [1, 1, 1], [1, 1, 1]),
                                 "ppo-residual-dr-s0": _vals([1.1, 1.2, 1.3], [1, 1, 1], [1, 1, 1]),
                                 "sac-residual-dr-s1": _vals([1.1, 1.2, 1.3], [1, 1, 1], [1, 1, 1])}}
    text = study.tables(mode, base, learned, {})
    part = text.split("With against without randomisation", 1)[1]
    rows = [ln for ln in part.splitlines() if ln.startswith("| ") and "learner, seed" not in ln]
    assert rows[0].startswith("| ppo-residual-s0 | 0.2 [-0.04841, 0.4484] | 0 [")
    assert not any("sac-residual" in r for r in rows)          # no unrandomised twin: no row
