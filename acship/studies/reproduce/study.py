"""``acship reproduce``: the paper's two case studies, TDC against AC-TDC.

For case 1 (Sect. 4: circle path, two-stage stochastic disturbance) and case 2
(Sect. 5: sine path, deterministic plus stochastic disturbance, mistuned
Mbar) it runs the TDC and the AC-TDC preset as batched runs of N ships with
one seed.  The disturbance noise depends only on (seed, episode, ship) (D8,
acship/seeding.py), so ship b sees the same noise under both controllers:
common random numbers, and the comparison is paired.

Each run goes through ``acship simulate``'s own code (config loading, the
TensorBoard logger when ``log.tensorboard`` is set, the runner, write_run),
so a reproduced run is exactly the run that ``acship simulate PRESET --batch
N --seed S`` writes.  Then the figures (acship/plots.py) and the table and
report (acship/report.py) are made from the saved folders.

Layout of ``--out``::

    case1/tdc/  case1/actdc/ (+ tensorboard/)  case1/figures/*.png|pdf
    case2/...   metrics.csv  metrics.md  report.md  reproduce.json

``--quick`` changes only the sizes: QUICK_SHIPS ships and, when
QUICK_DURATION is set, ``sim.duration`` (one ``--set``-style override, listed
in the report); the code path is the default run's.

``--resume`` keeps every run folder that is whole (its config.toml,
written last, exists) and holds the planned config, reruns the others, and then
makes the figures and the report from the saved folders, so an interrupted
reproduction ends where an uninterrupted one ends.
"""

from __future__ import annotations

import platform
import shlex
import sys
import time
from pathlib import Path

import torch

from ..._version import environment
from ...config import load_config
from ...config import preset_path as packaged_preset
from ...errors import ConfigError, OutputExists
from ...io.atomic import atomic_write_json, holds_run, out_lock, removed_if_left_empty, run_kind
from ...viz.figures import representative_ship  # noqa: F401  (re-exported: the tests' and scripts' name)

CASES = ("case1", "case2")
CONTROLLERS = ("tdc", "actdc")
DEFAULT_SHIPS = 32
QUICK_SHIPS = 4
#: sim.duration (s) of a --quick run (None would keep the presets' 30 s, D10).  12 s keeps the
#: t >= 5 s metric window, case 1's first stochastic stage and two of case 2's deterministic
#: windows, and brings the whole quick run (AC-TDC included) under a minute on 2 cores.
QUICK_DURATION: float | None = 12.0
#: overrides every run gets: TensorBoard events, so that `tensorboard --logdir OUT` overlays TDC and AC-TDC
#: under the same tags.
RUN_OVERRIDES = ("log.tensorboard=true",)


def preset_path(case: str, ctrl: str) -> Path:
    """The packaged preset of a case and controller (package data, found from any directory)."""
    return packaged_preset(f"{case}_{ctrl}")


def plan_runs(ships: int, seed: int, device: str, quick: bool) -> list[dict]:
    """The four runs: preset, overrides, ships and seed (identical seed for both controllers)."""
    runs = []
    for case in CASES:
        for ctrl in CONTROLLERS:
            ov = []
            if quick and QUICK_DURATION is not None:
                ov.append(f"sim.duration={QUICK_DURATION}")
            ov.extend(RUN_OVERRIDES)
            runs.append({"case": case, "controller": ctrl, "preset": preset_path(case, ctrl), "overrides": ov,
                         "ships": ships, "seed": seed, "device": device})
    return runs


def planned_config(run: dict):
    """The checked config of one planned run (preset, overrides, ships, seed, device)."""
    return load_config(run["preset"], list(run["overrides"]), batch=run["ships"], seed=run["seed"],
                       device=run["device"])


def execute(run: dict, folder: Path, force: bool, progress: bool) -> float:
    """One run written like ``acship simulate`` writes it (shared wiring); wall time in s.
    With ``force`` the folder's old run (TensorBoard events included) is cleared first."""
    from ...engine.folders import run_to_folder

    cfg = planned_config(run)
    t0 = time.perf_counter()
    run_to_folder(cfg, folder, force, progress)
    return time.perf_counter() - t0


def finished_run(run: dict, folder: Path) -> float | None:
    """The recorded wall time of a whole run folder that holds the planned config, else None."""
    import json

    from ...io.saved import load_config_toml

    try:
        if not (folder / "config.toml").is_file() or load_config_toml(folder / "config.toml") != planned_config(run):
            return None
        return float(json.loads((folder / "metrics.json").read_text())["wall_time_s"])
    except (OSError, ValueError, KeyError):  # unreadable or half-written: run it again
        return None


def existing_outputs(out: Path) -> list[Path]:
    """The report files and run folders a reproduction already wrote under ``out``."""
    found = [out / f for f in ("report.md", "metrics.csv", "metrics.md", "reproduce.json") if (out / f).exists()]
    found += [out / c / k for c in CASES for k in CONTROLLERS if holds_run(out / c / k)]
    return found


def reproduce(out: str | Path, ships: int | None = None, seed: int = 0, device: str = "cpu",
              quick: bool = False, force: bool = False, progress: bool = True, command: str = "",
              resume: bool = False) -> dict:
    """Run the four runs, make the figures and write the report; returns the report's facts.
    ``resume``: keep the whole runs of an interrupted reproduction, run the rest."""
    from ...engine.folders import check_out

    out = check_out(out)
    with out_lock(out):   # held from the check of the folder to the last file written
        return _reproduce_locked(out, ships, seed, device, quick, force, progress, command, resume)


def _reproduce_locked(out, ships, seed, device, quick, force, progress, command, resume) -> dict:
    if ships is None:
        ships = QUICK_SHIPS if quick else DEFAULT_SHIPS
    if isinstance(ships, bool) or not isinstance(ships, int) or ships < 2:
        raise ConfigError(f"--ships: needs an integer >= 2 (a 95% interval over ships needs two), got {ships!r}")
    if seed < 0:
        raise ConfigError(f"--seed: must be >= 0, got {seed}")
    if force and resume:
        raise ConfigError("--resume and --force: pass one (--resume finishes the reproduction in --out, "
                          "--force replaces it)")
    kind = run_kind(out)
    if kind not in (None, "reproduce"):
        raise OutputExists(f"--out {str(out)!r} holds a {kind} run, not a reproduction; choose another folder")
    found = existing_outputs(out)
    if found and not (force or resume):
        raise OutputExists(f"--out {str(out)!r} already holds a reproduction ({found[0]}); pass --resume to "
                           "finish it or --force to overwrite it")
    runs = plan_runs(ships, seed, device, quick)
    from ...engine.build import resolve_device

    resolve_device(device)  # a bad --device (or preset) fails before anything is written
    for run in runs:
        planned_config(run)
    with removed_if_left_empty(out):
        out.mkdir(parents=True, exist_ok=True)
        return _reproduce_into(out, runs, ships, seed, device, quick, force, progress, command, resume)


def _reproduce_into(out, runs, ships, seed, device, quick, force, progress, command, resume) -> dict:
    wall = {}
    t_all = time.perf_counter()
    bar = None
    if progress:
        from ...logs import progress_bar

        bar = progress_bar(total=len(runs), desc="acship reproduce", unit="run")  # plain lines off a terminal
    try:
        for run in runs:
            name = f"{run['case']}/{run['controller']}"
            folder = out / run["case"] / run["controller"]
            kept = finished_run(run, folder) if resume else None
            if kept is not None:
                wall[name] = kept
                if bar is not None:
                    bar.update(1)
                continue
            if bar is not None:
                bar.set_postfix_str(f"{name}, {ships} ships")
            # the runner's per-step bar only on a terminal (in a log file it is noise)
            wall[name] = execute(run, folder, force or (resume and holds_run(folder)),
                                 progress and sys.stderr.isatty())
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()

    plan = {
        "cases": list(CASES), "ships": ships, "seed": seed, "device": device, "quick": quick,
        "quick_duration": QUICK_DURATION if quick else None, "out": str(out),
        "command": command or f"acship reproduce --out {shlex.quote(str(out))}" + (" --quick" if quick else ""),
        "presets": {c: {k: f"acship/config/presets/{c}_{k}.toml" for k in CONTROLLERS} for c in CASES},
        "overrides": {c: {r["controller"]: r["overrides"] for r in runs if r["case"] == c} for c in CASES},
        "wall_s": wall,
        "platform": f"{platform.machine()} {platform.system()}, torch {torch.__version__}, "
                    f"{torch.get_num_threads()} torch threads, device {device}",
        "environment": environment(),
    }
    return report_from_runs(out, plan, t_all)


def report_from_runs(out: str | Path, plan: dict, t_start: float | None = None) -> dict:
    """Figures, metrics.csv/md, report.md and reproduce.json from the saved run folders.

    ``plan`` as :func:`reproduce` builds it (or as ``reproduce.json`` holds it, to redraw a
    finished reproduction); without ``t_start`` the total wall time is the runs' recorded
    times plus this call's."""
    from . import plots, report

    out = Path(out)
    wall = {k: v for k, v in plan["wall_s"].items() if k != "figures"}
    plan["wall_s"] = wall
    if t_start is None:
        t_start = time.perf_counter() - sum(wall.values())
    figures, notes, rep_ships, loaded = {}, {}, {}, {}
    t_fig = time.perf_counter()
    for case in plan["cases"]:
        data = loaded[case] = {c: report.load_run(out / case / c) for c in CONTROLLERS}
        ship = representative_ship(data)
        rep_ships[case] = ship
        made, nts = plots.make_figures(case, data, ship, out / case / "figures")
        figures[case] = [(cap, p.relative_to(out).as_posix()) for _, cap, p in made]
        notes[case] = nts
    summaries = {}
    for case in plan["cases"]:  # the report opens with these
        t_after = loaded[case]["tdc"].cfg.metrics.t_after
        path = plots.plot_summary(case, report.case_table(loaded[case]), t_after, out / case / "figures")
        summaries[case] = path.relative_to(out).as_posix()
    wall["figures"] = time.perf_counter() - t_fig
    plan["representative_ship"] = rep_ships
    plan["wall_total_s"] = time.perf_counter() - t_start
    facts = report.build_report(out, figures, notes, plan, loaded, summaries)
    plan["wall_total_s"] = time.perf_counter() - t_start
    atomic_write_json(out / "reproduce.json", {**plan, "claims": facts["claims"], "figures": figures,
                                               "notes": notes})
    facts["plan"] = plan
    return facts
