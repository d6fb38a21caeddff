"""acship leaderboard: MPC under CyberShip II's actuators through the board (its body-frame input limit set per
scenario by [entry.scenario_set]), the bad input of that table, and the learning study's two residuals on the
grid-tuned TDC as entries (their committed checkpoints load, run and are the study's policies)."""

import csv
import dataclasses
import json

import numpy as np
import pytest
from conftest import ROOT

import acship
from acship.cli import main
from acship.leaderboard.board import build_config
from acship.leaderboard.spec import load_entries, load_scenario

ENTRIES = ROOT / "research/leaderboard/entries.toml"
#: docs/ACTUATORS.md, max_forces at u = 0: surge, sway (N), yaw (N m)
ENVELOPE = [8.11, 2.68, 2.22]
#: the grid-tuned TDC of study 4a (research/learning/best_tdc_case{1,2}.toml)
BEST = {"case1": ([1.0] * 3, [2.0] * 3, [2.0] * 3), "case2": ([2.0] * 3, [4.0] * 3, [3.0, 2.4, 3.6])}
RL_BEST = {"ppo-residual-best": ("ppo_best_mixed_s2", "ppo-best-mixed"),
           "sac-residual-best": ("sac_best_case2_s0", "sac-best-case2")}


def _entries():
    return {e.name: e for e in load_entries(ENTRIES)}


def test_mpc_runs_on_every_scenario_with_the_envelope_on_the_actuated_ones():
    from acship.control.mpc import MPCController

    mpc = _entries()["mpc"]
    for s in sorted(p.stem for p in (ROOT / "research/leaderboard/scenarios").glob("*.toml")):
        sc = load_scenario(s)
        assert mpc.runs_on(sc)
        cfg, status = build_config(sc, mpc, ships=2)
        p = MPCController.parse_params(cfg.controller.params)
        assert p.hold == 5 and status == "untuned" and p.q == MPCController.Params().q
        assert p.tau_max == (ENVELOPE if cfg.actuators.kind == "cybership2" else [])
        assert (cfg.actuators.kind == "cybership2") == s.endswith("cs2act")


def test_mpc_on_an_actuated_scenario_runs_through_the_board(tmp_path):
    """2 ships x 1 s of case1-cs2act (its own name, so the entry's scenario_set applies) beside tdc-applied:
    MPC's row is filled (time in saturation, solve time, no diverged ship); tests/test_mpc_envelope.py checks
    the limit itself."""
    sc = tmp_path / "case1-cs2act.toml"
    sc.write_text('name = "case1-cs2act"\ndescription = "short"\nbase = "case1_cs2act"\ntuned_on = "case1"\n'
                  'set = ["sim.duration=1.0", "metrics.t_after=0.5"]\n')
    out = tmp_path / "lb"
    assert main(["leaderboard", str(sc), "--only", "mpc,tdc-applied", "--ships", "2", "--out", str(out), "-q"]) == 0
    rows = {r["controller"]: r for r in csv.DictReader(open(out / "case1-cs2act" / "per_ship.csv"))
            if r["ship"] == "0"}
    assert set(rows) == {"mpc", "tdc-applied"}
    m = rows["mpc"]
    assert float(m["saturation_s"]) > 0 and float(m["solve_ms"]) > 0 and np.isfinite(float(m["cost"]))
    board = json.loads((out / "leaderboard.json").read_text())["scenarios"]["case1-cs2act"]
    assert {r["name"]: r["diverged"] for r in board["rows"]} == {"mpc": 0, "tdc-applied": 0}
    cfg, _ = build_config(load_scenario(str(sc)), _entries()["mpc"], ships=2)
    assert cfg.controller.params["tau_max"] == ENVELOPE     # the scenario's own name selects its scenario_set


@pytest.mark.parametrize("where, table, message", [
    ("[entry.scenario_set]\ncase9 = []", "", "entry[0].scenario_set: scenario 'case9' does not exist"),
    ('[entry.scenario_set]\ncase1 = "x"', "", "entry[0].scenario_set.case1: expected a list of strings"),
    ('scenario_set = ["case1"]', "", "entry[0]: scenario_set: expected a table of scenario name = list"),
])
def test_bad_scenario_set_is_one_line_exit_2(tmp_path, capsys, where, table, message):
    p = tmp_path / "e.toml"
    p.write_text(f'[[entry]]\nname = "t"\nkind = "tdc"\n{where}\n{table}')
    out = tmp_path / "lb"
    assert main(["leaderboard", "case1", "--entries", str(p), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not out.exists()


@pytest.mark.parametrize("name", sorted(RL_BEST))
def test_the_best_residual_entries_are_the_studys_evaluation_configs(name):
    """On case 1 and case 2 the entry's config is research/learning/evaluate.py's held-out config of the same
    policy (best_tdc_case<c>.toml, controller.kind = policy, the checkpoint), the run's name aside; the board
    runs it on episode 0 where the study ran its EVAL_EPISODE_OFFSET."""
    e = _entries()[name]
    ck = f'research/leaderboard/trained/{RL_BEST[name][1]}/model_final.zip'
    for case, (kp, kd, mbar) in BEST.items():
        cfg, status = build_config(load_scenario(case), e, ships=32)
        assert status == "trained" and cfg.controller.kind == "policy"
        assert (list(cfg.controller.kp), list(cfg.controller.kd), list(cfg.controller.mbar)) == (kp, kd, mbar)
        ref = acship.load_config(str(ROOT / f"research/learning/best_tdc_{case}.toml"), [
            "controller.kind=policy", f'controller.params={{checkpoint = "{ck}"}}', "record.trajectories=false"],
            batch=32, seed=1000)
        a, b = dataclasses.asdict(cfg), dataclasses.asdict(ref)
        a.pop("name"), b.pop("name")
        assert a == b


@pytest.mark.parametrize("name", sorted(RL_BEST))
def test_the_best_residual_checkpoints_load_and_act(name):
    """2 ships x 1 s of case 2: the policy loads from its committed folder (its training config beside it), runs,
    and its residual moves U off the TDC it sits on (the same gains, no policy)."""
    sc = load_scenario("case2")
    sc.set = [*sc.set, "sim.duration=1.0"]
    cfg, _ = build_config(sc, _entries()[name], ships=2)
    cfg.record.trajectories = True
    pol = acship.simulate(cfg)
    cfg.controller = dataclasses.replace(cfg.controller, kind="tdc", params={})
    tdc = acship.simulate(cfg)
    U, U0 = np.asarray(pol.arrays["U"]), np.asarray(tdc.arrays["U"])
    assert np.isfinite(U).all() and not pol.diverged
    assert np.abs(U - U0).max() > 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(RL_BEST))
def test_the_committed_checkpoints_reproduce_the_studys_per_ship_values(name):
    """research/learning/evaluate.py's held-out run of case 2 (32 ships, seed 1000, its episode) with the committed
    checkpoint gives research/learning/results/per_ship.csv's values of that policy."""
    from acship.engine.runner import simulate
    from acship.training.episodes import EVAL_EPISODE_OFFSET

    study, folder = RL_BEST[name]
    ck = ROOT / f"research/leaderboard/trained/{folder}/model_final.zip"
    cfg = acship.load_config(str(ROOT / "research/learning/best_tdc_case2.toml"), [
        "controller.kind=policy", f'controller.params={{checkpoint = "{ck}"}}', "record.trajectories=false"],
        batch=32, seed=1000)
    res = simulate(cfg, episode=EVAL_EPISODE_OFFSET)
    want = {}
    for r in csv.DictReader(open(ROOT / "research/learning/results/per_ship.csv")):
        if r["condition"] == "case2" and r["controller"] == study and r["ship"] != "":
            want.setdefault(r["metric"], {})[int(r["ship"])] = float(r["value"])
    m = res.per_ship
    got = {"rmse_pos_after": np.hypot(m["rmse_x_after"], m["rmse_y_after"]), "effort_all": m["effort_all"],
           "tv_all": m["tv_all"], "rmse_psi_after": m["rmse_psi_after"]}
    for k, v in got.items():
        np.testing.assert_allclose(np.asarray(v, float), [want[k][i] for i in range(32)], rtol=1e-12, atol=0)
