"""``acship plot RUN``: the standard figures of a saved run folder (thin: the work is in
:mod:`acship.viz.runplots`)."""

from __future__ import annotations

from ..viz.runplots import parse_formats, plot_run


def load_cli_plugins(args) -> None:
    """The --plugin files and modules, imported before a saved run is read (its own plugins are
    found relative to the run folder; these stand in where the run was moved without them)."""
    from ..config.plugins import load_plugins, resolve_plugin

    load_plugins([resolve_plugin(p) for p in getattr(args, "plugin", None) or []])


def cmd_plot(args) -> int:
    """``acship plot``: the figures of a saved run; exit status."""
    load_cli_plugins(args)
    made = plot_run(args.run, args.out, args.ships, parse_formats(args.format))
    where = made[0][2].parent if made else args.out
    print(f"acship plot: {len(made)} figure(s) of {args.run} -> {where}")
    for name, caption, path in made:
        print(f"  {path.name}: {caption}")
    return 0
