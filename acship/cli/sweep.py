"""``acship sweep``: an ablation grid of batched runs (thin: the work is in :mod:`acship.sweeps.sweep`)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..sweeps.sweep import load_sweep, run_sweep
from ..sweeps.sweep_spec import MAX_CELLS


def cmd_sweep(args) -> int:
    # --set / --ships are read when the CLI defines them (quick or resized runs of a study)
    """``acship sweep``: run (or resume) every cell of a sweep file and write the results; exit status."""
    if getattr(args, "max_cells", 1) < 1:
        from ..errors import ConfigError

        raise ConfigError(f"--max-cells: expected an integer >= 1, got {args.max_cells}")
    sweep = load_sweep(args.sweep, getattr(args, "set", None), getattr(args, "ships", None),
                       getattr(args, "plugin", None), max_cells=getattr(args, "max_cells", MAX_CELLS),
                       progress=not getattr(args, "no_progress", False))
    t0 = time.perf_counter()
    res = run_sweep(sweep, args.out, backend=args.backend, jobs=args.jobs, address=args.address,
                    resume=args.resume, force=args.force, progress=not getattr(args, "no_progress", False))
    n = len(sweep.cells)
    status: dict[str, set] = {}
    for r in res["rows"]:
        if r.get("status") in ("ok", "missing"):
            status.setdefault(r["metric"], set()).add(r["status"])
    never = [m for m, st in status.items() if st == {"missing"}]
    if never:   # a name no run produces is a typo, not a result
        from ..errors import ConfigError

        made = sorted(m for m, st in status.items() if "ok" in st)
        raise ConfigError(f"metrics: {never[0]!r} is produced by no cell of the sweep; produced: "
                          f"{', '.join(made) or 'none'} (or metrics = '*')")
    print(f"acship sweep: {sweep.name}: {n} cell(s) x {sweep.ships} ship(s); ran {res['ran']}, "
          f"kept {res['skipped']}, failed {res['failed']} in {time.perf_counter() - t0:.1f} s "
          f"-> {Path(args.out) / 'results.csv'}")
    if res["failed"]:
        print(f"acship sweep: {res['failed']} cell(s) failed; see {Path(args.out) / 'errors.json'}",
              file=sys.stderr)
        return 1
    return 0
