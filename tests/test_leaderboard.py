"""acship leaderboard: the resolved-only rank, the paired table against per-ship values, bad input."""

import csv
import math

import numpy as np
import pytest
from conftest import ROOT

from acship.cli import main
from acship.leaderboard.board import rank


def _runs(**values):
    return {n: {"values": {"cost": np.asarray(v, float), "rmse_pos_after": np.asarray(v, float),
                           "rmse_psi_after": np.asarray(v, float),
                           "max_pos_after": np.asarray(v, float), "effort_all": np.asarray(v, float),
                           "tv_all": np.asarray(v, float), "saturation_s": np.zeros(len(v)),
                           "solve_ms": np.ones(len(v))},
                "tuned": True, "diverged": 0, "kind": "x"} for n, v in values.items()}


def test_rank_counts_only_resolved_differences():
    a = [1.0, 2.0, 3.0, 4.0]
    board = rank(_runs(A=a, B=[x + 1.0 for x in a],                    # B - A = 1 on every ship: resolved
                       C=[x + d for x, d in zip(a, (0.1, -0.1, 0.1, -0.1))]))   # C - A: mean 0, unresolved
    r = {row["name"]: row for row in board["rows"]}
    assert (r["A"]["rank"], r["C"]["rank"], r["B"]["rank"]) == (1, 1, 3)   # B: A and C resolved better
    assert board["best"] == "A" and r["A"]["diff_to_best"] is None
    assert r["B"]["diff_to_best"]["mean"] == pytest.approx(1.0)
    # C - A = (0.1, -0.1, 0.1, -0.1): mean 0, std 0.11547, t_0.975,3 = 3.18245 -> half-width 0.18373
    d = r["C"]["diff_to_best"]
    assert d["ci_high"] == pytest.approx(3.182446305 * 0.1154700538 / 2, rel=1e-6)


def _entries(tmp_path):
    p = tmp_path / "entries.toml"
    p.write_text('[[entry]]\nname = "tdc-paper"\nkind = "tdc"\n\n'
                 '[[entry]]\nname = "tdc-kp3"\nkind = "tdc"\nset = ["controller.kp=[3.0, 3.0, 3.0]"]\n')
    return str(p)


def test_leaderboard_tables_are_paired_on_heldout_ships(tmp_path):
    out = tmp_path / "lb"
    scen = ROOT / "research" / "leaderboard" / "scenarios" / "case1.toml"
    assert main(["leaderboard", str(scen), "--entries", _entries(tmp_path), "--ships", "3", "--out", str(out),
                 "-q"]) == 0
    rows = list(csv.DictReader(open(out / "case1" / "per_ship.csv")))
    assert len(rows) == 2 * 3 and (out / "case1" / "figure.png").stat().st_size > 0
    v = {n: np.array([float(r["rmse_pos_after"]) for r in rows if r["controller"] == n])
         for n in ("tdc-paper", "tdc-kp3")}
    cost = {n: np.array([float(r["cost"]) for r in rows if r["controller"] == n]) for n in v}
    # common random numbers: the paper TDC's ships are those of a direct run of seed 1000
    import acship

    res = acship.simulate(acship.load_config("case1_tdc", batch=3, seed=1000))
    np.testing.assert_allclose(v["tdc-paper"], np.hypot(res.per_ship["rmse_x_after"], res.per_ship["rmse_y_after"]),
                               rtol=1e-8)
    for r in rows:   # max ||e|| >= RMS ||e|| over the same window; ideal actuation: no saturation
        assert float(r["max_pos_after"]) >= float(r["rmse_pos_after"]) and float(r["saturation_s"]) == 0.0
    # the default tuning cost, recomputed from the CSV's columns (D31 effort and total variation)
    tv = {n: np.array([float(r["tv_all"]) for r in rows if r["controller"] == n]) for n in v}
    eff = {n: np.array([float(r["effort_all"]) for r in rows if r["controller"] == n]) for n in v}
    for n in v:
        np.testing.assert_allclose(cost[n], v[n] + 1e-6 * eff[n] + 1e-4 * tv[n], rtol=1e-7)
    worse = max(v, key=lambda n: cost[n].mean())
    best = min(v, key=lambda n: cost[n].mean())
    table = (out / "case1" / "table.md").read_text()
    for d in (cost[worse] - cost[best], v[worse] - v[best]):   # paired differences to the best, per ship
        assert f"{d.mean():.4g} [" in table and math.isfinite(d.std(ddof=1))


def test_unknown_scenario_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "lb"
    assert main(["leaderboard", "case9", "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "scenario 'case9' does not exist" in err and "known: case1" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_unknown_entry_and_missing_tuned_folder(tmp_path, capsys):
    out = tmp_path / "lb"
    assert main(["leaderboard", "case1", "--only", "nope", "--out", str(out), "-q"]) == 2
    assert "--only: no entry 'nope'" in capsys.readouterr().err
    p = tmp_path / "e.toml"
    p.write_text('[[entry]]\nname = "t"\nkind = "tdc"\n[entry.tuned]\ncase1 = "no/such/folder"\n')
    assert main(["leaderboard", "case1", "--entries", str(p), "--out", str(out), "-q"]) == 2
    assert "holds no tuning.json" in capsys.readouterr().err and not out.exists()


def test_rank_in_position_rmse_beside_the_cost_rank():
    """An entry that is more accurate but chatters: first in position RMSE, not first in cost."""
    runs = _runs(A=[1.0, 2.0, 3.0, 4.0], B=[2.0, 3.0, 4.0, 5.0])
    runs["B"]["values"]["rmse_pos_after"] = np.asarray([0.5, 1.5, 2.5, 3.5])   # B - A = -0.5 on every ship
    r = {row["name"]: row for row in rank(runs)["rows"]}
    assert (r["A"]["rank"], r["B"]["rank"]) == (1, 2)
    assert (r["A"]["rank_pos"], r["B"]["rank_pos"]) == (2, 1)


def _actdc_checkpoint(tmp_path, ships):
    """A checkpoint (acship train's format) holding the initial weights an AC-TDC entry draws on seed 1000."""
    import torch

    import acship
    from acship.control.base import build_controller
    from acship.training import episodes as ep

    cfg = acship.load_config("case1_actdc", batch=ships, seed=1000)
    c = build_controller(cfg, seed=cfg.seed)
    c.reset(cfg.batch, torch.float64, torch.device("cpu"))
    path = tmp_path / "init.pt"
    ep.save_checkpoint(path, cfg, c, 0, {})
    return path


def test_an_entry_with_starting_weights_runs_from_its_checkpoint(tmp_path):
    """Starting weights equal to the initial ones give the fresh entry's numbers exactly (same seed, episode and
    online learning); weights scaled by 3 give other numbers (the checkpoint is what the run starts from)."""
    ck = _actdc_checkpoint(tmp_path, 3)
    state = np.load(ck.with_suffix(".npz"))
    big = tmp_path / "big.npz"
    np.savez(big, **{k: (3.0 * state[k] if k.startswith("W_") else state[k]) for k in state.files})
    p = tmp_path / "e.toml"
    p.write_text('[[entry]]\nname = "fresh"\nkind = "actdc"\n\n'
                 f'[[entry]]\nname = "same"\nkind = "actdc"\n[entry.weights]\ncase1 = "{ck}"\n\n'
                 f'[[entry]]\nname = "big"\nkind = "actdc"\n[entry.weights]\ncase1 = "{big}"\n')
    out = tmp_path / "lb"
    assert main(["leaderboard", "case1", "--entries", str(p), "--ships", "3", "--out", str(out), "-q"]) == 0
    rows = list(csv.DictReader(open(out / "case1" / "per_ship.csv")))
    v = {n: np.array([float(r["rmse_pos_after"]) for r in rows if r["controller"] == n])
         for n in ("fresh", "same", "big")}
    np.testing.assert_array_equal(v["same"], v["fresh"])
    assert np.abs(v["big"] - v["fresh"]).max() > 1e-6
    table = (out / "case1" / "table.md").read_text()
    assert "| same (trained) |" in table
    assert "fresh (untuned)" in table


def test_entry_weights_and_keys_bad_input(tmp_path, capsys):
    out = tmp_path / "lb"
    p = tmp_path / "e.toml"
    p.write_text('[[entry]]\nname = "t"\nkind = "actdc"\n[entry.weights]\ncase1 = "no/such.pt"\n')
    assert main(["leaderboard", "case1", "--entries", str(p), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "entry 't': weights.case1 = 'no/such.pt' does not exist" in err and len(err.strip().splitlines()) == 1
    p.write_text('[[entry]]\nname = "t"\nkind = "tdc"\nweight = 1\n')
    assert main(["leaderboard", "case1", "--entries", str(p), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'weight'" in err and "case_set" in err and not out.exists()
    p.write_text('[[entry]]\nname = "t"\nkind = "tdc"\n[entry.case_set]\ncase1 = "controller.kp=1"\n')
    assert main(["leaderboard", "case1", "--entries", str(p), "--out", str(out), "-q"]) == 2
    assert "case_set.case1: expected a list of strings" in capsys.readouterr().err and not out.exists()


def test_jobs_score_scenarios_in_parallel_with_the_same_tables(tmp_path, capsys):
    """--jobs 2 (two worker processes) writes per-ship values equal to those of --jobs 1; --jobs 0 is refused."""
    entries = _entries(tmp_path)
    outs = {}
    for j in (1, 2):
        outs[j] = tmp_path / f"lb{j}"
        assert main(["leaderboard", "case1", "case2", "--entries", entries, "--ships", "2", "--jobs", str(j),
                     "--out", str(outs[j]), "-q"]) == 0
    for scen in ("case1", "case2"):
        a = list(csv.DictReader(open(outs[1] / scen / "per_ship.csv")))
        b = list(csv.DictReader(open(outs[2] / scen / "per_ship.csv")))
        assert [(r["controller"], r["cost"], r["rmse_pos_after"], r["tv_all"]) for r in a] == \
               [(r["controller"], r["cost"], r["rmse_pos_after"], r["tv_all"]) for r in b]
    assert main(["leaderboard", "case1", "--jobs", "0", "--out", str(tmp_path / "x"), "-q"]) == 2
    assert "--jobs: expected an integer >= 1, got 0" in capsys.readouterr().err


def test_gains_tuned_for_another_case_are_named_in_the_table(tmp_path):
    """A tuned folder whose tuning.json was tuned on case 1, used on a case-2 scenario: the row says so."""
    import json

    folder = tmp_path / "t1"
    folder.mkdir()
    (folder / "tuning.json").write_text(json.dumps({"config": "research/configs/case1_tdc.toml",
                                                    "overrides": ["controller.kp=[3.0, 3.0, 3.0]"]}))
    p = tmp_path / "e.toml"
    p.write_text(f'[[entry]]\nname = "t"\nkind = "tdc"\n[entry.tuned]\ncase1 = "{folder}"\ncase2 = "{folder}"\n')
    out = tmp_path / "lb"
    assert main(["leaderboard", "case1", "case2", "--entries", str(p), "--ships", "2", "--out", str(out), "-q"]) == 0
    assert "| t (gains tuned for case1_tdc) |" in (out / "case2" / "table.md").read_text()
    assert "| t |" in (out / "case1" / "table.md").read_text()
