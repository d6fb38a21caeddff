"""Tuning every controller by one protocol (``acship tune``): a search space per controller
(:mod:`.space`) and Optuna's seeded TPE over the mean cost on tuning ships (:mod:`.optuna_tuner`)."""

from .space import Cost, ParamRange, Space, load_space

__all__ = ["Cost", "ParamRange", "Space", "load_space"]
