"""The ``acship`` command line.  Thin: parse, build from config, call the library, write.

Bad input exits with status 2 and one line on stderr, never a traceback: a bad
flag (argparse), a bad config value, file or folder (ConfigError and the OS's
errors, naming the file).  Ctrl-C exits with status 130 and one line.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import ConfigError


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad flag is one line (the usage block would bury it), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _common(p: argparse.ArgumentParser, config: bool = True, out_required: bool = True) -> None:
    if config:
        p.add_argument("config", help="TOML config file (e.g. research/configs/case1_tdc.toml)")
    p.add_argument("--out", required=out_required, help="output folder")
    p.add_argument("--batch", type=int, default=None, help="ships simulated at once (B)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random stream")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set controller.kp=3 (repeatable)")
    p.add_argument("--force", action="store_true", help="overwrite an output folder that holds a run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    from .._version import __version__

    ap = OneLineParser(prog="acship", description="AC-TDC on CyberShip II: simulate, "
                                 "train, evaluate, reproduce the paper, sweep, benchmark.")
    ap.add_argument("--version", action="version", version=f"acship {__version__}")
    sp = ap.add_subparsers(dest="command", required=True)

    p = sp.add_parser("simulate", help="one batched closed-loop run from a config")
    _common(p)

    p = sp.add_parser("train", help="N episodes, weights carried from episode to episode")
    _common(p)
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out from its last "
                   "whole checkpoint (same config)")

    p = sp.add_parser("evaluate", help="held-out episodes from a checkpoint")
    _common(p)
    p.add_argument("--weights", required=True, help="checkpoint (.pt or .npz) written by train")
    p.add_argument("--frozen", action="store_true", help="no learning during evaluation")
    p.add_argument("--episodes", type=int, default=1)

    p = sp.add_parser("reproduce", help="the paper's two case studies, TDC against AC-TDC")
    p.add_argument("--out", default="runs/reproduce")
    p.add_argument("--ships", type=int, default=None, help="Monte Carlo ships per run (default 32)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--quick", action="store_true", help="few ships, short runs, same code path")
    p.add_argument("--force", action="store_true")
    p.add_argument("--resume", action="store_true", help="keep the whole runs of an interrupted reproduction")
    p.add_argument("--no-progress", action="store_true")

    p = sp.add_parser("sweep", help="an ablation grid of batched runs")
    p.add_argument("sweep", help="sweep TOML file")
    p.add_argument("--out", required=True)
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--force", action="store_true")
    p.add_argument("--ships", type=int, default=None, help="override the sweep file's ships per cell")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field in every cell, after the cell's own overrides")

    p = sp.add_parser("bench", help="speed benchmark (ship-steps per second)")
    p.add_argument("--out", default="bench.jsonl", help="JSON-lines output file")
    p.add_argument("--batches", default=None, help="comma-separated B values")
    p.add_argument("--dtypes", default="float64,float32")
    p.add_argument("--devices", default=None, help="comma-separated; default cpu (+cuda if present)")
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke test")
    p.add_argument("--numpy-ships", type=int, default=2)
    p.add_argument("--budget", type=float, default=None,
                   help="seconds per configuration before it is stopped and its episode time extrapolated "
                        "(default 30; 0 = no limit)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads per configuration (default 1; 0 = torch's default)")
    return ap


COMMANDS = {
    "simulate": "acship.cli.simulate",
    "train": "acship.cli.train",
    "evaluate": "acship.cli.train",
    "reproduce": "acship.cli.reproduce",
    "sweep": "acship.cli.sweep",
    "bench": "acship.cli.bench",
}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        mod = importlib.import_module(COMMANDS[args.command])
        return int(getattr(mod, f"cmd_{args.command}")(args) or 0)
    except KeyboardInterrupt:
        print("acship: interrupted; files already written are complete", file=sys.stderr)
        return 130
    except (ConfigError, ValueError, RuntimeError, OSError) as exc:
        print(f"acship {args.command}: error: {_one_line(exc)}", file=sys.stderr)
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
