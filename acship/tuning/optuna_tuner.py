"""One tuning protocol for every controller: Optuna's seeded TPE over the mean cost on tuning ships.

A trial sets the space's keys (:mod:`acship.tuning.space`) on the config, runs ``ships`` tuning
ships (seed ``space.seed``, never the config's evaluation seed) in ``chunks`` batches, and returns
the mean per-ship cost; after each batch the running mean is reported, and Optuna's median pruner
stops a trial that is worse than the median of earlier trials at the same point (a trial in which
a ship diverges is pruned at once: hopeless).  Every controller gets the same budget in
ship-episodes (``budget`` trials of ``ships`` ships).  The study lives in ``OUT/study.db`` (SQLite),
so a run stopped part-way resumes where it was (``--resume``); the tuned config, the trials and the
best trial are written at the end, each file whole (written aside, then moved into place).
"""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

import numpy as np

from ..config import load_config
from ..config.load import apply_overrides, config_from_dict, config_to_dict, config_to_toml
from ..control.base import CONTROLLERS
from ..errors import ConfigError, OutputExists
from ..runs.atomic import atomic_write_json, atomic_write_text
from ..runs.runner import simulate
from .space import Space

STUDY = "acship-tune"
OUTPUTS = ("study.db", "tuned.toml", "trials.csv", "best.json")


def current_value(cfg, key: str):
    """The value ``key`` has in ``cfg`` (a ``controller.params.X`` left out: the controller's default)."""
    parts = key.split(".")
    if parts[:2] == ["controller", "params"] and len(parts) == 3:
        params = cfg.controller.params
        if parts[2] in params:
            return params[parts[2]]
        P = CONTROLLERS.get(cfg.controller.kind).Params
        for f in dataclasses.fields(P) if P is not None else ():
            if f.name == parts[2]:
                return f.default if f.default is not dataclasses.MISSING else f.default_factory()
        return None
    node = cfg
    for p in parts:
        if not hasattr(node, p):
            return None
        node = getattr(node, p)
    return node


def _fmt(v) -> str:
    return repr(v) if isinstance(v, int) else f"{float(v)!r}"


def overrides_for(space: Space, values: dict, cfg) -> list[str]:
    """``KEY=VALUE`` overrides from sampled ``values`` (name -> number): a 3-vector key gets one value per
    axis (``per_axis``) or the same on all three."""
    out = []
    for pr in space.params:
        if pr.per_axis:
            out.append(f"{pr.key}=[{', '.join(_fmt(values[f'{pr.key}[{i}]']) for i in range(3))}]")
        elif isinstance(current_value(cfg, pr.key), (list, tuple)):
            v = _fmt(values[pr.key])
            out.append(f"{pr.key}=[{v}, {v}, {v}]")
        else:
            out.append(f"{pr.key}={_fmt(values[pr.key])}")
    return out


def check_space(space: Space, config: str, sets: list, plugins: list, budget: int):
    """Everything ``tune`` needs, checked before anything is written: the config (the evaluation one), the
    space's controller and keys (each key set at its range's ends through the config loader's checks)."""
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ConfigError(f"--budget: {budget!r} is out of range; allowed: a whole number of trials >= 1")
    cfg = load_config(config, sets, plugins=plugins)
    name = Path(space.path).name
    if cfg.controller.kind != space.controller:
        raise ConfigError(f"{name}: controller = {space.controller!r} but the config's controller.kind is "
                          f"{cfg.controller.kind!r}; a space tunes one controller")
    if space.seed == cfg.seed:
        raise ConfigError(f"{name}: seed = {space.seed} is the config's seed (its evaluation ships); the "
                          "tuning ships need a seed of their own")
    for pr in space.params:
        where = f"{name}: params.{pr.key!r}"
        cur = current_value(cfg, pr.key)
        if cur is None:
            raise ConfigError(f"{where}: not a key controller {cfg.controller.kind!r} reads (not in the config "
                              "schema nor in the controller's [controller.params])")
        if pr.per_axis and not (isinstance(cur, (list, tuple)) and len(cur) == 3):
            raise ConfigError(f"{where}: per_axis = true needs a 3-vector key, got {cur!r}")
        for end in (pr.low, pr.high):
            vals = {pr.key: end, **{f"{pr.key}[{i}]": end for i in range(3)}}
            try:
                load_config(config, [*sets, *overrides_for(Space(space.path, space.controller, (pr,)), vals, cfg)],
                            plugins=plugins)
            except ConfigError as exc:
                raise ConfigError(f"{where}: {exc}") from None
    return cfg


def ship_costs(per_ship: dict, cost) -> np.ndarray:
    """(B,) cost per ship: position RMSE after t_after + effort and input-total-variation weights (D31)."""
    pos = np.sqrt(np.asarray(per_ship["rmse_x_after"]) ** 2 + np.asarray(per_ship["rmse_y_after"]) ** 2)
    return pos + cost.effort * np.asarray(per_ship["effort_after"]) + cost.tv * np.asarray(per_ship["tv_after"])


def prepare_out(out: Path, resume: bool, force: bool) -> None:
    """Refuse a folder that holds a study unless --resume (continue it) or --force (start over)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {str(out)!r} is a file, not a folder")
    held = out.is_dir() and (out / "study.db").exists()
    if held and not (resume or force):
        raise OutputExists(f"--out: {str(out)!r} holds a tuning study (study.db); --resume continues it, "
                           "--force starts over")
    if held and force and not resume:
        for n in OUTPUTS:
            (out / n).unlink(missing_ok=True)


def tune(config: str, space: Space, budget: int, out: str | Path, sets: list | None = None,
         plugins: list | None = None, resume: bool = False, force: bool = False, progress: bool = False) -> dict:
    """Run (or resume) the study to ``budget`` trials; write OUT/tuned.toml, trials.csv, best.json."""
    try:
        import optuna
    except ImportError:
        raise ConfigError("acship tune needs the optional extra 'tune' (Optuna): pip install 'acship[tune]'") from None
    sets, plugins, out = list(sets or []), list(plugins or []), Path(out)
    cfg = check_space(space, config, sets, plugins, budget)
    prepare_out(out, resume, force)
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=STUDY, storage=f"sqlite:///{out / 'study.db'}", load_if_exists=True,
                                direction="minimize", sampler=optuna.samplers.TPESampler(seed=space.sampler_seed),
                                pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=0))
    per_chunk = space.ships // space.chunks
    base = [*sets, f"metrics.t_after={float(space.cost.t_after)!r}"]

    def objective(trial):
        values = {}
        for pr in space.params:
            names = [f"{pr.key}[{i}]" for i in range(3)] if pr.per_axis else [pr.key]
            for n in names:
                values[n] = (trial.suggest_int(n, int(pr.low), int(pr.high), log=pr.log) if pr.int
                             else trial.suggest_float(n, pr.low, pr.high, log=pr.log))
        ov = overrides_for(space, values, cfg)
        costs = []
        for i in range(space.chunks):
            run = load_config(config, [*base, *ov], plugins=plugins, batch=per_chunk, seed=space.seed + i)
            res = simulate(run)
            c = ship_costs(res.per_ship, space.cost)
            if res.diverged or not np.isfinite(c).all():
                trial.set_user_attr("diverged", True)
                raise optuna.TrialPruned()
            costs.extend(c.tolist())
            trial.report(float(np.mean(costs)), i)
            if i + 1 < space.chunks and trial.should_prune():
                raise optuna.TrialPruned()
        trial.set_user_attr("overrides", ov)
        return float(np.mean(costs))

    done = [t for t in study.trials if t.state.is_finished()]
    left = max(budget - len(done), 0)
    bar = None
    if progress and left:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=budget, initial=len(done), desc=f"tune {space.controller}", unit="trial",
                   file=sys.stderr, disable=None, leave=False)
    callbacks = [lambda s, t: bar.update(1)] if bar is not None else []
    try:
        if left:
            study.optimize(objective, n_trials=left, callbacks=callbacks, catch=())
    finally:
        if bar is not None:
            bar.close()
    return write_outputs(study, cfg, space, budget, out)


def write_outputs(study, cfg, space: Space, budget: int, out: Path) -> dict:
    """tuned.toml (the config at the best trial's values, its own seed and batch), trials.csv, best.json."""
    import optuna

    trials = [t for t in study.trials if t.state.is_finished()]
    buf = io.StringIO()
    w = csv.writer(buf)
    keys = sorted({k for t in trials for k in t.params})
    w.writerow(["number", "state", "cost", *keys])
    for t in trials:
        w.writerow([t.number, t.state.name, "" if t.value is None else repr(t.value),
                    *[repr(t.params[k]) if k in t.params else "" for k in keys]])
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    summary = {"controller": space.controller, "space": space.path, "budget_trials": budget,
               "ship_episodes_per_trial": space.ships, "tuning_seed": space.seed, "sampler_seed": space.sampler_seed,
               "trials_finished": len(trials), "trials_complete": len(complete),
               "trials_pruned": sum(t.state == optuna.trial.TrialState.PRUNED for t in trials), "cost": {
                   "t_after": space.cost.t_after, "effort": space.cost.effort, "tv": space.cost.tv}}
    if complete:
        best = study.best_trial
        ov = best.user_attrs["overrides"]
        data = apply_overrides(config_to_dict(cfg), ov)
        data["name"] = f"{cfg.name}_tuned"
        tuned = config_from_dict(data)
        summary.update({"best_trial": best.number, "best_cost": best.value, "best_overrides": ov})
        atomic_write_text(out / "tuned.toml", config_to_toml(tuned, {"tuned_by": "acship tune", **{
            k: v for k, v in summary.items() if not isinstance(v, dict)}}))
    atomic_write_text(out / "trials.csv", buf.getvalue())
    atomic_write_json(out / "best.json", summary)
    return summary


__all__ = ["check_space", "current_value", "overrides_for", "ship_costs", "tune"]
