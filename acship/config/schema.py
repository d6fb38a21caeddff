"""The typed run configuration: one dataclass per TOML section, every field documented.

Each field carries its doc, the decision it implements (D1-D31 of
``docs/decisions.md``) and its allowed values (:func:`acship.config.fields.opt`);
fields whose values are registered names (controllers, paths, rules, ...)
take their allowed values from the registry.  Loading, overrides and
cross-field checks are in :mod:`acship.config.load` and :mod:`acship.config.checks`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .fields import opt, sub


@dataclass
class SimConfig:
    """``[sim]``: the time grid (D6, D10) and the divergence bounds."""

    dt: float = opt(0.02, "Control sample time h in s.", "D6", lo=0.0, lo_open=True)
    duration: float = opt(30.0, "Episode length in s (T = round(duration / dt) steps).", "D10",
                          lo=0.0, lo_open=True)
    substeps: int = opt(1, "RK4 steps per control step (zero-order hold over the step).", "D6", lo=1)
    position_bound: float = opt(1.0e3, "A ship whose |x|, |y| or |psi| exceeds this is marked diverged.",
                                "", lo=0.0, lo_open=True)
    velocity_bound: float = opt(1.0e3, "A ship whose |u|, |v| or |r| exceeds this is marked diverged.",
                                "", lo=0.0, lo_open=True)


@dataclass
class PlantConfig:
    """``[plant]``: CyberShip II's inertia and damping (D1, D3); also the shape of ``[estimator.model]``."""

    inertia: str = opt("paper", "Inertia preset M.", "D1", choices=("paper", "skjetne2004"))
    damping: str = opt("paper", "Damping preset D(nu).", "D3", choices=("paper", "skjetne2004"))
    inertia_matrix: list = opt([], "User-given 3x3 inertia M (symmetric, m12 = m13 = 0); "
                               "empty = the preset.", "D1")
    inertia_scale: float = opt(1.0, "Multiplies M (a loaded ship is heavier).", "D1", lo=0.0, lo_open=True)
    damping_coefficients: dict = opt({}, "Per-entry damping overrides, e.g. {d11 = [c0, c_abs_u, c_u2]}, "
                                     "{d22 = [c0, c_abs_v, c_abs_r]} (same for d23, d32, d33).", "D3")


@dataclass
class DisturbanceConfig:
    """``[disturbance]``: Gamma of eq. 3, 4 and 53 (D5, D7-D9)."""

    frame: str = opt("paper-eq1", "How Gamma enters the plant (a registered disturbance frame).", "D5",
                     registry="disturbance_frame")
    frame_params: dict = opt({}, "The frame's own parameters (its Params, checked key by key at load); the built-in "
                             "frames take none.", "D5")
    deterministic_windows: list = opt([], "[[t0, t1], ...] windows (s) where eq. 53 is on.", "D7, D8")
    stochastic_windows: list = opt([], "[[t0, t1], ...] windows (s) of the Wiener part.", "D8")
    stochastic_delta: list = opt([], "[[Du, Dv, Dr], ...]: Delta in each stochastic window.", "D8, D9")
    delta_scale: float = opt(1.0, "Multiplies every Delta (amplitude studies).", "D8", lo=0.0)
    deterministic_scale: float = opt(1.0, "Multiplies the eq. 53 part.", "D7", lo=0.0)


@dataclass
class ActuatorsConfig:
    """``[actuators]``: the actuator model between controller and plant (docs/ACTUATORS.md)."""

    kind: str = opt("ideal", "Actuator model between controller and plant (a registered actuator): 'ideal' applies "
                    "the controller's force exactly (eq. 1, tau = U), 'limits' saturates, rate-limits and lags it "
                    "per axis, 'cybership2' allocates it to CyberShip II's propellers, rudders and bow thruster "
                    "(docs/ACTUATORS.md).", "D4, D6, D16", registry="actuator")
    params: dict = opt({}, "The actuator model's parameters (its Params; e.g. limits: {max = [X, Y, N], "
                       "rate_max = [...], time_constant = [...]}); checked at load.", "")


@dataclass
class SeaConfig:
    """``[sea]``: the environment model beside the paper's Gamma (docs/SEA.md)."""

    kind: str = opt("paper", "Environment model added to the paper's Gamma (a registered sea model): 'paper' adds "
                    "nothing beyond [disturbance] (eq. 53 and the Wiener windows); 'current', 'wind', 'waves' or "
                    "'composite' add a body-frame force and/or a current entering through the relative velocity "
                    "(docs/SEA.md).", "D5-D9", registry="sea")
    params: dict = opt({}, "The sea model's parameters (its Params; composite: {parts = [{kind, params}, ...]}); "
                       "checked at load.", "")


@dataclass
class VesselConfig:
    """``[vessel]``: the ship the engine steps (docs/VESSELS.md)."""

    kind: str = opt("cybership2", "The ship (a registered vessel): 'cybership2' (the paper's, its parameters the "
                    "[plant] section's), 'otter' (6 DOF, underactuated) or 'supply' (3-DOF DP model), each stepped "
                    "by its own integrator; a controller that needs full actuation refuses an underactuated vessel "
                    "(docs/VESSELS.md).", "D1-D3", registry="vessel")
    params: dict = opt({}, "The vessel's parameters (its Params; empty for cybership2: [plant] holds them).", "")


@dataclass
class PathConfig:
    """``[path]``: the reference path, a registered name and its parameters (D10)."""

    kind: str = opt("circle", "Reference path, a registered name; built in: `circle` (case 1), "
                    "`sine` (case 2), `line`, `figure8`.", "D10", registry="path")
    params: dict = opt({}, "Path parameters; see the path's class for the keys "
                       "(circle: radius, omega, psi0, psi_rate, x0, y0).", "D10")


@dataclass
class InitialConfig:
    """``[initial]``: the initial state eta(0), nu(0) (D11)."""

    offset: list = opt([0.0, 0.0, 0.0], "eta(0) = eta_d(0) + offset (m, m, rad).", "D11", length=3)
    nu0: list = opt([0.0, 0.0, 0.0], "nu(0) (m/s, m/s, rad/s).", "D11", length=3)


@dataclass
class LearnerConfig:
    """``[controller.learner]``: the AC-TDC actor-critic (D17-D29)."""

    actor: str = opt("network", "The AC channel: the HDP actor network, or a fixed non-learning "
                     "law u_AC = K (e + e_dot) per axis (ablation i).", "D20",
                     choices=("network", "fixed-pd"))
    fixed_gain: list = opt([1.0, 1.0, 1.0], "K of the fixed-pd actor.", "", length=3)
    action_scale: float = opt(1.0, "u_AC = action_scale * a, a in (-1, 1)^3.", "D17", lo=0.0)
    gain: str = opt("inverse", "Gain on u_AC in eq. 23.", "D17", choices=("inverse", "mbar"))
    actor_hidden: list = opt([10], "Actor hidden layer sizes.", "D20")
    critic_hidden: list = opt([12], "Critic hidden layer sizes.", "D20")
    bias: bool = opt(False, "Biases in every layer.", "D19, D29")
    init_range: float = opt(0.2, "Initial weights uniform on [-init_range, init_range].", "D21", lo=0.0)
    rule: str = opt("paper", "Which layers learn (a registered layer rule): 'paper' only the output "
                    "layers, 'backprop' all.", "D21, D29", registry="layer_rule")
    critic_target: str = opt("hdp", "Which term of e_c learns (a registered critic target).", "D23",
                             registry="critic_target")
    critic_step: str = opt("nlms", "Critic step rule (a registered step rule).", "D25", registry="step_rule")
    actor_step: str = opt("plain", "Actor step rule (a registered step rule).", "D25", registry="step_rule")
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
    implementation: str = opt("auto", "How the learner computes its steps: 'fast' (the closed forms of D25-D26), "
                              "'generic' (torch.optim + autograd hooks, every rule), or 'auto' (the fastest that "
                              "supports the rule).  Which backend runs the episode is the top-level `engine`; "
                              "a named implementation runs that Python learner on the eager engine under "
                              "engine = 'auto'.  A config saying 'fused' loads as engine = 'fused' (one warning).",
                              "D25, D26", registry="learner_implementation", also=("auto",))
    early_exit: str = opt("auto", "End an inner loop once every ship has stopped: 'auto' on CPU only "
                          "(a free check there; on CUDA it would sync), 'never' runs the full budget.",
                          "", choices=("auto", "always", "never"))
    params: dict = opt({}, "The learner parts' own typed parameters, one table per part named by its key "
                       "(rule, critic_target, critic_step, actor_step, implementation), each checked against that "
                       "part's Params; the built-in parts take none.", "D23, D25")


@dataclass
class ControllerConfig:
    """``[controller]``: the controller, TDC's gains (D12-D16) and the controller's own parameters."""

    kind: str = opt("tdc", "Controller (registered name: 'tdc', 'actdc', or one a user registers).", "D12, eq. 23",
                    registry="controller")
    mbar: list = opt([1.0, 1.0, 1.0], "Diagonal of Mbar.", "D12", length=3, lo=0.0, lo_open=True)
    kp: list = opt([2.0, 2.0, 2.0], "Diagonal of Kp.", "D12", length=3, lo=0.0)
    kd: list = opt([2.0, 2.0, 2.0], "Diagonal of Kd.", "D12", length=3, lo=0.0)
    velocity: str = opt("difference", "eta_dot from the backward difference of eta, or R(psi) nu.",
                        "D13", choices=("difference", "measured"))
    tde_recursion: str = opt("own", "Previous input in eq. 17: the controller's own u_TDC or the "
                             "applied U.", "D16", choices=("own", "applied"))
    learner: LearnerConfig = sub(LearnerConfig, "Actor-critic settings (kind = 'actdc').")
    params: dict = opt({}, "The controller's own typed parameters (a registered controller declares them and "
                       "checks them at load; the built-in tdc and actdc take theirs from the keys of this "
                       "section; kind = 'policy': {checkpoint = 'RUN/model_final.zip'} and the keys of "
                       "docs/RL.md).", "")


@dataclass
class SensorConfig:
    """``[sensors]``: the measurement of eta (D30)."""

    enabled: bool = opt(False, "Measure eta with noise (else the controller sees the truth).", "D30")
    sigma_p: float = opt(0.05, "Position noise std on x and y (m).", "D30", lo=0.0)
    sigma_psi_deg: float = opt(1.0, "Heading noise std (deg).", "D30", lo=0.0)
    rate_divisor: int = opt(1, "A new measurement every rate_divisor control steps (held between).",
                            "", lo=1)
    delay: float = opt(0.0, "Measurement delay in s, rounded to whole control steps d = floor(delay / dt + 1/2): the "
                       "sample of step k - d is reported at step k (the first d steps report the first sample).",
                       "D30", lo=0.0)
    dropout: float = opt(0.0, "Probability that a measurement is lost (the last one is held; the EKF "
                         "skips its update). The sample at t = 0 is never lost.", "", lo=0.0, hi=1.0, hi_open=True)
    heading_wrap: bool = opt(True, "The compass reports psi wrapped to [-pi, pi) (recorded so in z); "
                             "without an estimator the controller sees it unwrapped again (D15).",
                             "D15")
    kind: str = opt("gaussian", "Sensor model (a registered sensor).", "D30", registry="sensor")
    params: dict = opt({}, "The sensor model's own typed parameters (its Params, checked key by key); the built-in "
                       "gaussian takes rate_divisor, delay, dropout and heading_wrap here or as the keys of this "
                       "section.", "D30")


@dataclass
class EstimatorConfig:
    """``[estimator]``: the state estimator fed to the controller; the EKF's settings (D30)."""

    kind: str = opt("none", "State estimator fed to the controller (a registered estimator).", "D30",
                    registry="estimator")
    backend: str = opt("torch", "EKF implementation: batched torch, or filterpy (reference, loops "
                       "over ships).", "", choices=("torch", "filterpy"))
    process_noise: list = opt([0.3, 0.3, 0.3], "Std of the white acceleration noise driving nu, "
                              "entering like Gamma_tilde (Delta of D8, in the disturbance.frame of D5).",
                              "D5, D8", length=3, lo=0.0)
    position_process_noise: float = opt(1e-6, "Small extra white-noise std (per sqrt s) on x, y, psi "
                                        "(keeps P regular).", "", lo=0.0)
    bias: bool = opt(False, "Augment the state with a random-walk disturbance bias b (Gamma's units and "
                     "frame, D5); the model is then driven by Gamma = b.", "")
    bias_noise: float = opt(0.05, "Std of the bias random walk (per sqrt s).", "", lo=0.0)
    bias_p0: float = opt(0.1, "Initial std of the bias.", "", lo=0.0, lo_open=True)
    init: str = opt("measurement", "Initial estimate: 'measurement' eta_hat(0) = z(0) with P_eta(0) = R "
                    "(no update at t = 0); 'truth' the prior eta(0) with P_eta(0) from p0_position, "
                    "p0_heading_deg, then the z(0) update (the recorded eta_hat(0) is that posterior, not "
                    "eta(0)); nu_hat(0) = initial.nu0 in both.", "D11", choices=("measurement", "truth"))
    p0_position: float = opt(0.01, "Initial std of x, y (m) with init = 'truth'.", "",
                             lo=0.0, lo_open=True)
    p0_heading_deg: float = opt(0.5, "Initial std of psi (deg) with init = 'truth'.", "",
                                lo=0.0, lo_open=True)
    p0_velocity: float = opt(0.01, "Initial std of u, v (m/s) and r (rad/s).", "", lo=0.0, lo_open=True)
    measurement_noise: list = opt([], "Filter's measurement stds [sigma_x (m), sigma_y (m), sigma_psi (deg)]; "
                                  "empty = the sensors' (sensors.sigma_p, sensors.sigma_psi_deg).", "D30",
                                  lo=0.0)
    measurement_floor: float = opt(1e-4, "Lower bound on each filter measurement std (m for x, y; rad for "
                                   "psi), so that a noise-free sensor still gives an invertible S.",
                                   "", lo=0.0, lo_open=True)
    model: PlantConfig = sub(PlantConfig, "The ship the filter believes in (its own M and D, same keys as "
                             "[plant]); default the nominal paper preset, whatever [plant] says, so that a "
                             "model-mismatch study changes the true ship only.")
    params: dict = opt({}, "The estimator's own typed parameters (its Params, checked key by key); the built-in "
                       "ekf takes every key of this section but kind here too.", "D30")


@dataclass
class RecordConfig:
    """``[record]``: what a run keeps of its per-step arrays."""

    every: int = opt(1, "Keep every n-th time sample of the per-step arrays (metrics always use "
                     "every step).", "", lo=1)
    ships: list = opt([0, 1, 2, 3], "Ships whose output weights are recorded over time.", "")
    trajectories: bool = opt(True, "Write trajectory.npz.", "")
    dtype: str = opt("auto", "Float dtype of the per-ship arrays in trajectory.npz: 'auto' the run's dtype, "
                     "'float32' halves the file of a float64 run (about 7 significant digits: ample for "
                     "figures; the metrics are computed during the run, in the run's dtype).", "",
                     choices=("auto", "float32", "float64"))


@dataclass
class LogConfig:
    """``[log]``: TensorBoard logging."""

    tensorboard: bool = opt(False, "Write TensorBoard events under the run folder.", "")
    ship: int = opt(0, "Ship whose per-step scalars and weights are logged.", "", lo=0)
    every: int = opt(1, "Log scalars every n control steps.", "", lo=1)


@dataclass
class MetricsConfig:
    """``[metrics]``: the metric windows (D31)."""

    t_after: float = opt(5.0, "Second metric window: samples with t_k >= t_after.", "D31", lo=0.0)


@dataclass
class RandomiseConfig:
    """``[randomise]``: domain randomisation of the true ship (docs/RANDOMISATION.md)."""

    kind: str = opt("none", "Domain randomisation of the true ship, per ship and episode (a registered randomiser): "
                    "'none' the nominal [plant] ship; 'uniform' factors on mass, yaw inertia, added mass, damping and "
                    "actuator lags drawn from [randomise.params] (docs/RANDOMISATION.md).", "D1, D3",
                    registry="randomiser")
    params: dict = opt({}, "The randomiser's ranges, e.g. {mass = [0.8, 1.2], added_mass = [0.5, 1.5]} "
                       "(docs/RANDOMISATION.md).", "D1, D3")


@dataclass
class RunConfig:
    """A whole run: the top-level keys and every section (one TOML file)."""

    name: str = opt("run", "A label for the run.")
    seed: int = opt(0, "Seed of every random stream (noise, weights).", "", lo=0)
    batch: int = opt(1, "Ships simulated at once (B).", "", lo=1)
    device: str = opt("cpu", "Torch device.", "", choices=("cpu", "cuda"))
    dtype: str = opt("float64", "Torch dtype.", "D6", choices=("float64", "float32"))
    threads: int = opt(0, "CPU threads of a run. 0 (default): what is fastest for each path, the fused kernel "
                       "on every core (OpenMP over ships; its results are bit-identical for any thread count) and "
                       "the eager runner on one torch thread (these small per-step tensors gain nothing from more; "
                       "batch over ships instead); n > 0: n threads for either.", "", lo=0)
    engine: str = opt("auto", "Backend of the closed loop: 'eager' (torch, every part and option), 'fused' (the "
                      "whole episode in the compiled C++ kernel: CPU, float64/float32, TDC or AC-TDC over the "
                      "truth; refused where it cannot run) or 'auto' (the kernel where it applies, else eager; "
                      "docs/ENGINE.md).", "D6, D27, D31", choices=("auto", "eager", "fused"))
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
    actuators: ActuatorsConfig = sub(ActuatorsConfig, "Actuators between controller and plant.")
    sea: SeaConfig = sub(SeaConfig, "Current, wind and waves beside the paper's disturbance.")
    vessel: VesselConfig = sub(VesselConfig, "The vessel model.")
    plugins: list = opt([], "Python files (relative to the config file) or module names imported before the "
                        "config is checked, so that their registered controllers, paths, rules ... are allowed "
                        "(also --plugin on the command line).", "")
    randomise: RandomiseConfig = sub(RandomiseConfig, "Domain randomisation of the true ship.")

    @property
    def steps(self) -> int:
        """Control steps of an episode, T = round(sim.duration / sim.dt) (D10)."""
        return int(round(self.sim.duration / self.sim.dt))
