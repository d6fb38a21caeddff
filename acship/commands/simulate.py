"""``acship simulate CONFIG --out DIR``."""

from __future__ import annotations

import sys

from ..config import load_config
from ..outputs import prepare_out, write_run
from ..runner import resolve_device, simulate


def config_from_args(args):
    return load_config(args.config, args.set, batch=args.batch, seed=args.seed, device=args.device)


def run_to_folder(cfg, out, force: bool = False, progress: bool = True):
    """Run a config and write its folder (trajectory, metrics, config, weights, TensorBoard)."""
    resolve_device(cfg.device)  # a bad --device fails before the output folder is made
    out = prepare_out(out, force)
    log = None
    if cfg.log.tensorboard:
        from ..tblog import RunLogger

        log = RunLogger(out / "tensorboard", cfg)
    try:
        result = simulate(cfg, progress=progress, log=log)
    finally:
        if log is not None:
            log.close()
    if log is not None:
        log.final(result)
    write_run(out, result)
    return result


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
