"""acship leaderboard: an entry run on a subset of the scenarios ("not run" rows, ranked only among the entries
run), its bad input, and the committed entries file (every entry builds on every scenario it runs on)."""

import csv
import json

import pytest
from conftest import ROOT

from acship.cli import main
from acship.config import ConfigError
from acship.leaderboard.board import build_config
from acship.leaderboard.spec import load_entries, load_scenario

SCENARIOS = sorted(p.stem for p in (ROOT / "research/leaderboard/scenarios").glob("*.toml"))


def _entries(tmp_path, extra=""):
    p = tmp_path / "entries.toml"
    p.write_text('[[entry]]\nname = "tdc-paper"\nkind = "tdc"\n\n'
                 '[[entry]]\nname = "tdc-kp3"\nkind = "tdc"\nset = ["controller.kp=[3.0, 3.0, 3.0]"]\n'
                 f'{extra}\n')
    return str(p)


def test_an_entry_on_a_subset_shows_not_run_and_is_left_out_of_the_rank(tmp_path):
    entries = _entries(tmp_path, 'scenarios = ["case2"]')
    out = tmp_path / "lb"
    assert main(["leaderboard", "case1", "case2", "--entries", entries, "--ships", "2", "--out", str(out), "-q"]) == 0
    rows = {s: list(csv.DictReader(open(out / s / "per_ship.csv"))) for s in ("case1", "case2")}
    assert {r["controller"] for r in rows["case1"]} == {"tdc-paper"}          # not run: no per-ship values
    assert {r["controller"] for r in rows["case2"]} == {"tdc-paper", "tdc-kp3"}
    t1 = (out / "case1" / "table.md").read_text().splitlines()
    row = next(x for x in t1 if "tdc-kp3" in x)
    cells = [c.strip() for c in row.strip("|").split("|")]
    head = [c.strip() for c in next(x for x in t1 if x.startswith("| rank")).strip("|").split("|")]
    assert cells[:2] == ["-", "tdc-kp3 (not run)"] and cells[2:] == ["not run"] * (len(head) - 2)
    board = json.loads((out / "leaderboard.json").read_text())["scenarios"]
    assert board["case1"]["not_run"] == ["tdc-kp3"] and board["case2"]["not_run"] == []
    # alone on case 1, the paper TDC is rank 1 of 1; on case 2 both entries are ranked
    assert [(r["name"], r["rank"]) for r in board["case1"]["rows"]] == [("tdc-paper", 1)]
    assert {r["name"] for r in board["case2"]["rows"]} == {"tdc-paper", "tdc-kp3"}
    assert "| - | tdc-kp3 (not run) |" not in (out / "case2" / "table.md").read_text()


@pytest.mark.parametrize("extra, message", [
    ('scenarios = ["case9"]', "entry[1].scenarios: scenario 'case9' does not exist"),
    ("scenarios = []", "entry[1].scenarios: expected one or more scenario names"),
    ('scenarios = "case1"', "entry[1].scenarios: expected a list of strings"),
])
def test_bad_scenarios_list_is_one_line_exit_2(tmp_path, capsys, extra, message):
    out = tmp_path / "lb"
    assert main(["leaderboard", "case1", "--entries", _entries(tmp_path, extra), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not out.exists()


def test_a_scenario_no_entry_runs_on_is_refused(tmp_path, capsys):
    p = tmp_path / "e.toml"
    p.write_text('[[entry]]\nname = "t"\nkind = "tdc"\nscenarios = ["case2"]\n')
    out = tmp_path / "lb"
    assert main(["leaderboard", "case1", "--entries", str(p), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "scenario 'case1': no entry of" in err and not out.exists()


def test_the_committed_entries_build_on_every_scenario_they_run_on():
    """Every entry of research/leaderboard/entries.toml: its config builds (tuned folder, checkpoint and
    overrides checked) on each scenario it runs on; MPC runs on every scenario, at a 10 Hz hold (5 control
    steps of 0.02 s = its dt_mpc), with its default weights (tests/test_leaderboard_mpc_rl.py: its limits)."""
    entries = {e.name: e for e in load_entries(ROOT / "research/leaderboard/entries.toml")}
    scenarios = [load_scenario(s) for s in SCENARIOS]
    for e in entries.values():
        for s in scenarios:
            if not e.runs_on(s):
                continue
            try:
                cfg, status = build_config(s, e, ships=2)
            except ConfigError as exc:          # pragma: no cover  (the message names the entry and scenario)
                pytest.fail(f"entry {e.name} on {s.name}: {exc}")
            assert cfg.controller.kind == e.kind
    mpc = entries["mpc"]
    assert mpc.scenarios is None
    cfg, status = build_config(load_scenario("case1"), mpc, ships=2)
    from acship.control.mpc import MPCController

    p = MPCController.parse_params(cfg.controller.params)
    assert p.hold == 5 and p.hold * cfg.sim.dt == pytest.approx(p.dt_mpc) and status == "untuned"
    assert p.q == MPCController.Params().q and p.r == MPCController.Params().r
    # every case-2 scenario of a tuned entry runs on gains tuned on case 2
    for name in ("tdc-tuned", "stsmc-tuned", "backstepping-tuned", "pid-tuned", "adrc-tuned", "tdc-applied-tuned"):
        assert entries[name].tuned_elsewhere("case2") == "" and entries[name].tuned_elsewhere("case1") == ""
    for name in ("ppo-residual", "sac-residual"):
        cfg, status = build_config(load_scenario("case1"), entries[name], ships=2)
        assert cfg.controller.kind == "policy" and status == "trained"
        assert (ROOT / cfg.controller.params["checkpoint"]).is_file()


def test_a_subset_entry_under_jobs_2_gives_the_tables_of_jobs_1(tmp_path):
    entries = _entries(tmp_path, 'scenarios = ["case2"]')
    outs = {}
    for j in (1, 2):
        outs[j] = tmp_path / f"lb{j}"
        assert main(["leaderboard", "case1", "case2", "--entries", entries, "--ships", "2", "--jobs", str(j),
                     "--out", str(outs[j]), "-q"]) == 0
    for scen in ("case1", "case2"):           # every column but the measured solve time
        a, b = ([{k: v for k, v in r.items() if k != "solve_ms"}
                 for r in csv.DictReader(open(o / scen / "per_ship.csv"))] for o in (outs[1], outs[2]))
        assert a == b and len(a) == (2 if scen == "case1" else 4)
    t = (outs[2] / "case1" / "table.md").read_text()
    assert "| - | tdc-kp3 (not run) |" in t
