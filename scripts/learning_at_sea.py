"""The learning-at-sea study (research/learning_at_sea/README.md) in one command.

    python scripts/learning_at_sea.py --quick --out /tmp/las-quick   every path once at toy budgets; no verdict
    python scripts/learning_at_sea.py --full --out /tmp/las          the study at research/learning_at_sea/study.toml's
                                                                     budgets (rerun-safe: finished runs are kept)
    python scripts/learning_at_sea.py --plan core --out /tmp/las     the core plan ([mode.core]): what compute allows
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "research" / "learning_at_sea"))
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    """Run the study at the chosen size and print what ran (and, in full mode only, the verdict)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size = ap.add_mutually_exclusive_group(required=True)
    size.add_argument("--quick", action="store_true", help="toy budgets, every path once (CI); no verdict")
    size.add_argument("--full", action="store_true", help="the study's budgets (study.toml [mode.full])")
    size.add_argument("--plan", metavar="NAME",
                      help="a named plan of study.toml ([mode.NAME], e.g. 'core': the learners and budgets that fit "
                           "the compute measured, research/learning_at_sea/README.md)")
    ap.add_argument("--out", required=True, help="output folder (runs, tables.md, summary.json)")
    ap.add_argument("--baseline-only", action="store_true",
                    help="run step 1 alone (the classical controllers on every scenario); no verdict")
    ap.add_argument("--learners", nargs="+", help="train only these learners (a partial run; no verdict)")
    ap.add_argument("--scenarios", nargs="+", help="train only on these scenarios (a partial run; no verdict)")
    ap.add_argument("--seeds", nargs="+", type=int, help="only these training seeds (a partial run; no verdict)")
    ap.add_argument("--dr", nargs="+", metavar="off|on",
                    help="only without (off) or with (on) domain randomisation (a partial run; no verdict)")
    ap.add_argument("--publish", action="store_true",
                    help="copy the run's tables, per-ship values, compute and environment into "
                         "research/learning_at_sea/results/")
    ap.add_argument("--evaluate-all", action="store_true",
                    help="evaluate every run on every scenario, also after it is resolved behind on one "
                         "(decide_early stops there); the same verdict, whole tables")
    ap.add_argument("--train-only", action="store_true",
                    help="train the planned runs and evaluate nothing (a partial run; no verdict)")
    args = ap.parse_args(argv)
    import study

    name = "quick" if args.quick else "full" if args.full else args.plan
    bad = [x for x in args.dr or [] if x not in ("off", "on")]
    if bad:
        print(f"learning_at_sea: --dr: {bad[0]!r} is not off (without domain randomisation) or on (with)",
              file=sys.stderr)
        return 2
    try:
        summary = study.run(name, Path(args.out), baseline_only=args.baseline_only, learners=args.learners,
                            train_scenarios=args.scenarios, seeds=args.seeds, train_only=args.train_only,
                            dr=None if args.dr is None else [x == "on" for x in args.dr],
                            evaluate_all=args.evaluate_all)
    except SystemExit as exc:        # a bad plan, learner, scenario or seed: its one line, exit 2
        if not isinstance(exc.code, str):
            raise
        print(f"learning_at_sea: {exc.code}", file=sys.stderr)
        return 2
    print(f"learning at sea ({summary['mode']}): {len(summary['training_runs'])} training runs for "
          f"{len(summary['trained'])} planned, {summary['wall_s']:.1f} s; tables: {summary.get('tables', 'none')}")
    if args.publish:
        for f in study.publish(Path(args.out)):
            print(f"published {f.relative_to(ROOT)}")
    if "verdict" in summary:
        print(json.dumps(summary["verdict"], indent=1))
        print(summary["verdict_text"])
    else:
        print("no verdict: " + ("quick mode (toy budgets exercise the paths; they answer nothing)" if args.quick
                                else "a partial run"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
