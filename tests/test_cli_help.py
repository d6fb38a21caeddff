"""A CLI that explains itself: `python -m acship`, every option's help names
its default, examples use configs the command accepts, summaries print units and windows, one
ship gets no 'nan' interval, the interrupt message starts its own line, quick bench judges nothing."""

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from acship import cli
from acship.cli import build_parser, main
from acship.config import load_config
from acship.training.episodes import require_learning_controller

ROOT = Path(__file__).resolve().parent.parent


def _subparsers():
    ap = build_parser()
    action = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_python_dash_m_acship_help():
    r = subprocess.run([sys.executable, "-m", "acship", "--help"], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    for name in cli.COMMANDS:
        assert name in r.stdout
    assert "examples:" in r.stdout and "acship compare" in r.stdout


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_every_option_names_its_default(name):
    p = _subparsers()[name]
    text = p.format_help()
    assert "examples:" in text
    for a in p._actions:
        if not a.option_strings or a.dest == "help":
            continue
        h = p.formatter_class(p.prog)._get_help_string(a) or ""
        assert h, (name, a.option_strings)
        if a.required:
            assert "required" in h, (name, a.option_strings)
        elif a.default not in (None, False, [], argparse.SUPPRESS):
            assert re.search(r"default[:\s]", h) and ("%(default)s" in h or str(a.default) in h), (name, h)
        else:  # a flag, or an option whose default is 'not given': the help says what happens then
            assert "default" in h, (name, a.option_strings, h)


@pytest.mark.parametrize("name", ["train", "evaluate"])
def test_learning_commands_show_learning_configs(name):
    text = _subparsers()[name].format_help()
    configs = set(re.findall(r"research/configs/\S+?\.toml", text))
    assert configs and not any(c.endswith("_tdc.toml") for c in configs), configs
    for c in configs:  # every example config is one the command accepts
        require_learning_controller(load_config(ROOT / c), name)


def test_simulate_summary_units_window_and_one_ship(tmp_path, capsys):
    assert main(["simulate", str(ROOT / "research/configs/case1_tdc.toml"), "--out", str(tmp_path / "r"),
                 "--set", "sim.duration=6", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"RMSE x \(t >= 5 s\)\s+\S+ m\s", out) and re.search(r"RMSE psi \(whole run\)\s+\S+ rad", out)
    assert "nan" not in out.lower() and "1 ship: no interval" in out
    assert f"acship plot {tmp_path / 'r'}" in out


def test_interrupted_message_starts_its_own_line(monkeypatch, capsys):
    import acship.cli.plot as plot_cmd

    def boom(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(plot_cmd, "cmd_plot", boom)
    assert main(["plot", "anything"]) == 130
    assert capsys.readouterr().err == "acship: interrupted; files already written are complete\n"

    class TTY:
        def __init__(self):
            self.text = ""

        def write(self, s):
            self.text += s

        def flush(self):
            pass

        def isatty(self):
            return True

    tty = TTY()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["plot", "anything"]) == 130
    assert tty.text == "\nacship: interrupted; files already written are complete\n"  # after a bar's half line


def _fake_row(spec):
    """What a bench subprocess returns, with a 0.1 s episode (every target would be met)."""
    if spec.get("recording_share"):
        return {"kind": "recording_share", "controller": spec["controller"], "batch": spec["batch"],
                "device": spec["device"], "share": 0.1, "with_s": 0.1, "without_s": 0.09, "complete": True}
    return {"controller": spec["controller"], "implementation": spec.get("implementation", "fast"),
            "device": spec["device"], "dtype": spec["dtype"], "batch": spec["batch"], "complete": True,
            "ship_steps_per_s": 1e6 if spec["controller"] != "numpy" else 1e3, "peak_rss_mib": 100.0,
            "mean_critic_steps": 20.0, "mean_actor_steps": 70.0, "steps": 10, "record_every": 1,
            "episode_s": 0.1, "ships_run": spec["batch"]}


@pytest.mark.parametrize("quick", [True, False])
def test_bench_judges_targets_only_in_a_full_run(monkeypatch, tmp_path, capsys, quick):
    import acship.cli.bench as bench_cmd

    monkeypatch.setattr(bench_cmd, "_run_subprocess", _fake_row)
    argv = ["bench", "--out", str(tmp_path / "b.jsonl"), "--devices", "cpu", "--quiet"]
    argv += ["--quick"] if quick else ["--batches", "1,1024", "--dtypes", "float64"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    targets = [line for line in out.splitlines() if line.strip().startswith("target ")]
    measured = [line for line in targets if "not measured" not in line]
    assert measured
    if quick:
        assert "smoke test" in out.splitlines()[0]
        assert all(line.endswith(bench_cmd.QUICK_STATUS) for line in measured), measured
        assert not re.search(r"\b(met|missed)\b", out)
    else:  # the full run's verdict logic is unchanged
        assert any(line.endswith(": met") for line in measured), measured
