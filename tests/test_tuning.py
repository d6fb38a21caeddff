"""acship tune (acship/tuning): the space file's checks, a seeded study whose best cost is recomputed from the
tuned config's own run, resume from the SQLite study, pruning of diverging trials, one-line bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import acship
from acship.cli import main

ROOT = Path(__file__).resolve().parents[1]
STSMC1 = str(ROOT / "research/configs/case1_stsmc.toml")
SHORT = ["--set", "sim.duration=1.5"]


def space(tmp_path, body: str = "", name="s.toml", head='controller = "stsmc"\nships = 2\nchunks = 1\nseed = 7\n'):
    p = tmp_path / name
    p.write_text(head + (body or '[params."controller.params.k1"]\nlow = 0.5\nhigh = 3.0\nlog = true\n'
                                  '[cost]\nt_after = 0.5\neffort = 1e-6\ntv = 1e-5\n'))
    return str(p)


def tune(*args):
    return main(["tune", STSMC1, *SHORT, "--no-progress", *args])


def test_a_seeded_study_writes_a_tuned_config_whose_cost_is_recomputed(tmp_path):
    sp, out = space(tmp_path), tmp_path / "t"
    assert tune("--space", sp, "--budget", "3", "--out", str(out)) == 0
    best = json.loads((out / "best.json").read_text())
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert len(rows) == 3 and best["trials_complete"] == 3 and best["ship_episodes_per_trial"] == 2
    assert min(float(r["cost"]) for r in rows) == best["best_cost"]
    tuned = acship.load_config(str(out / "tuned.toml"))
    k1 = float(rows[best["best_trial"]]["controller.params.k1"])
    assert tuned.controller.params["k1"] == [k1, k1, k1] and tuned.seed == 0 and tuned.name == "case1_stsmc_tuned"
    # the cost by hand from the tuned config's run on the tuning ships (seed 7): position RMSE over t >= 0.5 s
    # from the trajectory, + the stated weights on effort and input total variation after 0.5 s (D31)
    run = acship.load_config(str(out / "tuned.toml"), ["sim.duration=1.5"], batch=2, seed=7)
    a = acship.simulate(run).arrays
    h, k0 = run.sim.dt, 25                                           # t_k >= 0.5 s from k = 25
    e = a["eta_d"][k0:, :, :2] - a["eta"][k0:, :, :2]
    pos = np.sqrt((e[..., 0] ** 2).mean(0) + (e[..., 1] ** 2).mean(0))
    U = a["U"][k0:]
    effort = h * (U ** 2).sum((0, 2))
    tv = np.linalg.norm(np.diff(U, axis=0), axis=-1).sum(0)
    assert best["best_cost"] == pytest.approx(float(np.mean(pos + 1e-6 * effort + 1e-5 * tv)), rel=1e-6)
    # seeded: a fresh study of the same space samples the same values
    assert tune("--space", sp, "--budget", "3", "--out", str(tmp_path / "t2")) == 0
    again = list(csv.DictReader((tmp_path / "t2" / "trials.csv").open()))
    assert [r["controller.params.k1"] for r in again] == [r["controller.params.k1"] for r in rows]


def test_resume_continues_the_sqlite_study_and_a_held_folder_is_refused(tmp_path, capsys):
    sp, out = space(tmp_path), tmp_path / "t"
    assert tune("--space", sp, "--budget", "2", "--out", str(out)) == 0
    first = list(csv.DictReader((out / "trials.csv").open()))
    capsys.readouterr()
    assert tune("--space", sp, "--budget", "3", "--out", str(out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a tuning study" in err[0] and "--resume" in err[0]
    assert tune("--space", sp, "--budget", "3", "--out", str(out), "--resume") == 0
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert len(rows) == 3 and rows[:2] == first


def test_trials_with_a_diverging_ship_are_pruned(tmp_path):
    out = tmp_path / "t"
    # the circle starts at x = 5 m (D10): a 1 m position bound marks every ship diverged at once
    assert main(["tune", STSMC1, *SHORT, "--set", "sim.position_bound=1.0", "--no-progress", "--space",
                 space(tmp_path), "--budget", "2", "--out", str(out)]) == 0
    best = json.loads((out / "best.json").read_text())
    assert best["trials_pruned"] == 2 and "best_cost" not in best and not (out / "tuned.toml").exists()


@pytest.mark.parametrize("body, budget, fragment", [
    ('[params."controller.params.k1"]\nlow = 3.0\nhigh = 0.5\n', "2", "low = 3.0 >= high = 0.5; allowed: low < high"),
    ('[params."controller.params.k1"]\nlow = 1.0\nhigh = 1.0\n', "2", "low = 1.0 >= high = 1.0"),
    ('[params."controller.params.k1"]\nlow = 0.0\nhigh = 1.0\nlog = true\n', "2", "log = true needs low > 0"),
    ('[params."controller.params.kp"]\nlow = 1.0\nhigh = 2.0\n', "2", "params.'controller.params.kp': not a key"),
    ('[params."controller.params.k1"]\nlow = -1.0\nhigh = 2.0\n', "2", "controller.params.k1: [-1.0, -1.0, -1.0] "
                                                                       "is out of range"),
    ('[params."controller.params.k1"]\nlow = 1.0\nhigh = 2.0\n', "0", "--budget: 0 is out of range"),
    ('[params."controller.params.k1"]\nlow = 1.0\nhigh = 2.0\nstep = 1\n', "2", "unknown key 'step'"),
])
def test_bad_space_or_budget_is_one_line_exit_2_nothing_written(tmp_path, capsys, body, budget, fragment):
    out = tmp_path / "t"
    assert tune("--space", space(tmp_path, body), "--budget", budget, "--out", str(out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0] and "Traceback" not in err[0], err
    assert not out.exists()


def test_a_space_for_another_controller_or_on_the_evaluation_seed_is_refused(tmp_path, capsys):
    out = tmp_path / "t"
    assert tune("--space", space(tmp_path, head='controller = "tdc"\n'), "--budget", "2", "--out", str(out)) == 2
    assert tune("--space", space(tmp_path, head='controller = "stsmc"\nseed = 0\n'), "--budget", "2",
                "--out", str(out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "controller.kind is 'stsmc'" in err[0] and "seed = 0 is the config's seed" in err[1]
    assert not out.exists()


@pytest.mark.parametrize("kind", ["tdc", "stsmc", "pid", "backstepping", "adrc", "mpc"])
def test_each_shipped_space_passes_its_checks_on_its_case_config(kind):
    from acship.tuning import load_space
    from acship.tuning.optuna_tuner import check_space

    sp = load_space(ROOT / "research/tuning" / f"{kind}.toml")
    assert sp.controller == kind and sp.seed != 0
    check_space(sp, str(ROOT / "research/configs" / f"case1_{kind}.toml"), [], [], 1)


def test_without_optuna_tune_is_one_line_naming_the_extra(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "optuna", None)          # import optuna now raises ImportError
    assert tune("--space", space(tmp_path), "--budget", "2", "--out", str(tmp_path / "t")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("needs the optional extra 'tune' (Optuna): pip install 'acship[tune]'")
    assert not (tmp_path / "t").exists()
