"""``acship rl ...``.  Thin: parse, call :func:`acship.rl.train.train`, print.

Light at import: building this parser needs only argparse and acship.config; the training code
(acship.rl.train, with stable-baselines3) is imported only when ``acship rl train`` runs.  Bad
input exits 2 with one line on stderr naming the field
(acship.cli.main prints the ConfigError), and writes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config import ConfigError
from .training_flags import training_flags


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``rl`` subcommand (``acship rl train``) to ``subparsers``; returns its parser."""
    examples = ("examples:\n"
                "  acship rl train research/learning/rl_case1.toml --algo ppo --mode residual --steps 100000 "
                "--out runs/ppo1\n"
                "  acship rl train research/learning/rl_case2.toml --algo sac --steps 20000 --out runs/sac2\n"
                "  acship simulate runs/ppo1/policy.toml --out runs/ppo1/eval     (the trained policy as a controller)")
    p = subparsers.add_parser("rl", help="reinforcement-learning baselines: SB3 PPO / SAC on the batched "
                              "ships (docs/RL.md)", epilog=examples,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sp = p.add_subparsers(dest="rl_command", required=True)
    t = sp.add_parser("train", help="train a PPO or SAC policy (residual on TDC, or direct)", epilog=examples,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    t.add_argument("config", help="learning config: a run config with an [rl] table "
                   "(e.g. research/learning/rl_case1.toml)")
    t.add_argument("--algo", default=None, help="'ppo' or 'sac' (default: rl.algo)")
    t.add_argument("--mode", default=None, help="'residual' or 'direct' (default: rl.env.mode)")
    t.add_argument("--steps", type=int, default=None, help="environment steps, all ships together "
                   "(default: rl.<algo>.n_timesteps)")
    t.add_argument("--envs", type=int, default=None, help="ships stepped together, B (default: rl.<algo>.n_envs)")
    t.add_argument("--out", required=True, help="output folder (required)")
    t.add_argument("--resume", default=None, metavar="CKPT", help="continue from an SB3 checkpoint (.zip) "
                   "(default: start afresh)")
    training_flags(t, "the model and of the ships (ship i: seed + i; default: the config's seed)",
                   "--set rl.ppo.n_steps=256 or --set sim.duration=5", "write into an output folder that holds a run")
    return p


def cmd_rl(args) -> int:
    """``acship rl train``: train an SB3 policy on the batched ships; exit status."""
    try:
        from ..rl.train import train
    except ImportError as exc:
        raise ConfigError(f"needs the rl extra (pip install 'acship[rl]'): {exc}") from None
    s = train(args.config, args.out, algo=args.algo, mode=args.mode, steps=args.steps, envs=args.envs,
              seed=args.seed, resume=args.resume, overrides=args.set, force=args.force,
              progress=not args.no_progress)
    print(f"acship rl train: {s['algo']} {s['mode']}, {s['timesteps']} steps on {s['n_envs']} ship(s), "
          f"{s['episodes']} episode(s) finished, {s['wall_time_s']:.1f} s -> {s['out']}")
    if s["episodes"]:
        print(f"  last episodes: RMSE position {s['last_rmse_pos']:.4g} m")
    for pol in s["policies"]:                       # policy.toml, or policy_part<i>.toml of a mixed run
        tail = Path(pol).stem[len("policy"):]
        print(f"  evaluate: acship simulate {pol} --out {s['out']}/eval{tail}")
    return 0
