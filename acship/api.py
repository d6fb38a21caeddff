"""The public Python API (``import acship``): load, simulate, extend, read back.

    import acship

    cfg = acship.load_config("research/configs/case1_tdc.toml", overrides=["batch=8"])
    result = acship.simulate(cfg)                 # arrays, per-ship and aggregate metrics
    result.aggregate["rmse_x_all"]["mean"]

    @acship.register_controller("my_pid")
    class MyPID(acship.Controller): ...

    run = acship.load_run("runs/case1")           # a saved run folder

Everything a researcher extends is a registry next to its base class (see
:mod:`acship.registry`); ``docs/api.md`` lists them.  Every part is registered one way: the
registry's ``register`` decorator on the class, exported here as ``register_controller``,
``register_path``, ``register_estimator``, ``register_sensor``, ``register_frame``,
``register_step_rule``, ``register_layer_rule``, ``register_critic_target`` and ``register_learner``.
"""

from __future__ import annotations

from pathlib import Path

from .config import RunConfig, preset_path, validate_config
from .config import load_config as _load_config
from .control.base import CONTROLLERS, Controller, Observation, Reference, register_controller
from .engine.runner import RunResult
from .engine.runner import simulate as _simulate
from .errors import ConfigError
from .estimation.base import ESTIMATORS, SENSORS, Estimator, Observer, SensorModel, register_estimator, register_sensor
from .io.saved import RunData, load_run
from .learning.implementations import LEARNERS, register_learner
from .learning.rules import (
    CRITIC_TARGETS,
    LAYER_RULES,
    STEP_RULES,
    CriticTarget,
    LayerRule,
    StepRule,
    register_critic_target,
    register_layer_rule,
    register_step_rule,
)
from .plant.frames import FRAMES, DisturbanceFrame, register_frame
from .plant.paths import PATHS, register_path
from .plant.paths import Path as ReferencePath
from .registry import REGISTRIES, Registry

# controller.kind = "policy" (a trained SB3 policy, docs/RL.md): named now, acship.rl imported at first use
CONTROLLERS.register_lazy("policy", "acship.rl.policy")
# controller.kind = "apg" (a policy trained through the plant, docs/APG.md): acship.apg imported at first use
CONTROLLERS.register_lazy("apg", "acship.apg.policy")


def load_config(path_or_dict: str | Path | dict | None = None, overrides: list[str] | None = None,
                plugins: list[str] | None = None, **top) -> RunConfig:
    """A checked config from a TOML file, a raw dict (what a file holds), a preset name
    (``"case1_tdc"``) or None (the defaults); ``overrides`` are ``KEY=VALUE`` strings as for
    ``--set``; ``plugins`` files or modules imported first; ``top`` sets batch, seed, device."""
    if isinstance(path_or_dict, str) and not path_or_dict.endswith(".toml") and "/" not in path_or_dict:
        path_or_dict = preset_path(path_or_dict)
    return _load_config(path_or_dict, overrides, plugins=plugins, **top)


def simulate(cfg: RunConfig, progress: bool = False, **parts) -> RunResult:
    """One episode of ``cfg.batch`` ships.  The config is checked first (the CLI's messages);
    ``parts`` may hand in a ``controller``, ``observer`` or ``disturbance`` to use as they are."""
    return _simulate(cfg, progress=progress, **parts)


__all__ = [
    "CONTROLLERS", "CRITIC_TARGETS", "ConfigError", "Controller", "CriticTarget", "DisturbanceFrame", "ESTIMATORS",
    "Estimator",
    "FRAMES", "LAYER_RULES", "LEARNERS", "LayerRule", "Observation", "Observer", "PATHS", "REGISTRIES", "Reference",
    "ReferencePath", "Registry", "RunConfig", "RunData", "RunResult", "SENSORS", "STEP_RULES", "SensorModel",
    "StepRule", "load_config", "load_run", "preset_path", "register_controller", "register_critic_target",
    "register_estimator", "register_frame", "register_layer_rule", "register_learner", "register_path",
    "register_sensor", "register_step_rule", "simulate", "validate_config",
]
