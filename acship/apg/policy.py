"""A policy trained by ``acship apg train`` as a controller: ``controller.kind = "apg"``.

At each control step k the controller forms the observation of :func:`acship.rl.obs.observation`
(the one the RL policies see, docs/RL.md): from the TDC's e, e_dot (eq. 5, 6; D13, D15) and u_TDC
(eq. 17-18), the body-frame tracking errors R(psi)^T e, R(psi)^T e_dot, sin e_psi, cos e_psi, the
body-frame path velocity and acceleration, optionally R(psi)^T u_TDC and the previous action, each over
its scale and clipped.  One batched forward of the policy gives a in (-1, 1)^3 and
:func:`acship.rl.obs.input_from_action` maps it to the inertial input U (D4):

    residual:  U = u_TDC + G (action_scale a),  G = Mbar^-1 or Mbar        (eq. 23, D17)
    direct:    U = action_scale_direct a                                    (D4)

The base law is the TDC of the config's own gains (controller.mbar, kp, kd, velocity; D12, D13), with
the TDE recursion of the policy's ``tde_recursion`` (D16; `applied` by default, so that a residual is
not cancelled by the TDE).  At a = 0 the residual policy is that TDC exactly.

Its parameters (``[controller] params = {...}``)::

    checkpoint   the policy file (RUN/policy.pt; in a config file, relative to that file) (required)
    <env key>    an [rl.env] key, overriding the one the policy was trained with (docs/RL.md)

The same class is the policy in training (:mod:`acship.apg.train`): there its network holds the graph.
"""

from __future__ import annotations

from pathlib import Path

import torch

from ..control.base import Controller, register_controller
from ..control.tdc import TDCController
from ..errors import ConfigError
from ..rl import policy as _rl_policy  # noqa: F401  (registers 'policy' first: the registry lists the kinds
from ..rl.obs import input_from_action, observation, residual_gain  # in one order, whichever is imported first)
from ..rl.options import ENV_KEYS, EnvOptions, checkpoint_params
from .network import MLP, policy_from_state, read_policy_file

PARAM_KEYS = ("checkpoint", *ENV_KEYS)


def policy_settings(params: dict) -> tuple[Path, dict, EnvOptions]:
    """(checkpoint, its checked state, the env options) from ``controller.params``; the observation
    size the options give must be the one the policy takes."""
    ck, p = checkpoint_params(params, "apg", PARAM_KEYS, "a policy file written by acship apg train, e.g. "
                              "params = {checkpoint = 'runs/apg/policy.pt'}")
    state = read_policy_file(ck)
    env = dict(state["env"])
    env.update(p)
    opts = EnvOptions.from_dict(env, "controller.params")
    if opts.obs_dim != state["obs_dim"]:
        raise ConfigError(f"controller.params.checkpoint: {ck!r} takes observations of size {state['obs_dim']}, "
                          f"this config's observation has size {opts.obs_dim} (include_u_tdc = "
                          f"{opts.include_u_tdc}, include_last_action = {opts.include_last_action}); use the "
                          "options it was trained with")
    return Path(ck), state, opts


@register_controller("apg")
class APGPolicyController(Controller):
    """U from the APG policy (one batched forward per step) on the TDC's law; see the module docstring."""

    record_fields = {"u_tdc": (3,), "action": (3,)}
    tensorboard_scalars = {"u_tdc": "control", "action": "control"}

    def __init__(self, cfg, policy: MLP, opts: EnvOptions):
        if policy.n_in != opts.obs_dim:
            raise ConfigError(f"controller.params: the policy takes {policy.n_in} inputs, the observation "
                              f"options give {opts.obs_dim}")
        c = cfg.controller
        self.tdc = TDCController(cfg.sim.dt, c.mbar, c.kp, c.kd, c.velocity, opts.tde_recursion)
        self.policy, self.opts = policy, opts
        self.last_obs = None

    @classmethod
    def check_config(cls, cfg) -> None:
        """At config load, before any output exists: the keys, the file, the observation size."""
        policy_settings(cfg.controller.params)

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The policy of ``controller.params.checkpoint`` on the config's TDC gains, frozen (no graph)."""
        _, state, opts = policy_settings(cfg.controller.params)
        net = policy_from_state(state)
        net.requires_grad_(False)    # evaluation: no graph is built
        return cls(cfg, net, opts)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode: the TDC's start-up (D14), a_(-1) = 0, the network on the run's dtype and device."""
        self.tdc.reset(batch, dtype, device)
        p = next(self.policy.parameters())
        if p.dtype != dtype or p.device != torch.device(device):
            self.policy.to(dtype=dtype, device=device)
        self.gain = residual_gain(self.tdc.mbar, self.opts)
        self.last_action = torch.zeros(batch, 3, dtype=dtype, device=device)
        self.last_obs = None

    def observe(self, obs, ref) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x, u_TDC, psi): the policy's observation (B, obs_dim) at this step, without advancing the
        TDC's histories (:meth:`act` does)."""
        u_tdc, e, e_dot = self.tdc.tdc(obs, ref)
        psi = obs.eta[:, 2]
        return observation(e, e_dot, psi, ref, u_tdc, self.last_action, self.opts), u_tdc, psi

    def act(self, k, obs, ref):
        """U_k: (B, 3) from a = policy(x_k) on the TDC's u_TDC (eq. 23, D17) or alone (D4)."""
        x, u_tdc, psi = self.observe(obs, ref)
        a = self.policy(x)
        U = input_from_action(a, u_tdc, psi, self.gain, self.opts)
        self.tdc.commit(u_tdc, U)          # D16: `own` or `applied`
        self.last_action, self.last_obs = a, x
        return U, {"u_tdc": u_tdc, "action": a}

    def detach_state(self) -> None:
        """Cut the graph at this step (the end of a training window): every carried tensor detached."""
        t = self.tdc
        for name in ("eta_1", "eta_2", "u_prev", "_eta_now"):
            v = getattr(t, name, None)
            if isinstance(v, torch.Tensor):
                setattr(t, name, v.detach())
        self.last_action = self.last_action.detach()
        self.last_obs = None if self.last_obs is None else self.last_obs.detach()
