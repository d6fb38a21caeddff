"""The controller interface (an ``abc.ABC``) and its registry.

A controller is handed, at each control step k, an :class:`Observation` (what
it may see of the ship) and a :class:`Reference` (the path at t_k), and returns
the inertial-frame input U_k (D4) plus a dict of per-ship tensors to record.
Everything callers use is declared here, so the runner, ``train``, sweeps and
TensorBoard never ask which controller they hold:

- ``record_fields``: the extra (T, B, ...) arrays it records;
- ``tensorboard_scalars``: which of its per-step outputs TensorBoard logs, under which namespace;
- ``Params``: an optional dataclass of its own typed parameters, read from the
  ``[controller.params]`` table and validated like ``path.params``;
- ``learns``: whether it carries trainable state across episodes (``train`` needs it),
  with ``state_dict`` / ``load_state_dict`` / ``set_learning`` for checkpoints.

A new controller is one file::

    @register_controller("pid")
    class PID(Controller):
        @dataclass
        class Params:
            kp: float = 1.0
        def reset(self, batch, dtype, device, episode=0): ...
        def act(self, k, obs, ref): ...
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import torch

from ..config.checks import register_check
from ..config.fields import parse_params, part_params
from ..errors import ConfigError
from ..registry import Registry


@dataclass
class Observation:
    """What the controller sees at t_k.

    eta: (B, 3) measured or estimated position (D13); nu: (B, 3) or None,
    the true or estimated body velocity, used with velocity = 'measured'.
    ``velocity_estimated``: nu is an estimator's nu_hat, which the controller
    then uses in place of the backward difference (D30: eta_dot = R(psi_hat) nu_hat).
    """

    eta: torch.Tensor
    nu: torch.Tensor | None = None
    velocity_estimated: bool = False


@dataclass
class Reference:
    """The path at t_k: each (1, 3) or (B, 3)."""

    eta_d: torch.Tensor
    eta_d_dot: torch.Tensor
    eta_d_ddot: torch.Tensor


class Controller(ABC):
    """Base class: ``reset`` once per episode, then ``act`` once per control step."""

    kind = "base"

    #: name -> per-ship trailing shape of each recorded (T, B, *shape) array.
    record_fields: dict[str, tuple] = {}

    #: info key -> TensorBoard namespace ("control", "learner"): the per-step outputs logged for
    #: the selected ship (a (B, 3) output gets _x, _y, _psi tags).  ``info["weights"]``, a dict of
    #: (B, n_in, n_out) tensors, is logged under ``weights/`` when present.
    tensorboard_scalars: dict[str, str] = {}

    #: True for a controller with trainable state that ``acship train`` carries across episodes.
    learns: bool = False

    #: optional dataclass of the controller's own parameters (``[controller.params]``)
    Params: type | None = None

    #: True for a controller that needs an independent force in surge, sway and yaw (a fully actuated
    #: vessel, :func:`acship.plant.vessels.require_full_actuation`)
    needs_full_actuation: bool = True

    # ------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, cfg, plant_params=None, seed: int = 0) -> "Controller":
        """Build from a run config.  The default passes the parsed ``Params`` (or nothing)."""
        if cls.Params is None:
            return cls()
        return cls(cls.parse_params(cfg.controller.params))

    @classmethod
    def parse_params(cls, params: dict):
        """``[controller.params]`` as ``cls.Params``, each key and value checked, one-line errors
        (:func:`acship.config.fields.part_params`)."""
        return part_params(cls, params, "controller.params", "controller")

    @classmethod
    def check_config(cls, cfg) -> None:
        """Cross-field checks of this controller (called at config load); the default parses Params."""
        cls.parse_params(cfg.controller.params)

    # ------------------------------------------------------------ episode
    @abstractmethod
    def reset(self, batch: int, dtype: torch.dtype, device, episode: int = 0) -> None:
        """Start an episode of ``batch`` ships on ``device`` in ``dtype``."""

    @abstractmethod
    def act(self, k: int, obs: Observation, ref: Reference) -> tuple[torch.Tensor, dict]:
        """Return (U_k: (B, 3), {field: (B, *shape)})."""

    def set_alive(self, alive: torch.Tensor) -> None:
        """The runner's (B,) bool device tensor of the ships still alive, handed over after its
        divergence check each step (no host sync).  From a ship's divergence step on nothing of
        it may change: a controller with state that learns freezes that ship's
        state; the default, for a controller without such state, ignores it."""

    def applied(self, k: int, U_applied: torch.Tensor, saturated: torch.Tensor) -> None:
        """What the actuators delivered at step k, after :meth:`act`: ``U_applied``: (B, 3) in the inertial
        frame (D4), ``saturated``: (B,) bool, the demand was cut (for anti-windup).  Called only where an
        actuator model other than ``ideal`` runs; the default ignores it."""

    # ------------------------------------------------------------ outputs
    def metrics_extra(self) -> dict:
        """Extra per-ship scalars for metrics.json (e.g. learner statistics)."""
        return {}

    def extras(self) -> dict:
        """End-of-run outputs: ``arrays`` (added to trajectory.npz), ``weights_files`` (name -> arrays)."""
        return {}

    @classmethod
    def derived_metrics(cls, cfg, arrays: dict) -> dict:
        """Per-ship (B,) metrics a sweep adds from this controller's recorded arrays (default none)."""
        return {}

    # ------------------------------------------------------------ learning state
    def set_learning(self, on: bool) -> None:
        """Learning on or off (``evaluate --frozen``); a controller that does not learn ignores it."""

    def state_dict(self) -> dict:
        """The trainable state a checkpoint carries (weights, optimizer state)."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`'s output (after :meth:`reset` for the batch)."""
        if state:
            raise ConfigError(f"controller {self.kind!r} has no trainable state to load")


CONTROLLERS = Registry("controller", "controller.kind", Controller)


def register_controller(name: str, *, replace: bool = False):
    """Class decorator: a controller available as ``controller.kind = name``."""
    return CONTROLLERS.register(name, replace=replace)


def build_controller(cfg, plant_params=None, seed: int = 0) -> Controller:
    """The controller ``cfg.controller.kind`` names, built from ``cfg``."""
    return CONTROLLERS.get(cfg.controller.kind).from_config(cfg, plant_params=plant_params, seed=seed)


#: the one parser of a ``Params`` dataclass (:func:`acship.config.fields.parse_params`), under the name
#: controller plugins import
parse_dataclass = parse_params


def per_ship_nanmean(a: np.ndarray, diverged_step=None) -> np.ndarray:
    """(T, B, ...) -> (B,): the mean of each ship's finite samples, NaN for a diverged ship."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a ship with no finite sample: NaN
        m = np.nanmean(a.reshape(a.shape[0], a.shape[1], -1), axis=(0, 2)) if a.size else np.array([])
    if diverged_step is not None:
        bad = np.asarray(diverged_step) >= 0
        if m.shape == bad.shape:
            m = np.where(bad, np.nan, m)
    return m


#: the TensorBoard namespaces a controller's ``tensorboard_scalars`` may name (acship.logging.tblog)
TENSORBOARD_NAMESPACES = ("control", "disturbance", "learner")


@register_check("controller")
def _check_controller(cfg) -> None:
    cls = CONTROLLERS.get(cfg.controller.kind)
    if cfg.log.tensorboard:   # a tag in another namespace would not be written: refuse it by name
        for key, space in (getattr(cls, "tensorboard_scalars", None) or {}).items():
            if space not in TENSORBOARD_NAMESPACES:
                raise ConfigError(f"controller {cfg.controller.kind!r}: tensorboard_scalars[{key!r}] = {space!r}; "
                                  f"allowed namespaces: {', '.join(TENSORBOARD_NAMESPACES)}")
    cls.check_config(cfg)
