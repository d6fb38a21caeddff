"""``acship leaderboard``: registered controllers at their tuned parameters on named scenarios, on
held-out ships with common random numbers, paired statistics and a resolved-only rank."""

from .spec import EVAL_SEED, Entry, Scenario, load_entries, load_scenario

__all__ = ["EVAL_SEED", "Entry", "Scenario", "load_entries", "load_scenario"]
