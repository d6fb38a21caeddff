"""The ``[apg]`` table of an APG training config: every key declared once, checked with one-line errors.

A training config is a run config (plant, disturbance, path, TDC gains; usually ``base = ...``) plus
this one table, taken off before the run config is validated (as the ``[rl]`` table is,
:func:`acship.rl.options.split_rl_table`).  ``[apg.env]`` holds the observation and action options,
the keys of ``[rl.env]`` (:data:`acship.rl.options.ENV_KEYS`: mode, gain, action_scale, ...), so that an
APG policy and an RL policy see the same observation; of those, ``w_e``, ``w_u`` and
``termination_penalty`` (the RL reward) are not used here: the APG cost is :data:`APG_KEYS`' w_pos,
w_psi, w_effort.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..config.fields import check_field, opt
from ..config.load import split_table
from ..errors import ConfigError
from ..rl.options import EnvOptions, check_table, keys_of, net_arch


@dataclass(frozen=True)
class APGTable:
    """The ``[apg]`` table's keys, each a field spec (:func:`acship.config.fields.opt`)."""

    iterations: int = opt(20, "Training episodes; each is cut into windows of `horizon` steps, one Adam step "
                          "of the policy per window; --iterations overrides.", lo=1)
    ships: int = opt(16, "Ships per training episode (the batch B).", lo=1)
    horizon: int = opt(50, "H: control steps per window; the state is detached between windows "
                       "(short-horizon truncation); 1 <= H <= the episode's steps.", lo=1)
    lr: float = opt(1e-3, "Adam step size of the policy.", lo=0.0, lo_open=True)
    grad_clip: float = opt(1.0, "Largest norm of the policy gradient (torch.nn.utils.clip_grad_norm_).",
                           lo=0.0, lo_open=True)
    gamma: float = opt(0.99, "Discount per control step of the window cost and of the critic's targets.",
                       lo=0.0, hi=1.0, lo_open=True)
    lam: float = opt(0.95, "lambda of the critic's TD(lambda) targets.", lo=0.0, hi=1.0)
    w_pos: float = opt(1.0, "Weight of e_x^2 + e_y^2 (m^2) in the step cost.", "D31", lo=0.0)
    w_psi: float = opt(1.0, "Weight of e_psi^2 (rad^2) in the step cost.", "D31", lo=0.0)
    w_effort: float = opt(1e-5, "Weight of ||U||^2 (N^2) in the step cost (D31's effort h sum ||U||^2).",
                          "D31", lo=0.0)
    hidden: list = opt([64, 64], "Hidden layer sizes of the policy (tanh).", check=net_arch)
    output_init: float = opt(0.0, "Scale of the policy's initial output weights: 0 starts the policy at "
                             "a = 0, i.e. the base controller itself in residual mode.", lo=0.0)
    critic: bool = opt(True, "A learned terminal value V(s) at each window's end (SHAC); false: plain "
                       "truncation.")
    critic_hidden: list = opt([64, 64], "Hidden layer sizes of the critic (tanh).", check=net_arch)
    critic_lr: float = opt(1e-3, "Adam step size of the critic.", lo=0.0, lo_open=True)
    critic_iterations: int = opt(16, "Adam steps of the critic per window (full batch).", lo=1)
    checkpoint_every: int = opt(1, "Iterations between checkpoints (the last is always written).", lo=1)
    env: dict = opt({}, "Observation and action options: the keys of [rl.env] (docs/RL.md).")


APG_KEYS = keys_of(APGTable)


@dataclass(frozen=True)
class APGSettings:
    """The ``[apg]`` table, checked, every default filled in."""

    iterations: int
    ships: int
    horizon: int
    lr: float
    grad_clip: float
    gamma: float
    lam: float
    w_pos: float
    w_psi: float
    w_effort: float
    hidden: list
    output_init: float
    critic: bool
    critic_hidden: list
    critic_lr: float
    critic_iterations: int
    checkpoint_every: int
    env: EnvOptions

    def to_dict(self) -> dict:
        """The resolved table (what a run folder's config.toml holds under [apg])."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["env"] = self.env.to_dict()
        return out


def parse_apg(raw: dict | None, iterations: int | None = None) -> APGSettings:
    """Check a raw ``[apg]`` table; ``--iterations`` overrides ``apg.iterations`` (checked alike)."""
    top = check_table("apg", dict(raw or {}), APGTable)
    for name in ("hidden", "critic_hidden"):
        if not isinstance(top[name], list):
            raise ConfigError(f"apg.{name}: expected a list of positive integers, got {top[name]!r}")
    if iterations is not None:
        top["iterations"] = check_field(APGTable, "iterations", "--iterations", iterations)
    top["env"] = EnvOptions.from_dict(top["env"], "apg.env")
    return APGSettings(**top)


def check_horizon(settings: APGSettings, steps: int) -> None:
    """apg.horizon within 1..T, T the episode's control steps (sim.duration / sim.dt)."""
    if not 1 <= settings.horizon <= steps:
        raise ConfigError(f"apg.horizon: {settings.horizon} is not allowed; allowed 1 <= horizon <= {steps} "
                          f"(the episode's control steps, sim.duration / sim.dt)")


def split_apg_table(raw: dict) -> tuple[dict, dict]:
    """(run-config part, ``[apg]`` table) of a raw training config (:func:`acship.config.load.split_table`)."""
    return split_table(raw, "apg")
