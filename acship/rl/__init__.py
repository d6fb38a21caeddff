"""Reinforcement-learning baselines: Gymnasium environments, an SB3 adapter, trained policies
as controllers.  Needs the ``rl`` extra (gymnasium, stable-baselines3) except for
this package's light parts (:mod:`._register`, :mod:`.options`).  See docs/RL.md.
"""

from ._register import ENV_ID, register_envs

__all__ = ["ENV_ID", "register_envs"]

try:  # the Gymnasium ids, at the first use of acship.rl (``import acship`` does not import gymnasium)
    register_envs()
except ImportError:
    pass
