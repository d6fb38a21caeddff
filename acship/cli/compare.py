"""``acship compare RUN_A RUN_B [...]``: a paired table and overlay figures of saved runs (thin: the
work is in :mod:`acship.analysis.compare`)."""

from __future__ import annotations

from pathlib import Path

from ..analysis.compare import MAIN_METRICS, compare_runs, default_out, markdown_table, write_comparison
from ..viz.runplots import parse_formats


def cmd_compare(args) -> int:
    """``acship compare``: compare saved runs and write the tables and figures; exit status."""
    from .plot import load_cli_plugins

    load_cli_plugins(args)
    formats = parse_formats(args.format)
    comp = compare_runs(args.runs, unpaired=args.unpaired)
    out = Path(args.out) if args.out else default_out(args.runs)
    from ..engine.folders import check_out
    from ..errors import ConfigError
    from ..io.atomic import run_kind

    check_out(out)
    kind = run_kind(out)
    if kind is not None:   # a comparison's files beside a run's would read as part of that run
        raise ConfigError(f"--out {str(out)!r} holds a {kind} run; a comparison goes into a folder of its own")
    files = write_comparison(comp, out, formats, figures=not args.no_figures)
    print(f"acship compare: {' against '.join(comp.labels)}")
    print(comp.statement)
    print()
    print(markdown_table(comp, MAIN_METRICS), end="")
    print(f"\nacship compare: {len(files)} file(s) -> {out} (compare.md, compare.csv"
          + (", figures/)" if not args.no_figures else ")"))
    return 0
