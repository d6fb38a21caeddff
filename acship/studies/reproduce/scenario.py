"""``acship reproduce --scenario NAME``: the paper's comparison on a named scenario (docs/SCENARIOS.md).

A scenario is a packaged preset (``acship/config/presets/<name>.toml``) that sets the world around the
ship: the actuators (``[actuators]``), the sea (``[sea]``), and the case's path and disturbance.  On it
the study runs, with one seed and N ships (common random numbers: ship b meets the same noise and sea
under every controller, D8, so every comparison is paired):

- ``tdc``: the paper's TDC of the scenario's case (``<case>_tdc``'s ``[controller]``, D12-D16);
- ``actdc``: the paper's AC-TDC of the case (``<case>_actdc``'s ``[controller]``, eq. 23, D17-D29);
- ``tuned_tdc``: the learning study's grid-tuned TDC (``research/learning/best_tdc_<case>.toml``);
- ``tdc_applied``: the paper's TDC with D16's `applied` recursion, which hears of the actuators'
  shortfall through ``controller.applied`` (the anti-windup the actuator layer makes possible);

each twice: under the scenario's actuators and, as the reference, with ideal actuation
(``actuators.kind = "ideal"``; the scenario's sea stays).  Per run and ship: the position RMSE after
``metrics.t_after`` (sqrt(rmse_x^2 + rmse_y^2), D31), the heading RMSE, the input total variation
(``tv_after`` of the demand; ``tv_applied_after`` of what the actuators delivered), the share of steps
in saturation (``saturation_after``); per controller the paired difference to the paper's TDC in the same
world with its 95% Student-t interval over ships.  Output: ``scenario.json`` and ``scenario.md`` in
``--out`` (the command and its wall time included); nothing is written when a config is refused.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import time
from pathlib import Path

import numpy as np
import torch

from ...config import load_config
from ...config import preset_path as packaged_preset
from ...config.load import validate_config
from ...config.schema import ActuatorsConfig
from ...engine.metrics import summarize
from ...errors import ConfigError, OutputExists

#: scenario name -> the case whose controllers it runs
SCENARIOS = {"case1_cs2act": "case1", "case2_cs2act": "case2", "seastate_cs2act": "case1"}
CONTROLLERS = ("tdc", "actdc", "tuned_tdc", "tdc_applied")
LABELS = {"tdc": "paper TDC", "actdc": "paper AC-TDC", "tuned_tdc": "grid-tuned TDC",
          "tdc_applied": "paper TDC, D16 `applied`"}
WORLDS = ("actuators", "ideal")
RESEARCH = Path(__file__).resolve().parents[3] / "research" / "learning"


def scenario_name(name: str) -> str:
    """The scenario's preset name (``case1-cs2act`` and ``case1_cs2act`` alike); one line naming the allowed."""
    key = name.replace("-", "_")
    if key not in SCENARIOS:
        raise ConfigError(f"--scenario: {name!r} is not a scenario; allowed: {', '.join(SCENARIOS)}")
    return key


def _controller(case: str, which: str):
    """The ``[controller]`` section of ``which`` for ``case`` (a ControllerConfig)."""
    if which in ("tdc", "tdc_applied"):
        c = load_config(packaged_preset(f"{case}_tdc")).controller
        return dataclasses.replace(c, tde_recursion="applied") if which == "tdc_applied" else c
    if which == "actdc":
        return load_config(packaged_preset(f"{case}_actdc")).controller
    path = RESEARCH / f"best_tdc_{case}.toml"
    if not path.is_file():
        raise ConfigError(f"--scenario: the grid-tuned TDC {str(path)!r} does not exist (it is part of the "
                          "repository's research/learning/, not of an installed package)")
    return load_config(path).controller


def plan(name: str, ships: int, seed: int, duration: float | None = None, overrides=()) -> list[dict]:
    """The runs of scenario ``name``: {'controller', 'world', 'config'} per controller and world, each
    config validated (a ConfigError before anything is written); ``overrides``: ``--set``-style settings
    applied to the scenario's preset."""
    key = scenario_name(name)
    case = SCENARIOS[key]
    sets = [f"batch={ships}", f"seed={seed}", "record.trajectories=false"]
    if duration is not None:
        sets.append(f"sim.duration={duration}")
    sets += list(overrides)
    base = load_config(packaged_preset(key), sets)
    runs = []
    for ctrl in CONTROLLERS:
        cc = _controller(case, ctrl)
        for world in WORLDS:
            cfg = dataclasses.replace(base, controller=cc, name=f"{key}_{ctrl}_{world}")
            if world == "ideal":
                cfg = dataclasses.replace(cfg, actuators=ActuatorsConfig())
            runs.append({"controller": ctrl, "world": world, "config": validate_config(cfg)})
    return runs


def _per_ship(res) -> dict:
    """(B,) float64 arrays of the study's metrics from a RunResult."""
    p = res.per_ship
    nan = np.full(len(p["rmse_x_after"]), np.nan)
    return {"rmse_pos_after": np.sqrt(np.asarray(p["rmse_x_after"]) ** 2 + np.asarray(p["rmse_y_after"]) ** 2),
            "rmse_psi_after": np.asarray(p["rmse_psi_after"], dtype=np.float64),
            "tv_after": np.asarray(p["tv_after"], dtype=np.float64),
            "tv_applied_after": np.asarray(p.get("tv_applied_after", p["tv_after"]), dtype=np.float64),
            "saturation_after": np.asarray(p.get("saturation_after", nan * 0), dtype=np.float64),
            "effort_after": np.asarray(p["effort_after"], dtype=np.float64)}


def run_scenario(name: str, out: str | Path, ships: int = 16, seed: int = 0, duration: float | None = None,
                 force: bool = False, command: str = "", progress: bool = False, overrides=()) -> dict:
    """Run scenario ``name`` (module docstring) and write ``scenario.json`` and ``scenario.md`` into ``out``."""
    from ...engine.runner import simulate

    if isinstance(ships, bool) or not isinstance(ships, int) or ships < 2:
        raise ConfigError(f"--ships: needs an integer >= 2 (a 95% interval over ships needs two), got {ships!r}")
    runs = plan(name, ships, seed, duration, overrides)
    out = Path(out)
    if (out / "scenario.json").exists() and not force:
        raise OutputExists(f"--out {str(out)!r} already holds a scenario study; pass --force to overwrite it")
    t0 = time.perf_counter()
    results = {}
    for r in runs:
        t = time.perf_counter()
        res = simulate(r["config"], progress=progress)
        results[(r["controller"], r["world"])] = {"per_ship": _per_ship(res), "wall_s": time.perf_counter() - t,
                                                   "diverged": len(res.diverged)}
    wall = time.perf_counter() - t0
    cfg = runs[0]["config"]
    facts = {"scenario": scenario_name(name), "case": SCENARIOS[scenario_name(name)], "ships": ships, "seed": seed,
             "duration_s": cfg.sim.duration, "t_after_s": cfg.metrics.t_after, "command": command, "wall_s": wall,
             "platform": f"{platform.machine()} {platform.system()}, torch {torch.__version__}",
             "actuators": {"kind": cfg.actuators.kind, "params": cfg.actuators.params},
             "sea": {"kind": cfg.sea.kind, "params": cfg.sea.params}, "rows": table_rows(results)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.json").write_text(json.dumps(facts, indent=2, default=float) + "\n")
    (out / "scenario.md").write_text(markdown(facts))
    return facts


def table_rows(results: dict) -> list[dict]:
    """One row per controller and world: each metric's mean and 95% interval, and the paired difference of
    the position RMSE to the paper's TDC in the same world (per ship, then summarised)."""
    rows = []
    for world in WORLDS:
        ref = results[("tdc", world)]["per_ship"]["rmse_pos_after"]
        for ctrl in CONTROLLERS:
            r = results[(ctrl, world)]
            ps = r["per_ship"]
            row = {"controller": ctrl, "label": LABELS[ctrl], "world": world, "diverged": r["diverged"],
                   "wall_s": r["wall_s"]}
            for k, v in ps.items():
                row[k] = summarize(v)
            row["d_rmse_pos_after"] = summarize(ps["rmse_pos_after"] - ref)
            rows.append(row)
    return rows


def _ci(s: dict, digits: int = 3) -> str:
    if not math.isfinite(s["mean"]):
        return "n/a"
    if not math.isfinite(s["ci_low"]):
        return f"{s['mean']:.{digits}g}"
    return f"{s['mean']:.{digits}g} [{s['ci_low']:.{digits}g}, {s['ci_high']:.{digits}g}]"


def markdown(facts: dict) -> str:
    """The scenario's table as markdown (docs/SCENARIOS.md takes it as written)."""
    lines = [f"### `{facts['scenario']}` (case {facts['case'][-1]} controllers)", "",
             f"{facts['ships']} ships, seed {facts['seed']}, {facts['duration_s']:g} s, metrics after "
             f"t = {facts['t_after_s']:g} s; actuators `{facts['actuators']['kind']}`, sea `{facts['sea']['kind']}`. "
             f"Command: `{facts['command']}` ({facts['wall_s']:.0f} s, {facts['platform']}).", "",
             "| controller | actuation | position RMSE (m) | vs paper TDC (m, paired) | heading RMSE (rad) | "
             "input TV demanded | input TV applied | time saturated | diverged |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in facts["rows"]:
        world = "CyberShip II's" if r["world"] == "actuators" else "ideal"
        d = "-" if r["controller"] == "tdc" else _ci(r["d_rmse_pos_after"])
        sat = r["saturation_after"]
        sat_s = "0" if r["world"] == "ideal" else f"{100 * sat['mean']:.1f} %"
        lines.append(f"| {r['label']} | {world} | {_ci(r['rmse_pos_after'])} | {d} | {_ci(r['rmse_psi_after'])} | "
                     f"{r['tv_after']['mean']:.4g} | {r['tv_applied_after']['mean']:.4g} | {sat_s} | "
                     f"{r['diverged']} |")
    return "\n".join(lines) + "\n"
