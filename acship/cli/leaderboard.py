"""``acship leaderboard SCENARIOS --out DIR``: thin; the scoring is acship.leaderboard."""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from ..errors import ConfigError

ENTRIES = "research/leaderboard/entries.toml"
#: what leaderboard.json keeps of each table row
ROW_KEYS = ("name", "kind", "rank", "rank_pos", "tuned", "status", "tuned_on", "diverged", "summary", "diff_to_best",
            "diff_pos_to_best", "wall_s")


def add_parser(sp, sub, examples, plugin, quiet) -> None:
    """The ``leaderboard`` sub-command's parser."""
    p = sub(sp, "leaderboard", "every entry at its tuned parameters on named scenarios, held-out ships, "
            "paired tables and a resolved-only rank (docs/leaderboard.md)",
            examples("acship leaderboard case1 case2 --out runs/leaderboard",
                     "acship leaderboard research/leaderboard/scenarios/*.toml --out research/leaderboard/results",
                     "acship leaderboard case1 --only tdc-paper,pid-tuned --ships 8 --out runs/lb_small"))
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO",
                   help="scenario names (research/leaderboard/scenarios/NAME.toml) or TOML files")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (required)")
    p.add_argument("--entries", default=ENTRIES, help="the controllers compared ([[entry]] tables)")
    p.add_argument("--only", default=None, help="comma-separated entry names (default: every entry)")
    p.add_argument("--ships", type=int, default=32, help="held-out ships per run (seed 1000)")
    p.add_argument("--jobs", type=int, default=1, help="runs (scenario x entry) at once, each in a worker "
                   "process (default: 1, one after another; the tables are the same, the solve times are "
                   "measured under the shared load)")
    p.add_argument("--force", action="store_true", help="replace a folder that holds a leaderboard "
                   "(default: refuse)")
    quiet(p)


def _say(line: str) -> None:
    print(f"leaderboard: {line}", file=sys.stderr, flush=True)


def _boards(scenarios, entries, ships: int, jobs: int, say):
    """Yield (scenario, board, wall time) in the scenarios' order, each board over the entries that run on
    its scenario (:meth:`acship.leaderboard.spec.Entry.runs_on`).  ``jobs`` = 1: one run after another;
    else every (scenario, entry) run is a task for ``jobs`` worker processes (spawned: each imports acship
    and the entries' plugins afresh), ranked per scenario once its runs are in; the wall time of a
    scenario is then the sum of its runs' wall times."""
    from ..leaderboard.board import rank, score_entry

    if jobs == 1:
        for s in scenarios:
            t0 = time.perf_counter()
            board = rank({e.name: score_entry(s, e, ships, say) for e in entries if e.runs_on(s)})
            yield s, board, time.perf_counter() - t0
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    n = min(jobs, sum(e.runs_on(s) for s in scenarios for e in entries))
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {(s.name, e.name): pool.submit(score_entry, s, e, ships, _say if say else None)
                   for s in scenarios for e in entries if e.runs_on(s)}
        for s in scenarios:
            runs = {e.name: futures[(s.name, e.name)].result() for e in entries if e.runs_on(s)}
            yield s, rank(runs), sum(r["wall_s"] for r in runs.values())


def cmd_leaderboard(args) -> int:
    """``acship leaderboard``: score every entry on the scenarios and write the board; exit status."""
    from ..leaderboard.board import build_config, figure, markdown, per_ship_csv
    from ..leaderboard.spec import load_entries, load_scenario

    if args.jobs < 1:
        raise ConfigError(f"--jobs: expected an integer >= 1, got {args.jobs}")
    if args.ships < 2:
        raise ConfigError(f"--ships: expected an integer >= 2 (an interval needs two ships), got {args.ships}")
    scenarios = [load_scenario(s) for s in args.scenarios]
    entries = load_entries(args.entries)
    if args.only:
        want = [x.strip() for x in args.only.split(",") if x.strip()]
        names = [e.name for e in entries]
        for w in want:
            if w not in names:
                raise ConfigError(f"--only: no entry {w!r} in {args.entries}; entries: {', '.join(names)}")
        entries = [e for e in entries if e.name in want]
    for s in scenarios:       # every config is built (and checked) before anything runs or is written
        if not any(e.runs_on(s) for e in entries):
            raise ConfigError(f"scenario {s.name!r}: no entry of {args.entries} runs on it (their scenarios lists)")
        for e in entries:
            if e.runs_on(s):
                build_config(s, e, args.ships)
    out = Path(args.out)
    if out.exists() and (out / "leaderboard.json").exists() and not args.force:
        raise ConfigError(f"--out {str(out)!r} holds a leaderboard; pass --force to replace it")
    tmp = out.with_name(f".{out.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    say = (lambda m: print(f"leaderboard: {m}", file=sys.stderr)) if not args.no_progress else None
    t0 = time.perf_counter()
    md, summary = [], {}
    for s, board, ws in _boards(scenarios, entries, args.ships, args.jobs, say):
        d = tmp / s.name
        d.mkdir()
        not_run = [e.name for e in entries if not e.runs_on(s)]
        table = markdown(s, board, args.ships, not_run)
        (d / "table.md").write_text(table)
        (d / "per_ship.csv").write_text(per_ship_csv(board))
        figure(s, board, d / "figure.png")
        md.append(table + f"\n![{s.name}]({s.name}/figure.png)\n")
        summary[s.name] = {"best": board["best"], "wall_s": ws, "not_run": not_run,
                           "rows": [{k: r[k] for k in ROW_KEYS} for r in board["rows"]]}
    wall = time.perf_counter() - t0
    cmd = "acship leaderboard " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["leaderboard"] else ""
    head = (f"# Leaderboard\n\nCommand: `{cmd}`\n\nCompute: {wall:.0f} s for {len(scenarios)} scenarios x "
            f"{len(entries)} entries x {args.ships} ships.\n\n")
    (tmp / "leaderboard.md").write_text(head + "\n".join(md))
    (tmp / "leaderboard.json").write_text(json.dumps({"command": cmd, "wall_s": wall, "ships": args.ships,
                                                      "scenarios": summary}, indent=1, default=float) + "\n")
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    print(f"leaderboard: wrote {out / 'leaderboard.md'} ({wall:.0f} s)")
    return 0
