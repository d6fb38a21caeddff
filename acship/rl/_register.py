"""Gymnasium ids of acship.  Light on purpose: ``import acship`` calls
:func:`register_envs`, so this module imports nothing of torch or of acship's simulation; the
environment classes are named by entry-point strings and imported only by gymnasium.make.
"""

from __future__ import annotations

ENV_ID = "acship/CyberShip2-v0"


def register_envs() -> bool:
    """Register ``acship/CyberShip2-v0`` (single env and native vector env) with gymnasium.

    Raises ImportError when gymnasium is absent (``acship/__init__`` catches it).  No
    ``max_episode_steps``: the episode length is the config's (sim.duration / sim.dt), and the
    environment truncates itself, so no TimeLimit wrapper is added.  Returns True when the id
    was newly registered.
    """
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return False
    gymnasium.register(id=ENV_ID, entry_point="acship.rl.env:CyberShip2Env",
                       vector_entry_point="acship.rl.env:CyberShip2VectorEnv")
    return True
