"""``acship simulate CONFIG --out DIR``: one batched closed-loop run written to a folder."""

from __future__ import annotations

import sys

from ..config import load_config
from ..engine.folders import run_to_folder
from .summary import rmse_lines


def config_from_args(args):
    """The checked run config the command-line arguments name (file, --set, --plugin, --batch, --seed, --device)."""
    return load_config(args.config, args.set, plugins=args.plugin, batch=args.batch, seed=args.seed,
                       device=args.device)


def cmd_simulate(args) -> int:
    """``acship simulate``: one episode to a run folder, with a summary line; exit status."""
    cfg = config_from_args(args)
    result = run_to_folder(cfg, args.out, args.force, progress=not args.no_progress)
    out = args.out
    agg = result.aggregate
    print(f"acship simulate: {cfg.batch} ship(s), {cfg.steps} steps ({cfg.sim.duration:g} s at dt {cfg.sim.dt:g} s) "
          f"in {result.wall_time:.2f} s -> {out}")
    for line in rmse_lines(agg, cfg.metrics.t_after):
        print(line)
    print(f"  figures: acship plot {out}")
    if result.diverged:
        print(f"  {len(result.diverged)} ship(s) diverged (see metrics.json)", file=sys.stderr)
    return 0
