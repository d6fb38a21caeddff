"""Typed run configuration, loaded from TOML and validated at load.

Every field is a dataclass field with a docstring-like ``doc``, the spec
decision it implements (``decision``) and, where it applies, the allowed
choices or range.  :func:`load_config` rejects unknown keys (naming the key
and the keys allowed there), wrong types and out-of-range values (naming the
field and the allowed values).  ``--set a.b=VALUE`` overrides use the same
validation.  :func:`config_to_toml` writes the resolved config back.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_origin


class ConfigError(ValueError):
    """A config value or key is not allowed; the message names the field."""


def opt(default, doc: str, decision: str = "", choices: tuple | None = None,
        lo: float | None = None, hi: float | None = None, lo_open: bool = False,
        length: int | None = None):
    """A documented config field.  ``lo``/``hi`` bound numbers (and every
    element of a list of numbers); ``lo_open`` makes the lower bound strict;
    ``length`` fixes a list's length (a scalar given for it is broadcast)."""
    meta = dict(doc=doc, decision=decision, choices=choices, lo=lo, hi=hi,
                lo_open=lo_open, length=length)
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        return field(default_factory=lambda d=default: copy.deepcopy(d), metadata=meta)
    return field(default=default, metadata=meta)


def sub(cls, doc: str):
    return field(default_factory=cls, metadata=dict(doc=doc))


# --------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------

@dataclass
class SimConfig:
    dt: float = opt(0.02, "Control sample time h in s.", "D6", lo=0.0, lo_open=True)
    duration: float = opt(30.0, "Episode length in s (T = round(duration / dt) steps).", "D10",
                          lo=0.0, lo_open=True)
    substeps: int = opt(1, "RK4 steps per control step (zero-order hold over the step).", "D6", lo=1)
    position_bound: float = opt(1.0e3, "A ship whose |x|, |y| or |psi| exceeds this is marked diverged.",
                                "issue 2", lo=0.0, lo_open=True)
    velocity_bound: float = opt(1.0e3, "A ship whose |u|, |v| or |r| exceeds this is marked diverged.",
                                "issue 2", lo=0.0, lo_open=True)


@dataclass
class PlantConfig:
    inertia: str = opt("paper", "Inertia preset M.", "D1", choices=("paper", "skjetne2004"))
    damping: str = opt("paper", "Damping preset D(nu).", "D3", choices=("paper", "skjetne2004"))
    inertia_matrix: list = opt([], "User-given 3x3 inertia M (symmetric, m12 = m13 = 0); "
                               "empty = the preset.", "D1")
    inertia_scale: float = opt(1.0, "Multiplies M (a loaded ship is heavier).", "D1", lo=0.0, lo_open=True)
    damping_coefficients: dict = opt({}, "Per-entry damping overrides, e.g. {d11 = [c0, c_abs_u, c_u2]}, "
                                     "{d22 = [c0, c_abs_v, c_abs_r]} (same for d23, d32, d33).", "D3")


@dataclass
class DisturbanceConfig:
    frame: str = opt("paper-eq1", "How Gamma enters the plant.", "D5",
                     choices=("paper-eq1", "inertial-force", "body-force"))
    deterministic_windows: list = opt([], "[[t0, t1], ...] windows (s) where eq. 53 is on.", "D7, D8")
    stochastic_windows: list = opt([], "[[t0, t1], ...] windows (s) of the Wiener part.", "D8")
    stochastic_delta: list = opt([], "[[Du, Dv, Dr], ...]: Delta in each stochastic window.", "D8, D9")
    delta_scale: float = opt(1.0, "Multiplies every Delta (amplitude studies).", "D8", lo=0.0)
    deterministic_scale: float = opt(1.0, "Multiplies the eq. 53 part.", "D7", lo=0.0)


@dataclass
class PathConfig:
    # no static choices: a user-registered path (acship.paths.register_path) is allowed too;
    # _cross_check validates the name against the registry.
    kind: str = opt("circle", "Reference path, a registered name; built in: `circle` (case 1), "
                    "`sine` (case 2), `line`, `figure8`.", "D10")
    params: dict = opt({}, "Path parameters; see the path's class for the keys "
                       "(circle: radius, omega, psi0, psi_rate, x0, y0).", "D10")


@dataclass
class InitialConfig:
    offset: list = opt([0.0, 0.0, 0.0], "eta(0) = eta_d(0) + offset (m, m, rad).", "D11", length=3)
    nu0: list = opt([0.0, 0.0, 0.0], "nu(0) (m/s, m/s, rad/s).", "D11", length=3)


@dataclass
class LearnerConfig:
    actor: str = opt("network", "The AC channel: the HDP actor network, or a fixed non-learning "
                     "law u_AC = K (e + e_dot) per axis (ablation i).", "D20, issue 6",
                     choices=("network", "fixed-pd"))
    fixed_gain: list = opt([1.0, 1.0, 1.0], "K of the fixed-pd actor.", "issue 6", length=3)
    action_scale: float = opt(1.0, "u_AC = action_scale * a, a in (-1, 1)^3.", "D17", lo=0.0)
    gain: str = opt("inverse", "Gain on u_AC in eq. 23.", "D17", choices=("inverse", "mbar"))
    actor_hidden: list = opt([10], "Actor hidden layer sizes.", "D20")
    critic_hidden: list = opt([12], "Critic hidden layer sizes.", "D20")
    bias: bool = opt(False, "Biases in every layer.", "D19, D29")
    init_range: float = opt(0.2, "Initial weights uniform on [-init_range, init_range].", "D21", lo=0.0)
    rule: str = opt("paper", "Which layers learn: 'paper' only the output layers, 'backprop' all.",
                    "D21, D29", choices=("paper", "backprop"))
    critic_target: str = opt("hdp", "Which term of e_c learns.", "D23", choices=("hdp", "direct-hdp"))
    critic_step: str = opt("nlms", "Critic step rule.", "D25", choices=("nlms", "plain"))
    actor_step: str = opt("plain", "Actor step rule.", "D25", choices=("plain", "nlms"))
    actor_gradient: str = opt("exact", "Actor output sigma' kept, or dropped as eq. 47 prints.", "D24",
                              choices=("exact", "eq47-literal"))
    weight_renorm: bool = opt(False, "Divide a stepped matrix by its max |w| when that exceeds "
                              "renorm_threshold.", "D25")
    renorm_threshold: float = opt(1.5, "Threshold of weight_renorm.", "D25", lo=0.0, lo_open=True)
    nlms_eps: float = opt(1e-8, "eps of the nlms step.", "D25", lo=0.0, lo_open=True)
    n_c: int = opt(100, "Critic inner-step cap.", "D26", lo=0)
    tol_c: float = opt(1e-6, "Critic tolerance T_c on E_c = e_c^2 / 2.", "D26", lo=0.0)
    n_a: int = opt(70, "Actor inner-step cap.", "D26", lo=0)
    tol_a: float = opt(1e-6, "Actor tolerance T_a on E_a = e_a^2 / 2.", "D26", lo=0.0)
    zeta: float = opt(0.92, "Discount factor.", "D23", lo=0.0, hi=1.0, lo_open=True)
    reward_weight: float = opt(0.1, "P = reward_weight * I.", "D22", lo=0.0)
    lr_start: float = opt(0.2, "rho(0) for actor and critic.", "D28", lo=0.0)
    lr_decrement: float = opt(0.01, "rho drops by this every lr_every steps.", "D28", lo=0.0)
    lr_every: int = opt(5, "Control steps between learning-rate drops.", "D28", lo=1)
    lr_floor: float = opt(0.005, "Lowest learning rate.", "D28", lo=0.0)
    implementation: str = opt("auto", "'auto' takes the fast exact path when the rule allows it "
                              "(issue 7), 'generic' forces the autograd path.", "issue 7",
                              choices=("auto", "generic", "fast"))
    early_exit: str = opt("auto", "End an inner loop once every ship has stopped: 'auto' on CPU only "
                          "(a free check there; on CUDA it would sync), 'never' runs the full budget.",
                          "issue 7", choices=("auto", "always", "never"))


@dataclass
class ControllerConfig:
    kind: str = opt("tdc", "Controller (registered name: 'tdc', 'actdc', or one a user registers).", "D12, eq. 23")
    mbar: list = opt([1.0, 1.0, 1.0], "Diagonal of Mbar.", "D12", length=3, lo=0.0, lo_open=True)
    kp: list = opt([2.0, 2.0, 2.0], "Diagonal of Kp.", "D12", length=3, lo=0.0)
    kd: list = opt([2.0, 2.0, 2.0], "Diagonal of Kd.", "D12", length=3, lo=0.0)
    velocity: str = opt("difference", "eta_dot from the backward difference of eta, or R(psi) nu.",
                        "D13", choices=("difference", "measured"))
    tde_recursion: str = opt("own", "Previous input in eq. 17: the controller's own u_TDC or the "
                             "applied U.", "D16", choices=("own", "applied"))
    learner: LearnerConfig = sub(LearnerConfig, "Actor-critic settings (kind = 'actdc').")


@dataclass
class SensorConfig:
    enabled: bool = opt(False, "Measure eta with noise (else the controller sees the truth).", "D30")
    sigma_p: float = opt(0.05, "Position noise std on x and y (m).", "D30", lo=0.0)
    sigma_psi_deg: float = opt(1.0, "Heading noise std (deg).", "D30", lo=0.0)
    rate_divisor: int = opt(1, "A new measurement every rate_divisor control steps (held between).",
                            "issue 5", lo=1)
    dropout: float = opt(0.0, "Probability that a measurement is lost (the last one is held; the EKF "
                         "skips its update). The sample at t = 0 is never lost.", "issue 5", lo=0.0, hi=1.0)
    heading_wrap: bool = opt(True, "The compass reports psi wrapped to [-pi, pi) (recorded so in z); "
                             "without an estimator the controller sees it unwrapped again (D15).",
                             "D15, issue 5")


@dataclass
class EstimatorConfig:
    kind: str = opt("none", "State estimator fed to the controller.", "D30", choices=("none", "ekf"))
    backend: str = opt("torch", "EKF implementation: batched torch, or filterpy (reference, loops "
                       "over ships).", "issue 5", choices=("torch", "filterpy"))
    process_noise: list = opt([0.3, 0.3, 0.3], "Std of the white acceleration noise driving nu, "
                              "entering like Gamma_tilde (Delta of D8, in the disturbance.frame of D5).",
                              "D5, D8, issue 5", length=3, lo=0.0)
    position_process_noise: float = opt(1e-6, "Small extra white-noise std (per sqrt s) on x, y, psi "
                                        "(keeps P regular).", "issue 5", lo=0.0)
    bias: bool = opt(False, "Augment the state with a random-walk disturbance bias b (Gamma's units and "
                     "frame, D5); the model is then driven by Gamma = b.", "issue 5")
    bias_noise: float = opt(0.05, "Std of the bias random walk (per sqrt s).", "issue 5", lo=0.0)
    bias_p0: float = opt(0.1, "Initial std of the bias.", "issue 5", lo=0.0, lo_open=True)
    init: str = opt("measurement", "Initial estimate: 'measurement' eta_hat(0) = z(0) with P_eta(0) = R, "
                    "'truth' eta_hat(0) = eta(0) with P_eta(0) from p0_position, p0_heading_deg; "
                    "nu_hat(0) = initial.nu0 in both.", "D11, issue 5", choices=("measurement", "truth"))
    p0_position: float = opt(0.01, "Initial std of x, y (m) with init = 'truth'.", "issue 5",
                             lo=0.0, lo_open=True)
    p0_heading_deg: float = opt(0.5, "Initial std of psi (deg) with init = 'truth'.", "issue 5",
                                lo=0.0, lo_open=True)
    p0_velocity: float = opt(0.01, "Initial std of u, v (m/s) and r (rad/s).", "issue 5", lo=0.0, lo_open=True)
    measurement_noise: list = opt([], "Filter's measurement stds [sigma_x (m), sigma_y (m), sigma_psi (deg)]; "
                                  "empty = the sensors' (sensors.sigma_p, sensors.sigma_psi_deg).", "D30",
                                  lo=0.0)
    measurement_floor: float = opt(1e-4, "Lower bound on each filter measurement std (m for x, y; rad for "
                                   "psi), so that a noise-free sensor still gives an invertible S.",
                                   "issue 5", lo=0.0, lo_open=True)


@dataclass
class RecordConfig:
    every: int = opt(1, "Keep every n-th time sample of the per-step arrays (metrics always use "
                     "every step).", "issue 7", lo=1)
    ships: list = opt([0, 1, 2, 3], "Ships whose output weights are recorded over time.", "issue 3")
    trajectories: bool = opt(True, "Write trajectory.npz.", "issue 2")


@dataclass
class LogConfig:
    tensorboard: bool = opt(False, "Write TensorBoard events under the run folder.", "issue 3")
    ship: int = opt(0, "Ship whose per-step scalars and weights are logged.", "issue 3", lo=0)
    every: int = opt(1, "Log scalars every n control steps.", "issue 3", lo=1)


@dataclass
class MetricsConfig:
    t_after: float = opt(5.0, "Second metric window: samples with t_k >= t_after.", "D31", lo=0.0)


@dataclass
class RunConfig:
    name: str = opt("run", "A label for the run.")
    seed: int = opt(0, "Seed of every random stream (noise, weights).", "issue 2", lo=0)
    batch: int = opt(1, "Ships simulated at once (B).", "issue 2", lo=1)
    device: str = opt("cpu", "Torch device.", "issue 2", choices=("cpu", "cuda"))
    dtype: str = opt("float64", "Torch dtype.", "D6", choices=("float64", "float32"))
    threads: int = opt(1, "torch intra-op threads for a CPU run (0 = torch's default). One is fastest for "
                       "these small per-step tensors on a small machine; batch over ships instead.", "issue 7",
                       lo=0)
    sim: SimConfig = sub(SimConfig, "Time grid and divergence bounds.")
    plant: PlantConfig = sub(PlantConfig, "CyberShip II parameters.")
    disturbance: DisturbanceConfig = sub(DisturbanceConfig, "Gamma of eq. 3, 4, 53.")
    path: PathConfig = sub(PathConfig, "Reference path.")
    initial: InitialConfig = sub(InitialConfig, "Initial state.")
    controller: ControllerConfig = sub(ControllerConfig, "Controller.")
    sensors: SensorConfig = sub(SensorConfig, "Measurement noise.")
    estimator: EstimatorConfig = sub(EstimatorConfig, "State estimator.")
    record: RecordConfig = sub(RecordConfig, "What is recorded.")
    log: LogConfig = sub(LogConfig, "TensorBoard logging.")
    metrics: MetricsConfig = sub(MetricsConfig, "Metric windows.")

    @property
    def steps(self) -> int:
        return int(round(self.sim.duration / self.sim.dt))


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------

def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_number(path: str, value, meta) -> float:
    lo, hi, lo_open = meta.get("lo"), meta.get("hi"), meta.get("lo_open")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {value!r}")
    bad = (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi)
    if bad:
        lo_s = "-inf" if lo is None else repr(lo)
        hi_s = "inf" if hi is None else repr(hi)
        lb = "(" if lo_open or lo is None else "["
        raise ConfigError(f"{path}: {value!r} is out of range; allowed {lb}{lo_s}, {hi_s}]")
    return value


def _coerce(path: str, value, tp, meta) -> Any:
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {type(value).__name__}")
        return _build(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return int(_check_number(path, value, meta))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        return float(_check_number(path, float(value), meta))
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{path}: {value!r} is not allowed; allowed values: "
                              + ", ".join(repr(c) for c in choices))
        return value
    if tp is list:
        length = meta.get("length")
        if isinstance(value, (int, float)) and not isinstance(value, bool) and length:
            value = [value] * length
        if not isinstance(value, list):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if length is not None and len(value) != length:
            raise ConfigError(f"{path}: expected {length} values, got {len(value)}")
        # a list with a fixed length or a range is a list of numbers
        numeric = length is not None or meta.get("lo") is not None or meta.get("hi") is not None
        out = []
        for i, v in enumerate(value):
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                out.append(_check_number(f"{path}[{i}]", v, meta))
            elif numeric:
                raise ConfigError(f"{path}[{i}]: expected a number, got {v!r}")
            else:
                out.append(v)
        return out
    if tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {value!r}")
        return dict(value)
    raise ConfigError(f"{path}: unsupported type {_type_name(tp)}")  # pragma: no cover


def _hints(cls):
    return typing.get_type_hints(cls)


def _build(cls, data: dict, prefix: str = ""):
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    where = prefix or "top level"
    if unknown:
        raise ConfigError(f"unknown key {'.'.join(filter(None, [prefix, unknown[0]]))!r} in {where}; "
                          f"allowed keys: {', '.join(fields)}")
    obj = cls()
    for name, value in data.items():
        tp = hints[name]
        if get_origin(tp) is not None:
            tp = get_origin(tp)
        path = f"{prefix}.{name}" if prefix else name
        setattr(obj, name, _coerce(path, value, tp, fields[name].metadata))
    return obj


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _cross_check(cfg: RunConfig) -> None:
    """Checks that span fields."""
    from .paths import PATHS

    d = cfg.disturbance
    for key, windows in (("disturbance.deterministic_windows", d.deterministic_windows),
                         ("disturbance.stochastic_windows", d.stochastic_windows)):
        for i, w in enumerate(windows):
            if (not isinstance(w, list) or len(w) != 2
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w)
                    or not w[0] < w[1]):
                raise ConfigError(f"{key}[{i}]: expected [t0, t1] with t0 < t1, got {w!r}")
    if len(d.stochastic_delta) != len(d.stochastic_windows):
        raise ConfigError("disturbance.stochastic_delta: needs one [Du, Dv, Dr] per stochastic window "
                          f"({len(d.stochastic_windows)}), got {len(d.stochastic_delta)}")
    for i, dl in enumerate(d.stochastic_delta):
        if (not isinstance(dl, list) or len(dl) != 3
                or not all(isinstance(x, (int, float)) and x >= 0 for x in dl)):
            raise ConfigError(f"disturbance.stochastic_delta[{i}]: expected three numbers >= 0, got {dl!r}")
    m = cfg.plant.inertia_matrix
    if m:
        if (len(m) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in m)
                or not all(_is_number(x) for r in m for x in r)):
            raise ConfigError(f"plant.inertia_matrix: expected a 3x3 list of lists of numbers, got {m!r}")
    allowed_d = {"d11", "d22", "d23", "d32", "d33"}
    for k, v in cfg.plant.damping_coefficients.items():
        if k not in allowed_d:
            raise ConfigError(f"unknown key 'plant.damping_coefficients.{k}'; allowed keys: "
                              + ", ".join(sorted(allowed_d)))
        if not isinstance(v, list) or len(v) != 3 or not all(_is_number(x) for x in v):
            raise ConfigError(f"plant.damping_coefficients.{k}: expected three numbers, got {v!r}")
    from .plant import ShipParams

    try:  # symmetric, m12 = m13 = 0, positive definite (D1, D2): checked at load, not at run time
        ShipParams.build(cfg.plant.inertia, cfg.plant.damping, m or None, cfg.plant.inertia_scale,
                         cfg.plant.damping_coefficients)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if cfg.path.kind not in PATHS:
        raise ConfigError(f"path.kind: {cfg.path.kind!r} is not allowed; allowed values: "
                          + ", ".join(repr(k) for k in PATHS))
    PATHS[cfg.path.kind].from_params(cfg.path.params)  # raises ConfigError on a bad key
    from .controllers import CONTROLLERS
    from .estimation.validate import check_estimation_config

    check_estimation_config(cfg)

    if cfg.controller.kind not in CONTROLLERS:
        raise ConfigError(f"controller.kind: {cfg.controller.kind!r} is not allowed; allowed values: "
                          + ", ".join(repr(k) for k in CONTROLLERS))
    ln = cfg.controller.learner
    for key in ("actor_hidden", "critic_hidden"):
        sizes = getattr(ln, key)
        if not sizes or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes):
            raise ConfigError(f"controller.learner.{key}: expected a non-empty list of positive integers, "
                              f"got {sizes!r}")
    if ln.implementation == "fast":
        from .learner.fast import fast_path_supported
        ok, why = fast_path_supported(ln)
        if not ok:
            raise ConfigError(f"controller.learner.implementation: 'fast' is not possible here ({why}); "
                              "use 'auto' or 'generic'")
    if any((not isinstance(s, int)) or s < 0 for s in cfg.record.ships):
        raise ConfigError(f"record.ships: expected ship indices >= 0, got {cfg.record.ships!r}")
    if cfg.steps < 1:
        raise ConfigError("sim.duration: must be at least one control step (sim.dt)")


def config_from_dict(data: dict) -> RunConfig:
    cfg = _build(RunConfig, data)
    _cross_check(cfg)
    return cfg


def parse_value(text: str) -> Any:
    """A --set value: TOML syntax (3, 2.5, true, [1, 2], "s"), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``KEY=VALUE`` overrides (dotted keys) to a raw config dict."""
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. controller.kp=3")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {p!r} is not a table")
        node[parts[-1]] = parse_value(text.strip())
    return data


def load_raw(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    # the [meta] table that config_to_toml writes (seed, versions) is information, not config:
    # a run's config.toml loads back as the config that produced it.
    data.pop("meta", None)
    base = data.pop("base", None)
    if base is not None:  # a config may extend another (path relative to itself)
        parent = load_raw(path.parent / base)
        data = merge(parent, data)
    return data


def merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in ("params", "damping_coefficients"):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                **top: Any) -> RunConfig:
    """Load and validate a config file; ``overrides`` are ``KEY=VALUE`` strings and
    ``top`` sets top-level keys (batch, seed, device) when not None."""
    data = load_raw(path) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    for k, v in top.items():
        if v is not None:
            data[k] = v
    return config_from_dict(data)


def config_to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def config_to_toml(cfg: RunConfig, extra: dict | None = None) -> str:
    import tomli_w

    data = config_to_dict(cfg)
    if extra:
        data = {"meta": extra, **data}
    return tomli_w.dumps(data)


def describe_schema(cls=RunConfig, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, default, decision, doc) rows for the README's schema table."""
    rows = []
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.extend(describe_schema(tp, key))
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        doc = f.metadata.get("doc", "")
        ch = f.metadata.get("choices")
        if ch:
            doc += " One of: " + ", ".join(f"`{c}`" for c in ch) + "."
        lo, hi, length = f.metadata.get("lo"), f.metadata.get("hi"), f.metadata.get("length")
        if lo is not None or hi is not None:  # the notation of the range errors (_check_number)
            lb = "(" if f.metadata.get("lo_open") or lo is None else "["
            doc += f" Range {lb}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]."
        if length:
            doc += f" {length} values (a single number is used for all)."
        rows.append((key, repr(default), f.metadata.get("decision", ""), doc))
    return rows


def preset_names() -> list[str]:
    root = Path(__file__).resolve().parent.parent / "research" / "configs"
    return sorted(p.stem for p in root.glob("*.toml")) if root.is_dir() else []



def schema_markdown() -> str:
    """The README's schema table (key, default, decision, meaning), from :func:`describe_schema`.

    docs/CONFIG.md holds its output; tests/test_config.py checks that every row is there.
    """
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    lines = ["| key | default | decision | meaning |", "|---|---|---|---|"]
    for key, default, decision, doc in describe_schema():
        lines.append(f"| `{key}` | `{cell(default)}` | {cell(decision)} | {cell(doc)} |")
    return "\n".join(lines) + "\n"
