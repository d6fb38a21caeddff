"""The `[rl]` table of research/learning/rl_*.toml: environment options and SB3 hyperparameters.

Pure Python (no torch, no gymnasium), so a bad file fails before anything heavy is imported
or written.  The table is not part of acship's RunConfig schema: a learning config is a run
config (its plant, disturbance, path and TDC gains, usually through ``base = ...``) plus this
one table, which :func:`split_rl_table` takes off before the run config is validated.

Every key is declared once, as a field spec (:func:`acship.config.fields.opt`: default, type,
range, meaning, decision) of the dataclasses below, the same specs as the run config's;
:func:`parse_rl` checks a raw table with the config loader's section builder and fails with one
line naming the key (``rl.ppo.gamma: 1.5 is out of range; allowed [0.0, 1.0]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields

from ..config import ConfigError
from ..config.docs import rows_markdown, spec_rows
from ..config.fields import build_section, check_field, hints_of, number, opt, plain_type
from ..config.load import split_table


# --------------------------------------------------------------------------- values of more than one type
def _prefixed(path: str, v: str, prefix: str) -> str:
    """'auto_<x>' or 'lin_<x>' with x a number > 0."""
    try:
        x = float(v[len(prefix):])
    except ValueError:
        x = float("nan")
    if not math.isfinite(x) or x <= 0:
        raise ConfigError(f"{path}: {v!r} is not allowed; expected '{prefix}<number > 0>'")
    return v


def schedule(path: str, v, meta):
    """A number in the field's range, or 'lin_<x>' (x times the remaining progress, rl-zoo's form)."""
    if isinstance(v, str):
        if not v.startswith("lin_"):
            raise ConfigError(f"{path}: {v!r} is not allowed; expected a number or 'lin_<number>'")
        return _prefixed(path, v, "lin_")
    return number(path, v, meta)


def ent_coef(path: str, v, meta):
    """A number >= 0, 'auto' or 'auto_<init>' (SB3's SAC entropy coefficient)."""
    if v == "auto":
        return v
    if isinstance(v, str):
        if not v.startswith("auto_"):
            raise ConfigError(f"{path}: {v!r} is not allowed; expected a number >= 0, 'auto' or 'auto_<number>'")
        return _prefixed(path, v, "auto_")
    return number(path, v, {"lo": 0.0})


def target_entropy(path: str, v, meta):
    """A number or 'auto' (-dim(action))."""
    if v == "auto":
        return v
    if isinstance(v, str):
        raise ConfigError(f"{path}: {v!r} is not allowed; expected a number or 'auto'")
    return number(path, v, {})


def _sizes(path: str, sizes) -> list:
    if (not isinstance(sizes, list) or not sizes
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes)):
        raise ConfigError(f"{path}: expected a non-empty list of positive integers, got {sizes!r}")
    return list(sizes)


def net_arch(path: str, v, meta):
    """Hidden layer sizes: a list, or a table {pi = [...], vf = [...] / qf = [...]}."""
    if isinstance(v, list):
        return _sizes(path, v)
    if isinstance(v, dict):
        allowed = ("pi", "vf", "qf")
        for key, sizes in v.items():
            if key not in allowed:
                raise ConfigError(f"unknown key '{path}.{key}'; allowed keys: {', '.join(allowed)}")
            _sizes(f"{path}.{key}", sizes)
        return {key: list(s) for key, s in v.items()}
    raise ConfigError(f"{path}: expected a list of layer sizes or a table {{pi = [...], vf = [...]}}, got {v!r}")


# --------------------------------------------------------------------------- environment
@dataclass(frozen=True)
class EnvOptions:
    """The environment options (``[rl.env]``), checked.  Built with :meth:`from_dict`."""

    mode: str = opt("residual", "`residual`: U = u_TDC + G (action_scale a_I); `direct`: "
                    "U = action_scale_direct a_I (no TDC in the loop).", "D4, eq. 23",
                    choices=("residual", "direct"))
    action_frame: str = opt("inertial", "Frame of the action: `inertial` a_I = a (U is inertial, D4); "
                            "`body` a_I = R(psi) a, so the action lives in the frame of the observation.",
                            "D4", choices=("inertial", "body"))
    action_scale: float = opt(1.0, "Residual: u_AC = action_scale a (the AC-TDC default).", "D17", lo=0.0)
    action_scale_direct: float = opt(20.0, "Direct: U = action_scale_direct a_I (N; N m for the "
                                     "yaw axis).", "D4", lo=0.0, lo_open=True)
    action_scale_direct_yaw: float | None = opt(None, "Direct on an underactuated vessel (the Otter), whose "
                                                "action is (a_X, a_N): tau = (action_scale_direct a_X, 0, "
                                                "action_scale_direct_yaw a_N) in BODY (N, N m). Required there, "
                                                "refused elsewhere.", "D4", lo=0.0, lo_open=True)
    gain: str = opt("inverse", "G on the residual: Mbar^-1 (`inverse`, eq. 23) or Mbar (`mbar`).", "D17",
                    choices=("inverse", "mbar"))
    tde_recursion: str = opt("applied", "Previous input of the TDE recursion (eq. 17): the TDC's own "
                             "u_TDC or the applied U. `applied` by default: with `own` the TDE cancels a "
                             "constant residual, so the policy acts only through its step-to-step change (D16).",
                             "D16", choices=("own", "applied"))
    include_u_tdc: bool = opt(True, "Append R(psi)^T u_TDC / scale_force to the observation.", "")
    include_last_action: bool = opt(False, "Append the previous action a_(k-1) (0 after a reset).", "")
    w_e: float = opt(0.1, "Weight of ||e||^2 + ||e_dot||^2 in the cost (P = 0.1 I of D22).", "D22", lo=0.0)
    w_u: float = opt(0.1, "Weight of ||a||^2 in the cost.", "D22", lo=0.0)
    termination_penalty: float = opt(100.0, "Subtracted from the reward of the step on which a ship "
                                     "diverges (a negative-reward task must not make ending early attractive).",
                                     "", lo=0.0)
    scale_position: float = opt(1.0, "Observation scale of e (m; rad for e_psi).", "", lo=0.0, lo_open=True)
    scale_velocity: float = opt(1.0, "Observation scale of e_dot and eta_d_dot (m/s; rad/s).", "",
                                lo=0.0, lo_open=True)
    scale_acceleration: float = opt(1.0, "Observation scale of eta_d_ddot (m/s^2; rad/s^2).", "",
                                    lo=0.0, lo_open=True)
    scale_force: float = opt(50.0, "Observation scale of u_TDC (N; N m).", "", lo=0.0, lo_open=True)
    obs_clip: float = opt(100.0, "The scaled observation is clipped to [-obs_clip, obs_clip] (the Box "
                          "bounds): only a ship far off its path gets there.", "", lo=0.0, lo_open=True)

    @classmethod
    def from_dict(cls, data: dict | None, path: str = "rl.env") -> "EnvOptions":
        """The options from a raw ``[rl.env]`` table, each key checked against its spec."""
        return build_section(cls, dict(data or {}), path)

    def to_dict(self) -> dict:
        """Every option by name (what a run folder's config.toml holds), but an unset one (None: TOML has no
        null; :meth:`from_dict` gives it back as the default)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    @property
    def obs_dim(self) -> int:
        """Length of the observation vector on a fully actuated vessel: 14, plus 3 for u_TDC and 3 for the last
        action when included (:func:`acship.rl.obs.obs_size` for the Otter's)."""
        return 14 + 3 * self.include_u_tdc + 3 * self.include_last_action


# --------------------------------------------------------------------------- algorithms
# Defaults are SB3 2.x's own; the research/learning files set rl-baselines3-zoo's tuned values
# on top (docs/RL.md cites the entries).
@dataclass(frozen=True)
class PolicyKwargs:
    """``[rl.<algo>.policy_kwargs]``: only the keys given are passed (unset ones keep SB3's defaults)."""

    net_arch: object = opt(None, "Hidden layer sizes: a list for actor and critic alike, or a table "
                           "{pi = [...], vf = [...]} (PPO) / {pi = [...], qf = [...]} (SAC). Unset: SB3's default "
                           "(PPO [64, 64], SAC [256, 256]).", check=net_arch)
    activation_fn: str | None = opt(None, "Hidden activation; unset: SB3's default (PPO tanh, SAC relu).",
                                    choices=("tanh", "relu", "elu", "leaky_relu", "gelu"))
    log_std_init: float | None = opt(None, "Initial log std of the Gaussian (unset: SB3's default).")
    ortho_init: bool | None = opt(None, "Orthogonal initialisation (PPO only; unset: SB3's default, true).")
    n_critics: int | None = opt(None, "Number of Q networks (SAC only; unset: 2).", lo=1)


def _n_envs():
    return opt(1, "Ships stepped together (the batch of the vector env); --envs overrides.", lo=1)


def _n_timesteps():
    return opt(1_000_000, "Environment steps of a training run; --steps overrides.", lo=1)


def _policy_kwargs():
    return opt({}, "Network options (see policy_kwargs keys).")


@dataclass
class PPOHyper:
    """``[rl.ppo]``: PPO's hyperparameters."""

    n_envs: int = _n_envs()
    n_timesteps: int = _n_timesteps()
    learning_rate: object = opt(3e-4, "Adam step size; a number or 'lin_<x>' (x times the "
                                "remaining progress).", lo=0.0, lo_open=True, check=schedule)
    n_steps: int = opt(2048, "Steps per ship per rollout.", lo=1)
    batch_size: int = opt(64, "Minibatch size.", lo=1)
    n_epochs: int = opt(10, "Epochs per rollout.", lo=1)
    gamma: float = opt(0.99, "Discount factor.", lo=0.0, hi=1.0)
    gae_lambda: float = opt(0.95, "GAE lambda.", lo=0.0, hi=1.0)
    clip_range: object = opt(0.2, "PPO clip range; a number or 'lin_<x>'.", lo=0.0, lo_open=True, check=schedule)
    ent_coef: float = opt(0.0, "Entropy coefficient.", lo=0.0)
    vf_coef: float = opt(0.5, "Value-loss coefficient.", lo=0.0)
    max_grad_norm: float = opt(0.5, "Gradient clipping norm.", lo=0.0, lo_open=True)
    normalize_advantage: bool = opt(True, "Normalise advantages per minibatch.")
    use_sde: bool = opt(False, "Generalised state-dependent exploration (gSDE).")
    sde_sample_freq: int = opt(-1, "Steps between gSDE noise resamples (-1: once per rollout).", lo=-1)
    policy_kwargs: dict = _policy_kwargs()


@dataclass
class SACHyper:
    """``[rl.sac]``: SAC's hyperparameters."""

    n_envs: int = _n_envs()
    n_timesteps: int = _n_timesteps()
    learning_rate: object = opt(3e-4, "Adam step size; a number or 'lin_<x>'.", lo=0.0, lo_open=True,
                                check=schedule)
    buffer_size: int = opt(1_000_000, "Replay buffer size (transitions).", lo=1)
    learning_starts: int = opt(100, "Steps of random actions before learning starts.", lo=0)
    batch_size: int = opt(256, "Minibatch size.", lo=1)
    tau: float = opt(0.005, "Target-network soft update coefficient.", lo=0.0, hi=1.0, lo_open=True)
    gamma: float = opt(0.99, "Discount factor.", lo=0.0, hi=1.0)
    train_freq: int = opt(1, "Update the model every train_freq environment steps.", lo=1)
    gradient_steps: int = opt(1, "Gradient steps per update (-1: as many as environment steps).", lo=-1)
    ent_coef: object = opt("auto", "Entropy coefficient: a number, 'auto' or 'auto_<init>'.", check=ent_coef)
    target_update_interval: int = opt(1, "Gradient steps between target updates.", lo=1)
    target_entropy: object = opt("auto", "Target entropy of the automatic ent_coef ('auto': "
                                 "-dim(action)).", check=target_entropy)
    use_sde: bool = opt(False, "Generalised state-dependent exploration (gSDE).")
    sde_sample_freq: int = opt(-1, "Steps between gSDE noise resamples (-1: once per rollout).", lo=-1)
    use_sde_at_warmup: bool = opt(False, "gSDE instead of uniform sampling before learning starts.")
    policy_kwargs: dict = _policy_kwargs()


#: algorithm -> the spec of its table
ALGO_SPECS = {"ppo": PPOHyper, "sac": SACHyper}
ALGOS = tuple(ALGO_SPECS)


@dataclass
class RLTable:
    """The top of the ``[rl]`` table."""

    algo: str = opt("ppo", "Algorithm; --algo overrides.", choices=ALGOS)
    checkpoint_every: int = opt(10_000, "Environment steps (all ships together) between checkpoints "
                                "(SB3 CheckpointCallback).", lo=1)
    save_replay_buffer: bool = opt(False, "SAC: save the replay buffer with each checkpoint (so --resume "
                                   "continues with it; large).")
    device: str = opt("cpu", "Torch device of the SB3 networks (the ships run on the run config's device).",
                      choices=("cpu", "cuda", "auto"))
    env: dict = opt({}, "Environment options (see the env keys).")
    ppo: dict = opt({}, "PPO hyperparameters.")
    sac: dict = opt({}, "SAC hyperparameters.")


# --------------------------------------------------------------------------- read-only views of the specs
@dataclass(frozen=True)
class Key:
    """One key of a table as its spec declares it: default, kind, allowed range / choices, meaning, decision."""

    default: object
    kind: str              # bool | int | float | str | schedule | ent_coef | target_entropy | net_arch | table
    doc: str
    decision: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple = ()


def keys_of(cls) -> dict[str, Key]:
    """name -> :class:`Key` of every field of the spec dataclass ``cls``."""
    types_ = hints_of(cls)
    out = {}
    for f in fields(cls):
        m = f.metadata
        check = m.get("check")
        tp = plain_type(types_[f.name])
        kind = check.__name__ if check is not None else {dict: "table"}.get(tp, getattr(tp, "__name__", "str"))
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        out[f.name] = Key(default, kind, m.get("doc", ""), m.get("decision", ""), m.get("lo"), m.get("hi"),
                          bool(m.get("lo_open")), tuple(m.get("choices") or ()))
    return out


ENV_KEYS = keys_of(EnvOptions)
POLICY_KWARGS_KEYS = keys_of(PolicyKwargs)
PPO_KEYS = keys_of(PPOHyper)
SAC_KEYS = keys_of(SACHyper)
ALGO_KEYS = {"ppo": PPO_KEYS, "sac": SAC_KEYS}
TOP_KEYS = keys_of(RLTable)


# --------------------------------------------------------------------------- checking
def check_table(path: str, data: dict, spec) -> dict:
    """``data`` checked against the spec dataclass ``spec``, with every default filled in (tables stay raw)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table, got {data!r}")
    obj = build_section(spec, data, path)
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def check_policy_kwargs(path: str, data: dict, algo: str) -> dict:
    """Only the keys that were given (unset ones keep SB3's defaults)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table, got {data!r}")
    allowed = [f.name for f in fields(PolicyKwargs)
               if not (algo == "sac" and f.name == "ortho_init") and not (algo == "ppo" and f.name == "n_critics")]
    for name in data:
        if name not in allowed:
            raise ConfigError(f"unknown key '{path}.{name}' in {path}; allowed keys: {', '.join(allowed)}")
    out = {name: check_field(PolicyKwargs, name, f"{path}.{name}", v) for name, v in data.items()}
    arch = out.get("net_arch")
    if isinstance(arch, dict):
        want = {"ppo": ("pi", "vf"), "sac": ("pi", "qf")}[algo]
        for key in arch:
            if key not in want:
                raise ConfigError(f"unknown key '{path}.net_arch.{key}' for {algo}; allowed keys: {', '.join(want)}")
    return out


@dataclass
class RLSettings:
    """The whole `[rl]` table, checked, with the chosen algorithm's hyperparameters resolved."""

    algo: str
    checkpoint_every: int
    save_replay_buffer: bool
    device: str
    env: EnvOptions
    hyper: dict                      # the chosen algorithm's table, every key filled in
    tables: dict = field(default_factory=dict)   # every algorithm's checked table (for the saved config)

    def to_dict(self) -> dict:
        """The resolved `[rl]` table (what a run folder's config.toml holds)."""
        out = {"algo": self.algo, "checkpoint_every": self.checkpoint_every,
               "save_replay_buffer": self.save_replay_buffer, "device": self.device,
               "env": self.env.to_dict()}
        for name, table in self.tables.items():
            out[name] = _toml_clean(table)
        return out


def _toml_clean(d: dict) -> dict:
    """TOML has no null: drop unset entries."""
    return {k: _toml_clean(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}


def parse_rl(raw: dict | None, algo: str | None = None, mode: str | None = None, steps: int | None = None,
             envs: int | None = None) -> RLSettings:
    """Check a raw `[rl]` table; the CLI's --algo, --mode, --steps, --envs override it (checked alike)."""
    raw = dict(raw or {})
    top = check_table("rl", raw, RLTable)
    if algo is not None:
        top["algo"] = check_field(RLTable, "algo", "--algo", algo)
    env_raw = dict(top["env"])
    if mode is not None:
        env_raw["mode"] = check_field(EnvOptions, "mode", "--mode", mode)
    env = EnvOptions.from_dict(env_raw)
    tables = {}
    for name, spec in ALGO_SPECS.items():
        t = check_table(f"rl.{name}", top[name], spec)
        t["policy_kwargs"] = check_policy_kwargs(f"rl.{name}.policy_kwargs", t["policy_kwargs"], name)
        tables[name] = t
    hyper = dict(tables[top["algo"]])
    spec = ALGO_SPECS[top["algo"]]
    if steps is not None:
        hyper["n_timesteps"] = check_field(spec, "n_timesteps", "--steps", steps)
    if envs is not None:
        hyper["n_envs"] = check_field(spec, "n_envs", "--envs", envs)
    tables[top["algo"]] = hyper
    return RLSettings(top["algo"], top["checkpoint_every"], top["save_replay_buffer"], top["device"], env,
                      hyper, tables)


def checkpoint_params(params: dict, kind: str, keys, needs: str) -> tuple[str, dict]:
    """(checkpoint path, the other keys) of a trained-policy controller's ``controller.params`` (kind
    ``policy``, ``apg``): every key one of ``keys``, ``checkpoint`` a non-empty path; ``needs`` says what the
    path names, with an example (one-line :class:`ConfigError` naming the key otherwise)."""
    for name in params:
        if name not in keys:
            raise ConfigError(f"unknown key 'controller.params.{name}' for controller.kind {kind!r}; "
                              f"allowed keys: {', '.join(keys)}")
    rest = dict(params)
    ck = rest.pop("checkpoint", None)
    if not isinstance(ck, str) or not ck:
        raise ConfigError(f"controller.params.checkpoint: controller.kind {kind!r} needs the path of {needs}")
    return ck, rest


def split_rl_table(raw: dict) -> tuple[dict, dict]:
    """(run-config part, `[rl]` table) of a raw learning config (:func:`acship.config.load.split_table`)."""
    return split_table(raw, "rl")


def keys_markdown() -> str:
    """The docs/RL.md key table, from the field specs (tests check that every row is there)."""
    rows = []
    for prefix, spec in (("rl", RLTable), ("rl.env", EnvOptions), ("rl.ppo", PPOHyper), ("rl.sac", SACHyper),
                         ("rl.<algo>.policy_kwargs", PolicyKwargs)):
        rows += spec_rows(spec, prefix, tables=False)
    return rows_markdown(rows, decision_column=False)
