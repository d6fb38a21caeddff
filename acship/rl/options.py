"""The `[rl]` table of research/learning/rl_*.toml: environment options and SB3 hyperparameters.

Pure Python (no torch, no gymnasium), so a bad file fails before anything heavy is imported
or written.  The table is not part of acship's RunConfig schema: a learning config is a run
config (its plant, disturbance, path and TDC gains, usually through ``base = ...``) plus this
one table, which :func:`split_rl_table` takes off before the run config is validated.

Every key is declared once in a :class:`Key` table below (default, type, range, meaning);
:func:`parse_rl` checks a raw table against it and fails with one line naming the key, as
acship's config does (``rl.ppo.gamma: 1.5 is out of range; allowed [0.0, 1.0]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from ..config import ConfigError
from ..config.docs import decision_refs


@dataclass(frozen=True)
class Key:
    """One key of a table: default, kind, allowed range / choices, meaning, decision."""

    default: object
    kind: str              # bool | int | float | str | schedule | ent_coef | target_entropy | net_arch | table
    doc: str
    decision: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple = ()


# --------------------------------------------------------------------------- environment
ENV_KEYS: dict[str, Key] = {
    "mode": Key("residual", "str", "`residual`: U = u_TDC + G (action_scale a_I); `direct`: "
                "U = action_scale_direct a_I (no TDC in the loop).", "D4, eq. 23",
                choices=("residual", "direct")),
    "action_frame": Key("inertial", "str", "Frame of the action: `inertial` a_I = a (U is inertial, D4); "
                        "`body` a_I = R(psi) a, so the action lives in the frame of the observation.",
                        "D4", choices=("inertial", "body")),
    "action_scale": Key(1.0, "float", "Residual: u_AC = action_scale a (the AC-TDC default).", "D17", lo=0.0),
    "action_scale_direct": Key(20.0, "float", "Direct: U = action_scale_direct a_I (N; N m for the "
                               "yaw axis).", "D4", lo=0.0, lo_open=True),
    "gain": Key("inverse", "str", "G on the residual: Mbar^-1 (`inverse`, eq. 23) or Mbar (`mbar`).", "D17",
                choices=("inverse", "mbar")),
    "tde_recursion": Key("applied", "str", "Previous input of the TDE recursion (eq. 17): the TDC's own "
                         "u_TDC or the applied U. `applied` by default: with `own` the TDE cancels a "
                         "constant residual, so the policy acts only through its step-to-step change (D16).",
                         "D16", choices=("own", "applied")),
    "include_u_tdc": Key(True, "bool", "Append R(psi)^T u_TDC / scale_force to the observation.", ""),
    "include_last_action": Key(False, "bool", "Append the previous action a_(k-1) (0 after a reset).",
                               ""),
    "w_e": Key(0.1, "float", "Weight of ||e||^2 + ||e_dot||^2 in the cost (P = 0.1 I of D22).", "D22", lo=0.0),
    "w_u": Key(0.1, "float", "Weight of ||a||^2 in the cost.", "D22", lo=0.0),
    "termination_penalty": Key(100.0, "float", "Subtracted from the reward of the step on which a ship "
                               "diverges (a negative-reward task must not make ending early attractive).",
                               "", lo=0.0),
    "scale_position": Key(1.0, "float", "Observation scale of e (m; rad for e_psi).", "",
                          lo=0.0, lo_open=True),
    "scale_velocity": Key(1.0, "float", "Observation scale of e_dot and eta_d_dot (m/s; rad/s).", "",
                          lo=0.0, lo_open=True),
    "scale_acceleration": Key(1.0, "float", "Observation scale of eta_d_ddot (m/s^2; rad/s^2).", "",
                              lo=0.0, lo_open=True),
    "scale_force": Key(50.0, "float", "Observation scale of u_TDC (N; N m).", "", lo=0.0, lo_open=True),
    "obs_clip": Key(100.0, "float", "The scaled observation is clipped to [-obs_clip, obs_clip] (the Box "
                    "bounds): only a ship far off its path gets there.", "", lo=0.0, lo_open=True),
}

# --------------------------------------------------------------------------- algorithms
# Defaults are SB3 2.x's own; the research/learning files set rl-baselines3-zoo's tuned values
# on top (docs/RL.md cites the entries).
POLICY_KWARGS_KEYS: dict[str, Key] = {
    "net_arch": Key(None, "net_arch", "Hidden layer sizes: a list for actor and critic alike, or a table "
                    "{pi = [...], vf = [...]} (PPO) / {pi = [...], qf = [...]} (SAC). Unset: SB3's default "
                    "(PPO [64, 64], SAC [256, 256])."),
    "activation_fn": Key(None, "str", "Hidden activation; unset: SB3's default (PPO tanh, SAC relu).",
                         choices=("tanh", "relu", "elu", "leaky_relu", "gelu")),
    "log_std_init": Key(None, "float", "Initial log std of the Gaussian (unset: SB3's default)."),
    "ortho_init": Key(None, "bool", "Orthogonal initialisation (PPO only; unset: SB3's default, true)."),
    "n_critics": Key(None, "int", "Number of Q networks (SAC only; unset: 2).", lo=1),
}

PPO_KEYS: dict[str, Key] = {
    "n_envs": Key(1, "int", "Ships stepped together (the batch of the vector env); --envs overrides.", lo=1),
    "n_timesteps": Key(1_000_000, "int", "Environment steps of a training run; --steps overrides.", lo=1),
    "learning_rate": Key(3e-4, "schedule", "Adam step size; a number or 'lin_<x>' (x times the "
                         "remaining progress).", lo=0.0, lo_open=True),
    "n_steps": Key(2048, "int", "Steps per ship per rollout.", lo=1),
    "batch_size": Key(64, "int", "Minibatch size.", lo=1),
    "n_epochs": Key(10, "int", "Epochs per rollout.", lo=1),
    "gamma": Key(0.99, "float", "Discount factor.", lo=0.0, hi=1.0),
    "gae_lambda": Key(0.95, "float", "GAE lambda.", lo=0.0, hi=1.0),
    "clip_range": Key(0.2, "schedule", "PPO clip range; a number or 'lin_<x>'.", lo=0.0, lo_open=True),
    "ent_coef": Key(0.0, "float", "Entropy coefficient.", lo=0.0),
    "vf_coef": Key(0.5, "float", "Value-loss coefficient.", lo=0.0),
    "max_grad_norm": Key(0.5, "float", "Gradient clipping norm.", lo=0.0, lo_open=True),
    "normalize_advantage": Key(True, "bool", "Normalise advantages per minibatch."),
    "use_sde": Key(False, "bool", "Generalised state-dependent exploration (gSDE)."),
    "sde_sample_freq": Key(-1, "int", "Steps between gSDE noise resamples (-1: once per rollout).", lo=-1),
    "policy_kwargs": Key({}, "table", "Network options (see policy_kwargs keys)."),
}

SAC_KEYS: dict[str, Key] = {
    "n_envs": Key(1, "int", "Ships stepped together (the batch of the vector env); --envs overrides.", lo=1),
    "n_timesteps": Key(1_000_000, "int", "Environment steps of a training run; --steps overrides.", lo=1),
    "learning_rate": Key(3e-4, "schedule", "Adam step size; a number or 'lin_<x>'.", lo=0.0, lo_open=True),
    "buffer_size": Key(1_000_000, "int", "Replay buffer size (transitions).", lo=1),
    "learning_starts": Key(100, "int", "Steps of random actions before learning starts.", lo=0),
    "batch_size": Key(256, "int", "Minibatch size.", lo=1),
    "tau": Key(0.005, "float", "Target-network soft update coefficient.", lo=0.0, hi=1.0, lo_open=True),
    "gamma": Key(0.99, "float", "Discount factor.", lo=0.0, hi=1.0),
    "train_freq": Key(1, "int", "Update the model every train_freq environment steps.", lo=1),
    "gradient_steps": Key(1, "int", "Gradient steps per update (-1: as many as environment steps).", lo=-1),
    "ent_coef": Key("auto", "ent_coef", "Entropy coefficient: a number, 'auto' or 'auto_<init>'."),
    "target_update_interval": Key(1, "int", "Gradient steps between target updates.", lo=1),
    "target_entropy": Key("auto", "target_entropy", "Target entropy of the automatic ent_coef ('auto': "
                          "-dim(action))."),
    "use_sde": Key(False, "bool", "Generalised state-dependent exploration (gSDE)."),
    "sde_sample_freq": Key(-1, "int", "Steps between gSDE noise resamples (-1: once per rollout).", lo=-1),
    "use_sde_at_warmup": Key(False, "bool", "gSDE instead of uniform sampling before learning starts."),
    "policy_kwargs": Key({}, "table", "Network options (see policy_kwargs keys)."),
}

ALGO_KEYS = {"ppo": PPO_KEYS, "sac": SAC_KEYS}
ALGOS = tuple(ALGO_KEYS)

TOP_KEYS: dict[str, Key] = {
    "algo": Key("ppo", "str", "Algorithm; --algo overrides.", choices=ALGOS),
    "checkpoint_every": Key(10_000, "int", "Environment steps (all ships together) between checkpoints "
                            "(SB3 CheckpointCallback).", lo=1),
    "save_replay_buffer": Key(False, "bool", "SAC: save the replay buffer with each checkpoint (so --resume "
                              "continues with it; large)."),
    "device": Key("cpu", "str", "Torch device of the SB3 networks (the ships run on the run config's device).",
                  choices=("cpu", "cuda", "auto")),
    "env": Key({}, "table", "Environment options (see the env keys)."),
    "ppo": Key({}, "table", "PPO hyperparameters."),
    "sac": Key({}, "table", "SAC hyperparameters."),
}


# --------------------------------------------------------------------------- checking
def _range_text(k: Key) -> str:
    lb = "(" if k.lo_open or k.lo is None else "["
    return f"{lb}{'-inf' if k.lo is None else k.lo}, {'inf' if k.hi is None else k.hi}]"


def _number(path: str, v, k: Key, integer: bool):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{path}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if isinstance(v, float) and not math.isfinite(v):
        raise ConfigError(f"{path}: must be a finite number, got {v!r}")
    if integer:
        if isinstance(v, float) and not v.is_integer():
            raise ConfigError(f"{path}: expected an integer, got {v!r}")
        v = int(v)
    else:
        v = float(v)
    if (k.lo is not None and (v <= k.lo if k.lo_open else v < k.lo)) or (k.hi is not None and v > k.hi):
        raise ConfigError(f"{path}: {v!r} is out of range; allowed {_range_text(k)}")
    return v


def _prefixed(path: str, v, prefix: str, k: Key):
    """'auto', 'auto_<x>' (x > 0) or 'lin_<x>' style strings."""
    try:
        x = float(v[len(prefix):])
    except ValueError:
        x = float("nan")
    if not math.isfinite(x) or x <= 0:
        raise ConfigError(f"{path}: {v!r} is not allowed; expected '{prefix}<number > 0>'")
    return v


def check_value(path: str, v, k: Key):
    kind = k.kind
    if kind == "bool":
        if not isinstance(v, bool):
            raise ConfigError(f"{path}: expected true or false, got {v!r}")
        return v
    if kind in ("int", "float"):
        return _number(path, v, k, kind == "int")
    if kind == "str":
        if not isinstance(v, str):
            raise ConfigError(f"{path}: expected a string, got {v!r}")
        if k.choices and v not in k.choices:
            raise ConfigError(f"{path}: {v!r} is not allowed; allowed values: "
                              + ", ".join(repr(c) for c in k.choices))
        return v
    if kind == "schedule":
        if isinstance(v, str):
            if not v.startswith("lin_"):
                raise ConfigError(f"{path}: {v!r} is not allowed; expected a number or 'lin_<number>'")
            return _prefixed(path, v, "lin_", k)
        return _number(path, v, k, False)
    if kind == "ent_coef":
        if v == "auto":
            return v
        if isinstance(v, str):
            if not v.startswith("auto_"):
                raise ConfigError(f"{path}: {v!r} is not allowed; expected a number >= 0, 'auto' or 'auto_<number>'")
            return _prefixed(path, v, "auto_", k)
        return _number(path, v, Key(0.0, "float", "", lo=0.0), False)
    if kind == "target_entropy":
        if v == "auto":
            return v
        if isinstance(v, str):
            raise ConfigError(f"{path}: {v!r} is not allowed; expected a number or 'auto'")
        return _number(path, v, Key(0.0, "float", ""), False)
    if kind == "net_arch":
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
    if kind == "table":
        if not isinstance(v, dict):
            raise ConfigError(f"{path}: expected a table, got {v!r}")
        return v
    raise AssertionError(kind)  # pragma: no cover


def _sizes(path: str, sizes) -> list:
    if (not isinstance(sizes, list) or not sizes
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes)):
        raise ConfigError(f"{path}: expected a non-empty list of positive integers, got {sizes!r}")
    return list(sizes)


def check_table(path: str, data: dict, keys: dict[str, Key]) -> dict:
    """``data`` checked against ``keys``, with every default filled in (tables stay raw)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table, got {data!r}")
    for name in data:
        if name not in keys:
            raise ConfigError(f"unknown key '{path}.{name}' in {path}; allowed keys: {', '.join(keys)}")
    out = {}
    for name, k in keys.items():
        if name in data:
            out[name] = check_value(f"{path}.{name}", data[name], k)
        elif isinstance(k.default, (dict, list)):
            out[name] = type(k.default)(k.default)
        else:
            out[name] = k.default
    return out


def check_policy_kwargs(path: str, data: dict, algo: str) -> dict:
    """Only the keys that were given (unset ones keep SB3's defaults)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table, got {data!r}")
    allowed = [n for n in POLICY_KWARGS_KEYS
               if not (algo == "sac" and n == "ortho_init") and not (algo == "ppo" and n == "n_critics")]
    for name in data:
        if name not in allowed:
            raise ConfigError(f"unknown key '{path}.{name}' in {path}; allowed keys: {', '.join(allowed)}")
    out = {name: check_value(f"{path}.{name}", v, POLICY_KWARGS_KEYS[name]) for name, v in data.items()}
    arch = out.get("net_arch")
    if isinstance(arch, dict):
        want = {"ppo": ("pi", "vf"), "sac": ("pi", "qf")}[algo]
        for key in arch:
            if key not in want:
                raise ConfigError(f"unknown key '{path}.net_arch.{key}' for {algo}; allowed keys: {', '.join(want)}")
    return out


# --------------------------------------------------------------------------- typed views
@dataclass(frozen=True)
class EnvOptions:
    """The environment options (ENV_KEYS), checked.  Built with :meth:`from_dict`."""

    mode: str = ENV_KEYS["mode"].default
    action_frame: str = ENV_KEYS["action_frame"].default
    action_scale: float = ENV_KEYS["action_scale"].default
    action_scale_direct: float = ENV_KEYS["action_scale_direct"].default
    gain: str = ENV_KEYS["gain"].default
    tde_recursion: str = ENV_KEYS["tde_recursion"].default
    include_u_tdc: bool = ENV_KEYS["include_u_tdc"].default
    include_last_action: bool = ENV_KEYS["include_last_action"].default
    w_e: float = ENV_KEYS["w_e"].default
    w_u: float = ENV_KEYS["w_u"].default
    termination_penalty: float = ENV_KEYS["termination_penalty"].default
    scale_position: float = ENV_KEYS["scale_position"].default
    scale_velocity: float = ENV_KEYS["scale_velocity"].default
    scale_acceleration: float = ENV_KEYS["scale_acceleration"].default
    scale_force: float = ENV_KEYS["scale_force"].default
    obs_clip: float = ENV_KEYS["obs_clip"].default

    @classmethod
    def from_dict(cls, data: dict | None, path: str = "rl.env") -> "EnvOptions":
        return cls(**check_table(path, dict(data or {}), ENV_KEYS))

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def obs_dim(self) -> int:
        return 14 + 3 * self.include_u_tdc + 3 * self.include_last_action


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
    top = check_table("rl", raw, TOP_KEYS)
    if algo is not None:
        top["algo"] = check_value("--algo", algo, TOP_KEYS["algo"])
    env_raw = dict(top["env"])
    if mode is not None:
        env_raw["mode"] = check_value("--mode", mode, ENV_KEYS["mode"])
    env = EnvOptions.from_dict(env_raw)
    tables = {}
    for name, keys in ALGO_KEYS.items():
        t = check_table(f"rl.{name}", top[name], keys)
        t["policy_kwargs"] = check_policy_kwargs(f"rl.{name}.policy_kwargs", t["policy_kwargs"], name)
        tables[name] = t
    hyper = dict(tables[top["algo"]])
    if steps is not None:
        hyper["n_timesteps"] = check_value("--steps", steps, Key(1, "int", "", lo=1))
    if envs is not None:
        hyper["n_envs"] = check_value("--envs", envs, Key(1, "int", "", lo=1))
    tables[top["algo"]] = hyper
    return RLSettings(top["algo"], top["checkpoint_every"], top["save_replay_buffer"], top["device"], env,
                      hyper, tables)


def split_rl_table(raw: dict) -> tuple[dict, dict]:
    """(run-config part, `[rl]` table) of a raw learning config."""
    raw = dict(raw)
    rl = raw.pop("rl", {})
    if not isinstance(rl, dict):
        raise ConfigError(f"rl: expected a table, got {rl!r}")
    return raw, rl


def keys_markdown() -> str:
    """The docs/RL.md key table (tests check that every row is there)."""
    lines = ["| key | default | meaning |", "|---|---|---|"]

    def rows(prefix, keys):
        for name, k in keys.items():
            if k.kind == "table":
                continue
            doc = k.doc
            if k.choices:
                doc += " One of: " + ", ".join(f"`{c}`" for c in k.choices) + "."
            if k.lo is not None or k.hi is not None:
                doc += f" Range {_range_text(k)}."
            if decision_refs(k.decision):
                doc += f" ({decision_refs(k.decision)})"
            doc = doc.replace("|", "\\|")          # a literal | inside a markdown table cell
            lines.append(f"| `{prefix}.{name}` | `{k.default!r}` | {doc} |")

    rows("rl", TOP_KEYS)
    rows("rl.env", ENV_KEYS)
    rows("rl.ppo", PPO_KEYS)
    rows("rl.sac", SAC_KEYS)
    rows("rl.<algo>.policy_kwargs", POLICY_KWARGS_KEYS)
    return "\n".join(lines) + "\n"
