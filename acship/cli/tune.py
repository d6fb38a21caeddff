"""``acship tune``: one tuning protocol for every controller (thin: the work is in :mod:`acship.tuning`)."""

from __future__ import annotations

import time
from pathlib import Path


def add_parser(sp) -> None:
    """The ``tune`` subcommand on the CLI's subparsers."""
    from . import HelpFormatter, _examples, _plugin, _quiet

    help_ = "tune a controller's parameters with Optuna (seeded TPE) on tuning ships (docs/CONTROLLERS.md)"
    p = sp.add_parser("tune", help=help_, description=help_[0].upper() + help_[1:] + ".",
                      formatter_class=HelpFormatter,
                      epilog=_examples("acship tune research/configs/case1_stsmc.toml --space "
                                       "research/tuning/stsmc.toml --budget 50 --out runs/tune_stsmc",
                                       "acship tune research/configs/case1_stsmc.toml --space "
                                       "research/tuning/stsmc.toml --budget 80 --out runs/tune_stsmc --resume"))
    p.add_argument("config", help="the run config whose controller is tuned (e.g. research/configs/case1_stsmc.toml)")
    p.add_argument("--space", required=True, metavar="SPACE.toml", help="search space file (required)")
    p.add_argument("--budget", required=True, type=int, metavar="N", help="trials in all (required; each runs the "
                   "space's ships: N x ships ship-episodes)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (required): study.db, tuned.toml, "
                   "trials.csv, best.json")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field before tuning (repeatable; default: none)")
    p.add_argument("--resume", action="store_true", help="continue the study in DIR up to N trials in all "
                   "(default: refuse a folder that holds one)")
    p.add_argument("--force", action="store_true", help="start over in a folder that holds a study (default: refuse)")
    _plugin(p)
    _quiet(p)


def cmd_tune(args) -> int:
    from ..tuning import load_space
    from ..tuning.optuna_tuner import tune

    space = load_space(args.space)
    t0 = time.perf_counter()
    s = tune(args.config, space, args.budget, args.out, args.set, args.plugin, resume=args.resume,
             force=args.force, progress=not args.no_progress)
    best = (f"best cost {s['best_cost']:.6g} (trial {s['best_trial']}) -> {Path(args.out) / 'tuned.toml'}"
            if "best_cost" in s else "no trial completed (all pruned): no tuned.toml")
    print(f"acship tune: {space.controller}: {s['trials_finished']} trial(s) x {space.ships} ship(s) "
          f"({s['trials_pruned']} pruned) in {time.perf_counter() - t0:.1f} s; {best}")
    return 0
