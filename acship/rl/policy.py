"""A trained SB3 policy as a controller: ``controller.kind = "policy"``.

The controller forms, at each control step, the observation the policy was trained on
(:func:`acship.rl.obs.observation`, from the TDC's e, e_dot and u_TDC, D13-D16), runs one
deterministic forward of the policy's actor on the (B, obs) batch
(:class:`acship.rl.actor.BatchInvariantActor`) and maps the action to U as the environment
does (:func:`acship.rl.obs.input_from_action`: eq. 23 with D17 in residual mode, D4 in
direct mode).  So ``acship simulate cfg.toml`` runs a trained policy, batched, under every
observer the runner has (sensors, EKF), and paired Monte Carlo against TDC works as for any
controller (same seed, same disturbance per ship).

Its parameters live in ``[controller] params = {...}`` (``controller.params``)::

    checkpoint   the SB3 .zip (required)
    algo         'ppo' or 'sac' (default: the training run's)
    run_config   the training run's config.toml (default: beside the checkpoint, or one up)
    <env key>    any `[rl.env]` key, overriding the training run's (docs/RL.md)

The TDC gains (controller.mbar, kp, kd, velocity) are the simulate config's own, so a study
can mistune them under a fixed policy.  stable-baselines3 is imported only when a policy
controller is built, so this module registers "policy" at no cost.
"""

from __future__ import annotations

from pathlib import Path

import torch

from ..config import ConfigError
from ..control.base import Controller, register_controller
from ..control.tdc import TDCController
from .actor import BatchInvariantActor
from .configs import saved_rl_table
from .obs import input_from_action, obs_size, observation, residual_gain
from .options import ALGOS, ENV_KEYS, EnvOptions, checkpoint_params
from .vessels import action_axes, check_action, underactuated

PARAM_KEYS = ("checkpoint", "algo", "run_config", *ENV_KEYS)
_CACHE: dict = {}


def load_model(checkpoint: str | Path, algo: str):
    """The SB3 model in a checkpoint (.zip), on the CPU."""
    try:
        import stable_baselines3 as sb3
    except ImportError as exc:
        raise ConfigError(f"controller.kind: 'policy' needs the rl extra (pip install 'acship[rl]'): {exc}") from None
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC}[algo]
    try:
        return cls.load(str(checkpoint), device="cpu")
    except Exception as exc:  # a zip of another algorithm, a truncated file, ...: one line for the user
        raise ConfigError(f"controller.params.checkpoint: cannot load {str(checkpoint)!r} as {algo}: "
                          f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None


def load_actor(checkpoint: str | Path, algo: str) -> BatchInvariantActor:
    """The checkpoint's deterministic actor, cached by (path, modification time, algo)."""
    path = Path(checkpoint).resolve()
    key = (str(path), path.stat().st_mtime_ns, algo)
    if key not in _CACHE:
        model = load_model(path, algo)
        try:
            _CACHE[key] = BatchInvariantActor.from_sb3(model)
        except ValueError as exc:     # not an MlpPolicy
            raise ConfigError(f"controller.params.checkpoint: {exc}") from None
    return _CACHE[key]


def policy_settings(params: dict) -> tuple[Path, str, EnvOptions]:
    """(checkpoint, algo, env options) from ``controller.params``, checked."""
    ck, p = checkpoint_params(params, "policy", PARAM_KEYS, "an SB3 checkpoint (.zip), e.g. params = "
                              "{checkpoint = 'runs/rl/model_final.zip'}")
    checkpoint = Path(ck)
    if not checkpoint.is_file():
        raise ConfigError(f"controller.params.checkpoint: {ck!r} does not exist")
    run_config = p.pop("run_config", None)
    if run_config is not None and not isinstance(run_config, str):
        raise ConfigError(f"controller.params.run_config: expected a path, got {run_config!r}")
    saved = saved_rl_table(checkpoint, run_config)
    algo = p.pop("algo", None) or saved.get("algo")
    if algo not in ALGOS:
        raise ConfigError(f"controller.params.algo: {algo!r} is not allowed; allowed values: "
                          + ", ".join(repr(a) for a in ALGOS)
                          + ("" if saved else " (no training run config.toml was found beside the checkpoint)"))
    env = dict(saved.get("env", {}))
    env.update(p)
    return checkpoint, algo, EnvOptions.from_dict(env, "controller.params")


@register_controller("policy")
class PolicyController(Controller):
    """U from a trained policy (one batched actor forward per step); see the module docstring."""

    record_fields = {"u_tdc": (3,), "action": (3,)}
    tensorboard_scalars = {"u_tdc": "control", "action": "control"}
    #: the vessel check is the env options' (acship.rl.vessels.check_action): a direct (X, N) policy runs on the
    #: underactuated Otter, a residual one (TDC inside) is refused there in one line
    needs_full_actuation = False

    @classmethod
    def check_config(cls, cfg) -> None:
        """At config load, before any output folder exists: the keys, the checkpoint's existence, an action the
        vessel can take."""
        check_action(cfg.vessel.kind, policy_settings(cfg.controller.params)[2], "controller.params")

    def __init__(self, cfg, actor: BatchInvariantActor, opts: EnvOptions, algo: str, checkpoint: Path):
        kind = cfg.vessel.kind
        check_action(kind, opts, "controller.params")
        self.underactuated, self.action_dim = underactuated(kind), len(action_axes(kind))
        n_obs = obs_size(opts, self.underactuated)
        if actor.in_dim != n_obs:
            raise ConfigError(f"controller.params: the policy takes {actor.in_dim} inputs, the observation "
                              f"options give {n_obs} (include_u_tdc / include_last_action or the vessel differ "
                              "from training)")
        if actor.out_dim != self.action_dim:
            raise ConfigError(f"controller.params.checkpoint: the policy gives {actor.out_dim} actions, vessel.kind "
                              f"= {kind!r} takes {self.action_dim} ({', '.join(action_axes(kind))}); it was trained "
                              "on another vessel")
        self.record_fields = {"u_tdc": (3,), "action": (self.action_dim,)}
        c = cfg.controller
        self.tdc = TDCController(cfg.sim.dt, c.mbar, c.kp, c.kd, c.velocity, opts.tde_recursion)
        self.actor, self.opts, self.algo, self.checkpoint = actor, opts, algo, checkpoint

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: the checkpoint, algorithm and env options of ``[controller.params]``."""
        checkpoint, algo, opts = policy_settings(cfg.controller.params)
        return cls(cfg, load_actor(checkpoint, algo), opts, algo, checkpoint)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: TDC reset, zero last action."""
        self.tdc.reset(batch, dtype, device)
        self.gain = residual_gain(self.tdc.mbar, self.opts)
        self.last_action = torch.zeros(batch, self.action_dim, dtype=dtype, device=device)

    def act(self, k, obs, ref):
        """(U_k: (B, 3), per-step outputs): the trained policy's action on the env's observation, as in training."""
        u_tdc, e, e_dot = self.tdc.tdc(obs, ref)
        psi = obs.eta[:, 2]
        nu = None
        if self.underactuated:
            if obs.nu is None:
                raise ValueError("controller.kind = 'policy' on an underactuated vessel observes nu; the observer "
                                 "gives no velocity (measure it: sensors' velocity, or an estimator)")
            nu = obs.nu
        x = observation(e, e_dot, psi, ref, u_tdc, self.last_action, self.opts, nu)
        # the env hands the policy float32 observations and takes float32 actions: the same here
        a = self.actor(x.to(torch.float32)).to(device=x.device, dtype=x.dtype)
        U = input_from_action(a, u_tdc, psi, self.gain, self.opts)
        self.tdc.commit(u_tdc, U)                          # D16: `own` or `applied`, as in training
        self.last_action = a
        return U, {"u_tdc": u_tdc, "action": a}

    def applied(self, k, U_applied, saturated):
        """D16 `applied`: the TDC part remembers the input the actuators delivered, as in training."""
        self.tdc.applied(k, U_applied, saturated)
