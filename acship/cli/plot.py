"""``acship plot RUN``: the standard figures of a saved run folder (thin: the work is in
:mod:`acship.viz.runplots`)."""

from __future__ import annotations

from ..viz.runplots import parse_formats, plot_run


def cmd_plot(args) -> int:
    made = plot_run(args.run, args.out, args.ships, parse_formats(args.format))
    where = made[0][2].parent if made else args.out
    print(f"acship plot: {len(made)} figure(s) of {args.run} -> {where}")
    for name, caption, path in made:
        print(f"  {path.name}: {caption}")
    return 0
