"""One tuning protocol for every registered controller: a search space (TOML), a declared cost over
tuning ships, and two tuners (Optuna TPE; Adam through the differentiable eager engine)."""

from .space import DEFAULT_COST, EVAL_SEED, Param, Space, apply_values, load_space

__all__ = ["DEFAULT_COST", "EVAL_SEED", "Param", "Space", "apply_values", "load_space"]
