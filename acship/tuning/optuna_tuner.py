"""Optuna TPE over a search space: seeded, pruned, resumable from its SQLite storage.

A trial runs the tuning ships seed by seed (:func:`acship.tuning.objective.run_chunks`) and reports
the running mean cost after each seed; Optuna's MedianPruner stops a trial whose running mean is
worse than the median of earlier trials at the same seed, and a trial with a diverged ship is
pruned at once (its cost is undefined).  The budget is ``trials``: a pruned trial counts as a
whole one, so every controller gets at most ``trials * ships`` ship-episodes.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .objective import run_chunks
from .space import Space, apply_values

STUDY_NAME = "acship-tune"


def require_optuna():
    """The optuna module, or a ConfigError naming the extra to install."""
    try:
        import optuna
    except ImportError:
        raise ConfigError("--method optuna needs Optuna: pip install 'acship[tune]' (the 'tune' extra, "
                          "optuna>=3.5)") from None
    return optuna


def suggest(trial, space: Space) -> dict:
    """name -> value of one trial."""
    out = {}
    for p in space.params:
        if p.integer:
            out[p.name] = trial.suggest_int(p.name, int(math.ceil(p.low)), int(math.floor(p.high)), log=p.log)
        else:
            out[p.name] = trial.suggest_float(p.name, p.low, p.high, log=p.log)
    return out


def tune_optuna(cfg_dict: dict, space: Space, budget: int, out: Path, progress=None) -> dict:
    """Run (or resume) the study in ``out/study.db`` up to ``budget`` finished trials; returns a summary
    (best value and params, trials complete/pruned, ship-episodes spent, wall time).  ``progress``, if
    given, is called with one line after each trial."""
    optuna = require_optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    sampler = optuna.samplers.TPESampler(seed=space.sampler_seed)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=0)
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, sampler=sampler, pruner=pruner,
                                direction="minimize", load_if_exists=True)
    # a study resumes only with the search space and config it began with
    import json

    key = json.dumps({"space": [p.__dict__ for p in space.params], "cost": space.cost, "seeds": space.seeds,
                      "ships": space.ships, "config": cfg_dict}, sort_keys=True, default=str)
    have = study.user_attrs.get("setup")
    if have is None:
        study.set_user_attr("setup", key)
    elif have != key:
        raise ConfigError(f"--out {str(out)!r} holds a study of another config or search space; "
                          "choose another folder to start a new one")
    done = [t for t in study.trials if t.state.is_finished()]
    spent = {"ship_episodes": sum(int(t.user_attrs.get("ship_episodes", 0)) for t in done)}
    t0 = time.perf_counter()

    def objective(trial):
        values = suggest(trial, space)
        costs, n = [], 0
        try:
            for step, (_seed, c) in enumerate(run_chunks(apply_values(cfg_dict, space, values), space)):
                n += c.size
                costs.append(c)
                if not np.all(np.isfinite(c)):
                    trial.set_user_attr("diverged", True)
                    raise optuna.TrialPruned()
                running = float(np.mean(np.concatenate(costs)))
                trial.report(running, step)
                if trial.should_prune():
                    raise optuna.TrialPruned()
        finally:
            trial.set_user_attr("ship_episodes", n)
            spent["ship_episodes"] += n
        return running

    def report(study, trial):
        if progress is None:
            return
        k = len([t for t in study.trials if t.state.is_finished()])
        try:
            best = f"{study.best_value:.5g}"
        except ValueError:
            best = "none yet"
        state = "pruned" if trial.state.name == "PRUNED" else f"cost {trial.value:.5g}"
        progress(f"trial {k}/{budget} {state:<18} best {best}  ({time.perf_counter() - t0:.0f} s)")

    left = budget - len(done)
    if left > 0:
        study.optimize(objective, n_trials=left, callbacks=[report], catch=())
    # the budget is the first `budget` finished trials, also of a study that ran on beyond it
    trials = sorted((t for t in study.trials if t.state.is_finished()), key=lambda t: t.number)[:budget]
    complete = [t for t in trials if t.state.name == "COMPLETE"]
    if not complete:
        raise RuntimeError(f"tune: none of {len(trials)} trials finished without a diverged ship; "
                           "narrow the search space")
    best = min(complete, key=lambda t: t.value)
    spent["ship_episodes"] = sum(int(t.user_attrs.get("ship_episodes", 0)) for t in trials)
    return {"method": "optuna", "best_value": best.value, "best_params": dict(best.params),
            "best_trial": best.number,
            "trials": len(trials), "complete": len(complete), "pruned": len(trials) - len(complete),
            "ship_episodes": spent["ship_episodes"], "budget_ship_episodes": budget * space.ships,
            "wall_s": sum((t.datetime_complete - t.datetime_start).total_seconds() for t in trials),
            "wall_s_this_call": time.perf_counter() - t0}
