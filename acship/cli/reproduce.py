"""``acship reproduce``: the paper's two case studies, TDC against AC-TDC (thin: the work is in
:mod:`acship.studies.reproduce.study`)."""

from __future__ import annotations

import shlex
from pathlib import Path

from ..studies.reproduce.study import reproduce


def command_line(args) -> str:
    """The command as a user would retype it (for the report)."""
    parts = ["acship", "reproduce", "--out", shlex.quote(str(args.out))]
    if args.ships is not None:
        parts += ["--ships", str(args.ships)]
    if args.seed != 0:
        parts += ["--seed", str(args.seed)]
    if args.device != "cpu":
        parts += ["--device", args.device]
    parts += ["--quick"] if args.quick else []
    return " ".join(parts)


def cmd_scenario(args) -> int:
    """``--scenario NAME``: :func:`acship.studies.reproduce.scenario.run_scenario`."""
    from ..studies.reproduce.scenario import run_scenario

    ships = args.ships if args.ships is not None else (4 if args.quick else 16)
    cmd = ["acship", "reproduce", "--scenario", args.scenario, "--out", shlex.quote(str(args.out)),
           "--ships", str(ships)]
    cmd += (["--seed", str(args.seed)] if args.seed else []) + (["--quick"] if args.quick else [])
    facts = run_scenario(args.scenario, args.out, ships=ships, seed=args.seed, duration=12.0 if args.quick else None,
                         force=args.force, command=" ".join(cmd), progress=False)
    print(f"acship reproduce --scenario {facts['scenario']}: {ships} ships x {len(facts['rows'])} runs in "
          f"{facts['wall_s']:.1f} s -> {Path(args.out) / 'scenario.md'}")
    return 0


def cmd_reproduce(args) -> int:
    if getattr(args, "scenario", None):
        return cmd_scenario(args)
    facts = reproduce(args.out, ships=args.ships, seed=args.seed, device=args.device, quick=args.quick,
                      force=args.force, progress=not args.no_progress, command=command_line(args),
                      resume=getattr(args, "resume", False))
    plan = facts["plan"]
    kind = " (--quick: a smoke test; its numbers are not results)" if plan["quick"] else ""
    print(f"acship reproduce{kind}: {plan['ships']} ships x 2 cases x 2 controllers in {plan['wall_total_s']:.1f} s "
          f"-> {Path(args.out) / 'report.md'}")
    for c in facts["claims"]:
        print(f"  {c['case']} ({c['where']}): {c['verdict']}")
    return 0
