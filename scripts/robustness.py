#!/usr/bin/env python3
"""The measurement-robustness study, one command (thin: the work is in acship.studies.robustness.study).

    .venv/bin/python scripts/robustness.py [--spec research/robustness/study.toml] [--out research/robustness]
                                           [--ships N] [--quick]

Writes results.csv, results.md, rmse_vs_noise.png, paired_change.png and timings.json under --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from acship.config import ConfigError  # noqa: E402
from acship.studies.robustness import study as rb  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "research" / "robustness" / "study.toml"))
    ap.add_argument("--out", default=str(ROOT / "research" / "robustness"))
    ap.add_argument("--ships", type=int, default=None, help="ships per noise level (overrides the spec)")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--device", choices=("cpu", "cuda"), default=None)
    ap.add_argument("--quick", action="store_true",
                    help="3 ships, 3 s episodes (metrics after 1 s): a smoke run of the same code")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--replot", action="store_true", help="redraw the table and figure from --out/results.csv")
    args = ap.parse_args(argv)
    if args.replot:
        out = Path(args.out)
        rows = rb.read_csv(out / "results.csv")
        (out / "results.md").write_text(rb.markdown_table(rows))
        rb.plot(rows, out / "rmse_vs_noise.png")
        rb.plot_paired(rows, out / "paired_change.png")
        return 0
    try:
        spec = rb.StudySpec.load(args.spec)
        if args.ships is not None:
            spec.ships = args.ships
        if args.seed is not None:
            spec.seed = args.seed
        if args.quick:
            spec.ships, spec.set = 3, [*spec.set, "sim.duration=3.0", "metrics.t_after=1.0"]
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        rows, timings, total = rb.run_study(spec, args.device, args.progress)
    except ConfigError as exc:
        print(f"robustness: {exc}", file=sys.stderr)
        return 2
    rb.write_csv(rows, out / "results.csv")
    (out / "results.md").write_text(rb.markdown_table(rows))
    rb.plot(rows, out / "rmse_vs_noise.png")
    rb.plot_paired(rows, out / "paired_change.png")
    (out / "timings.json").write_text(json.dumps({"runs": timings, "total_s": total,
                                                  "ships_per_level": spec.ships}, indent=1))
    print(f"robustness: {len(rows)} rows in {total:.0f} s -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
