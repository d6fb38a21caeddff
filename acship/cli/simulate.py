"""``acship simulate CONFIG --out DIR``: one batched closed-loop run written to a folder."""

from __future__ import annotations

import sys

from ..config import load_config
from ..runs.folders import run_to_folder


def config_from_args(args):
    return load_config(args.config, args.set, plugins=args.plugin, batch=args.batch, seed=args.seed,
                       device=args.device)


def cmd_simulate(args) -> int:
    cfg = config_from_args(args)
    result = run_to_folder(cfg, args.out, args.force, progress=not args.no_progress)
    out = args.out
    agg = result.aggregate
    print(f"acship simulate: {cfg.batch} ship(s), {cfg.steps} steps in {result.wall_time:.2f} s -> {out}")
    for ax in ("x", "y", "psi"):
        m = agg[f"rmse_{ax}_all"]
        print(f"  RMSE {ax}: {m['mean']:.4g} (95% CI {m['ci_low']:.4g} .. {m['ci_high']:.4g})")
    if result.diverged:
        print(f"  {len(result.diverged)} ship(s) diverged (see metrics.json)", file=sys.stderr)
    return 0
