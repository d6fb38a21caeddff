"""The ``acship`` command line.  Thin: parse, build from config, call the library, write.

Bad input exits with status 2 and one line on stderr, never a traceback: a bad flag (argparse), a
bad config value, file or folder (ConfigError and the OS's errors, naming the file).  Ctrl-C exits
with status 130 and one line.  Every option's help
names its default; every command's help ends with examples that work as written from the
repository root.  Progress goes to stderr, only on a terminal, and ``--quiet`` silences it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback

from ..errors import ConfigError
from .apg import add_parser as add_apg_parser
from .rl import add_parser as add_rl_parser
from .training_flags import quiet as _quiet

CONFIGS = "research/configs"


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad flag is one line (the usage block would bury it), exit status 2."""

    def error(self, message):
        """Print one usage line naming the problem and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the examples' line breaks and appends '(default: X)' to an option that has a default
    its help does not name already (flags and options whose default is 'not given' say it in words)."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if ("default" in text or not action.option_strings or d is None or d is False or d == []
                or d is argparse.SUPPRESS):
            return text
        return text + " (default: %(default)s)"


def _examples(*lines: str) -> str:
    return "examples:\n" + "\n".join(f"  {x}" for x in lines)


def _plugin(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plugin", action="append", default=[], metavar="FILE_OR_MODULE",
                   help="import a .py file or module before the config is checked, so that the controllers, "
                        "paths, rules ... it registers can be named (repeatable; default: none)")


def _common(p: argparse.ArgumentParser, example: str, note: str = "", config: bool = True,
            out_required: bool = True) -> None:
    if config:
        p.add_argument("config", help=f"TOML config file or a run's config.toml (e.g. {example}){note}")
    p.add_argument("--out", required=out_required, metavar="DIR", help="output folder (required)")
    p.add_argument("--batch", type=int, default=None, metavar="B",
                   help="ships simulated at once (default: the config's batch)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random stream (default: the config's seed)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="torch device (default: the config's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set controller.kp=3 (repeatable; default: none)")
    p.add_argument("--force", action="store_true", help="overwrite an output folder that holds a run "
                   "(default: refuse)")
    _plugin(p)
    _quiet(p)


def _sub(sp, name: str, help: str, epilog: str):
    return sp.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".", epilog=epilog,
                         formatter_class=HelpFormatter)


def build_parser() -> argparse.ArgumentParser:
    """The ``acship`` argument parser with every subcommand."""
    from .._version import __version__

    ap = OneLineParser(
        prog="acship", formatter_class=HelpFormatter,
        description="AC-TDC on CyberShip II: simulate, train, evaluate, reproduce the paper, sweep, benchmark, "
                    "plot and compare saved runs.",
        epilog=_examples(f"acship simulate {CONFIGS}/case1_tdc.toml --out runs/tdc --batch 8",
                         f"acship simulate {CONFIGS}/case1_actdc.toml --out runs/actdc --batch 8",
                         "acship plot runs/actdc", "acship compare runs/tdc runs/actdc",
                         "acship COMMAND --help     (every option, its default, examples)"))
    ap.add_argument("--version", action="version", version=f"acship {__version__}")
    ap.add_argument("--debug", action="store_true", help="on an error, print the whole traceback as well as the "
                    "one line (also: environment variable ACSHIP_DEBUG=1; default: the one line)")
    sp = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _sub(sp, "simulate", "one batched closed-loop run from a config, written to a run folder",
             _examples(f"acship simulate {CONFIGS}/case1_tdc.toml --out runs/c1 --batch 32",
                       f"acship simulate {CONFIGS}/case1_actdc.toml --out runs/c1_ac --batch 32 --set controller.kp=3",
                       "acship simulate runs/c1/config.toml --out runs/c1_again     (repeat a run)"))
    _common(p, f"{CONFIGS}/case1_tdc.toml")

    p = _sub(sp, "train", "N episodes of a learning controller, weights carried from episode to episode",
             _examples(f"acship train {CONFIGS}/case2_actdc.toml --episodes 5 --out runs/train --batch 16",
                       f"acship train {CONFIGS}/case1_actdc.toml --episodes 3 --out runs/train1 "
                       "--set log.tensorboard=true"))
    _common(p, f"{CONFIGS}/case2_actdc.toml", "; train needs a learning controller (controller.kind = 'actdc')")
    p.add_argument("--episodes", type=int, required=True, help="episodes to train (required)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out from its last "
                   "whole checkpoint, same config (default: refuse a folder that holds a run)")

    p = _sub(sp, "evaluate", "held-out episodes of a learning controller from a checkpoint of train",
             _examples(f"acship evaluate {CONFIGS}/case2_actdc.toml --weights runs/train/checkpoints/final.pt "
                       "--frozen --out runs/eval --batch 16"))
    _common(p, f"{CONFIGS}/case2_actdc.toml", "; a learning controller, as for train")
    p.add_argument("--weights", required=True, help="checkpoint (.pt or .npz) written by train (required)")
    p.add_argument("--frozen", action="store_true", help="no learning during evaluation (default: learning on)")
    p.add_argument("--episodes", type=int, default=1, help="held-out episodes")

    p = _sub(sp, "reproduce", "the paper's two case studies, TDC against AC-TDC on paired ships",
             _examples("acship reproduce --out runs/reproduce", "acship reproduce --quick --out runs/quick     "
                       "(a smoke test: no verdicts)"))
    p.add_argument("--out", default="runs/reproduce", metavar="DIR", help="output folder")
    p.add_argument("--ships", type=int, default=None,
                   help="Monte Carlo ships per run (default: 32; 4 with --quick)")
    p.add_argument("--seed", type=int, default=0, help="seed of every run (the same for TDC and AC-TDC)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="torch device")
    p.add_argument("--quick", action="store_true", help="a smoke test: 4 ships, 12 s runs, same code path; "
                   "its numbers are not results and no claim is judged (default: the full study)")
    p.add_argument("--force", action="store_true", help="overwrite a folder that holds a reproduction "
                   "(default: refuse)")
    p.add_argument("--resume", action="store_true", help="keep the whole runs of an interrupted reproduction "
                   "and run the rest (default: refuse a folder that holds one)")
    p.add_argument("--scenario", default=None, metavar="NAME",
                   help="run the paper's comparison (paper TDC, AC-TDC, the grid-tuned TDC) on a packaged scenario "
                   "instead: case1_cs2act, case2_cs2act or seastate_cs2act (docs/SCENARIOS.md; default: the "
                   "paper's two cases)")
    _quiet(p)

    p = _sub(sp, "sweep", "an ablation grid of batched runs (docs/SWEEP.md)",
             _examples("acship sweep research/ablations/a_update_rule.toml --out runs/ablation_a",
                       "acship sweep research/ablations/a_update_rule.toml --out runs/a_small --ships 4 "
                       "--set sim.duration=5"))
    p.add_argument("sweep", help="sweep TOML file (e.g. research/ablations/a_update_rule.toml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (required)")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="where the cells run")
    p.add_argument("--address", default=None, help="Ray cluster address (backend ray; default: a local Ray)")
    p.add_argument("--resume", action="store_true", help="keep finished cells, run the rest (default: refuse a "
                   "folder that holds a sweep)")
    p.add_argument("--jobs", type=int, default=1, help="cells run at once (processes, or Ray tasks)")
    p.add_argument("--force", action="store_true", help="start over in a folder that holds a sweep (default: refuse)")
    p.add_argument("--ships", type=int, default=None, help="ships per cell (default: the sweep file's)")
    p.add_argument("--max-cells", type=int, default=10_000, metavar="N",
                   help="refuse a sweep of more cells than this (a grid is easily made huge)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field in every cell, after the cell's own overrides (default: none)")
    _plugin(p)
    _quiet(p)

    p = _sub(sp, "bench", "speed benchmark (ship-steps per second), each configuration in its own process",
             _examples("acship bench --out bench.jsonl", "acship bench --quick --out runs/bench_quick.jsonl     "
                       "(a smoke test: targets not judged)"))
    p.add_argument("--out", default="bench.jsonl", help="JSON-lines output file")
    p.add_argument("--batches", default=None, help="comma-separated B values (default: 1,64,1024,8192; 1,8 with "
                   "--quick)")
    p.add_argument("--dtypes", default="float64,float32", help="comma-separated dtypes")
    p.add_argument("--devices", default=None, help="comma-separated devices (default: cpu, and cuda if present)")
    p.add_argument("--duration", type=float, default=30.0, help="episode length in s")
    p.add_argument("--env-steps", type=int, default=50, help="env.step calls timed per B for the vector env's "
                   "env-steps/s rows (B = 1, 64, 1024, 4096; 0: skip them)")
    p.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test whose timings are not judged "
                   "against the targets (default: the full set)")
    p.add_argument("--numpy-ships", type=int, default=2, help="ships run through the per-ship NumPy port")
    p.add_argument("--budget", type=float, default=None,
                   help="seconds per configuration before it is stopped and its episode time extrapolated "
                        "(default: 30; 20 with --quick; 0 = no limit)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads per configuration (default: 1; 0 = torch's default)")
    _quiet(p)

    p = _sub(sp, "plot", "the standard figures of a saved run folder (any command's output)",
             _examples("acship plot runs/c1", "acship plot runs/c1 --ships 0,3 --format png,pdf --out runs/c1_figs"))
    p.add_argument("run", metavar="RUN", help="run folder (holds config.toml, metrics.json, trajectory.npz)")
    p.add_argument("--out", default=None, metavar="DIR", help="figure folder (default: RUN/figures)")
    p.add_argument("--ships", default=None, help="comma-separated ships whose lines are drawn (default: the "
                   "median ship by position RMSE after metrics.t_after)")
    p.add_argument("--format", default="png", help="comma-separated file formats: png, pdf, svg")
    _plugin(p)

    p = _sub(sp, "compare", "a paired table (D31 metrics, 95%% intervals) and overlay figures of saved runs",
             _examples("acship compare runs/c1 runs/c1_ac", "acship compare runs/a runs/b runs/c --out runs/abc",
                       "acship compare runs/seed0 runs/seed1 --unpaired"))
    p.add_argument("runs", nargs="+", metavar="RUN", help="two or more run folders; the first is the baseline")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: compare_<A>_<B> beside RUN_A)")
    p.add_argument("--unpaired", action="store_true", help="compare runs whose sim.dt, sim.duration or "
                   "metrics.t_after differ, by their means (default: refuse them)")
    p.add_argument("--format", default="png", help="comma-separated figure formats: png, pdf, svg")
    p.add_argument("--no-figures", action="store_true", help="tables only (default: tables and figures)")
    _plugin(p)
    p = _sub(sp, "export", "a saved run's trajectories and per-ship metrics as CSV files (states, inputs, metrics)",
             _examples("acship export runs/c1 --format csv", "acship export runs/c1 --out runs/c1_csv"))
    p.add_argument("run", metavar="RUN", help="run folder (holds config.toml, metrics.json, trajectory.npz)")
    p.add_argument("--format", default="csv", help="file format: csv")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: RUN/export)")
    add_rl_parser(sp)
    add_apg_parser(sp, _sub, _examples)
    from .leaderboard import add_parser as add_leaderboard_parser
    from .tune import add_parser as add_tune_parser

    add_tune_parser(sp, _sub, _examples, _plugin, _quiet)
    add_leaderboard_parser(sp, _sub, _examples, _plugin, _quiet)
    for sub_parser in sp.choices.values():   # --debug after the command too (acship simulate ... --debug)
        sub_parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                                help="print the whole traceback of an error (also: ACSHIP_DEBUG=1; default: one line)")
    return ap


COMMANDS = {
    "simulate": "acship.cli.simulate",
    "train": "acship.cli.train",
    "evaluate": "acship.cli.train",
    "reproduce": "acship.cli.reproduce",
    "sweep": "acship.cli.sweep",
    "bench": "acship.cli.bench",
    "rl": "acship.cli.rl",
    "apg": "acship.cli.apg",
    "plot": "acship.cli.plot",
    "compare": "acship.cli.compare",
    "export": "acship.cli.export",
    "tune": "acship.cli.tune",
    "leaderboard": "acship.cli.leaderboard",
}


def debug_on(args=None) -> bool:
    """--debug, or the environment variable ACSHIP_DEBUG set to anything but '', '0' or 'false'."""
    env = os.environ.get("ACSHIP_DEBUG", "").strip().lower()
    return bool(getattr(args, "debug", False)) or env not in ("", "0", "false", "no")


def main(argv: list[str] | None = None) -> int:
    """The ``acship`` command: run the chosen subcommand; a ConfigError is one line and exit status 2."""
    args = build_parser().parse_args(argv)
    try:
        mod = importlib.import_module(COMMANDS[args.command])
        return int(getattr(mod, f"cmd_{args.command}")(args) or 0)
    except KeyboardInterrupt:
        # on a terminal a progress bar (or the ^C echo) may hold the cursor mid-line
        lead = "\n" if sys.stderr.isatty() else ""
        print(f"{lead}acship: interrupted; files already written are complete", file=sys.stderr)
        return 130
    except Exception as exc:
        from ..config.plugins import plugin_frame

        where = plugin_frame(exc)
        if where is None and not isinstance(exc, (ConfigError, ValueError, RuntimeError, OSError)):
            raise   # not the user's input nor their plugin: acship's own fault, with its traceback
        if debug_on(args):
            traceback.print_exc()
        if where is not None:   # the user's code: name its file and line, and the exception
            text = f"{type(exc).__name__}: {_one_line(exc)} (in plugin {where[0]}, line {where[1]}, in {where[2]}; " \
                   "--debug prints the traceback)"
        else:
            text = _one_line(exc)
        print(f"acship {args.command}: error: {text}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    """The first line of an error; an OS error names its file (PermissionError: ..., 'path')."""
    if isinstance(exc, OSError) and not isinstance(exc, FileNotFoundError) and exc.strerror:
        where = f": {exc.filename!r}" if exc.filename else ""
        return f"{exc.strerror}{where}"
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
