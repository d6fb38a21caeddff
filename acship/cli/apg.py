"""``acship apg train`` and ``acship apg gradients``: thin commands over :mod:`acship.apg` (docs/APG.md).

Light at import: the parser needs argparse only; the training code is imported when a command runs.
Bad input exits 2 with one line naming the key, flag or file (acship.cli.main prints the
ConfigError) and writes nothing.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import ConfigError
from .training_flags import training_flags

CONFIG = "research/apg/apg_case1.toml"


def add_parser(sp, sub, examples) -> None:
    """The ``apg`` sub-command's parser (``train``, ``gradients``)."""
    ex = examples(f"acship apg train {CONFIG} --out runs/apg1",
                  f"acship apg train {CONFIG} --out runs/apg1 --iterations 40 --resume",
                  "acship simulate runs/apg1/policy.toml --out runs/apg1/eval --batch 32     (the trained policy)",
                  f"acship apg gradients {CONFIG} --horizons 10,50,200,1500 --out runs/apg_grad.json")
    p = sub(sp, "apg", "analytic policy gradients: a policy trained by backpropagation through the plant", ex)
    s = p.add_subparsers(dest="apg_command", required=True, metavar="COMMAND")
    t = s.add_parser("train", help="train an APG policy (residual on TDC, or direct)", epilog=ex,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    t.add_argument("config", help=f"training config: a run config with an [apg] table (e.g. {CONFIG})")
    t.add_argument("--out", required=True, metavar="DIR", help="output folder (required)")
    t.add_argument("--iterations", type=int, default=None, help="training episodes (default: apg.iterations)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint, "
                   "same config (default: refuse a folder that holds a run)")
    training_flags(t, "the networks and the noise (default: the config's seed)",
                   "--set apg.horizon=100 or --set sim.duration=10", "replace a run in --out")
    g = s.add_parser("gradients", help="the norm of dCost/dtheta over horizons of H steps from t = 0", epilog=ex,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("config", help=f"training config (e.g. {CONFIG})")
    g.add_argument("--horizons", default="10,50,200,1500", help="comma-separated H (control steps)")
    g.add_argument("--policy", default=None, metavar="FILE", help="a policy file (policy.pt) to measure at "
                   "(default: the config's initial policy)")
    g.add_argument("--ships", type=int, default=None, help="ships (default: apg.ships)")
    g.add_argument("--output-init", type=float, default=None,
                   help="scale of the initial output weights (default: apg.output_init)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a key (default: none)")
    g.add_argument("--out", default=None, metavar="FILE", help="also write the table as JSON (default: print only)")


def cmd_apg(args) -> int:
    """``acship apg train`` or ``acship apg gradients``."""
    if args.apg_command == "train":
        return _train(args)
    return _gradients(args)


def _train(args) -> int:
    from ..apg.train import train

    if args.iterations is not None and args.iterations < 1:
        raise ConfigError(f"--iterations: expected an integer >= 1, got {args.iterations}")

    def progress(line: str) -> None:
        print(f"acship apg: {line}", file=sys.stderr, flush=True)

    s = train(args.config, args.out, args.iterations, args.set, args.seed, args.resume, args.force,
              progress=None if args.no_progress else progress)
    f, last = s["first"], s["last"]
    print(f"acship apg train: {s['iterations']} iteration(s) of {s['ships']} ship(s), H = {s['horizon']}, "
          f"{s['wall_s']:.1f} s -> {s['out']}")
    print(f"  cost {f['cost']:.5g} -> {last['cost']:.5g}; RMSE position {f['rmse_pos']:.4g} -> "
          f"{last['rmse_pos']:.4g} m (first -> last iteration)")
    print(f"  evaluate: acship simulate {s['out']}/policy.toml --out {s['out']}/eval --batch 32")
    return 0


def _gradients(args) -> int:
    from ..apg.gradients import gradient_norms
    from ..io.atomic import atomic_write_json

    try:
        horizons = [int(x) for x in args.horizons.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--horizons: expected comma-separated integers, got {args.horizons!r}") from None
    if not horizons:
        raise ConfigError("--horizons: give at least one horizon")
    rows = gradient_norms(args.config, horizons, args.set, policy_file=args.policy, ships=args.ships,
                          output_init=args.output_init)
    print(f"{'H':>6} {'|dJ/dtheta|':>14} {'J':>12} {'wall s':>8}")
    for r in rows:
        print(f"{r['horizon']:>6} {r['grad_norm']:>14.5g} {r['cost']:>12.5g} {r['wall_s']:>8.2f}")
    if args.out:
        atomic_write_json(args.out, rows)
        print(f"acship apg gradients: wrote {args.out}")
    return 0
