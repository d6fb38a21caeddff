"""The batched ships under the Gymnasium environments.

:class:`ShipBatch` holds B ships, each at its own step of its own episode, and steps them
together in one batched torch call per control step: the project's plant (eq. 1, RK4, D6),
disturbance (eq. 3, 4, 53; D5, D7-D9), reference paths (D10) and TDC (eq. 17-18, D12-D16).  On a
vessel other than CyberShip II (the supply vessel, the Otter: :mod:`acship.rl.vessels`) the plant is the
runner's vessel plant (:func:`acship.engine.build.vessel_plant`), stepped on the eager engine; a ship's
reset restarts the Otter's whole 6-DOF state (heave, roll, pitch and their rates 0, as ``simulate`` starts it).
The observation, the input map and the cost are :mod:`acship.rl.obs`'s, shared with the
trained-policy controller.  Per control step, for every ship (docs/RL.md has the symbols and
the scales)::

    obs_k = [R^T e_xy, e_psi, R^T e_dot_xy, e_psi_dot, sin e_psi, cos e_psi,
             R^T eta_d_dot, R^T eta_d_ddot, [nu], (R^T u_TDC), (a_(k-1))] / scales
    U_k   = u_TDC,k + G (action_scale a_I)          residual  (eq. 23, D17)
          = action_scale_direct a_I                  direct    (D4)
          = R(psi) (s_X a_X, 0, s_N a_N)             direct on the Otter, a = (a_X, a_N); nu in the obs
    r_k   = -(w_e (||e_(k+1)||^2 + ||e_dot_(k+1)||^2) + w_u ||a_k||^2)            (D22-style)
"""

from __future__ import annotations

import numpy as np
import torch

from ..control.base import Observation, Reference
from ..control.tdc import TDCController
from ..engine.backend import choose_env_backend
from ..engine.build import DTYPES, build_actuator, build_sea, resolve_device, vessel_plant
from ..engine.metrics import effort_increment, rmse_from_sums, squared_error
from ..engine.step import ClosedLoop, divergence_bounds
from ..estimation.base import TruthObserver
from ..plant import CyberShip2, ShipParams
from ..plant.disturbance import Disturbance
from ..plant.paths import build_path
from ..plant.randomise import randomised, randomised_plant
from ..plant.sea.base import PerShipSea
from .obs import input_from_action, obs_size, observation, residual_gain, stage_cost
from .options import EnvOptions
from .vessels import action_axes, check_env_vessel, underactuated

__all__ = ["DTYPES", "ShipBatch", "resolve_device"]


# --------------------------------------------------------------------------- the batch
class ShipBatch:
    """B ships, each at its own step k_i of its own episode, stepped together.

    Ship i's episode n with seed s_i draws the disturbance noise of ``simulate`` with
    ``seed = s_i``, ``batch = 1``, ``episode = n`` (ship 0's stream, D8), so that a ship
    equals a one-ship run of the runner, whatever B is.

    The control step runs on the backend :func:`acship.engine.backend.choose_env_backend` picks
    (``engine``): the kernel's per-step entry point (``backend == "fused"``), one C++ call per step
    for every ship, or the engine's :class:`~acship.engine.step.ClosedLoop` in torch; the two agree
    to round-off (tests/test_kernel_env.py).
    """

    def __init__(self, cfg, opts: EnvOptions, batch: int, engine: str | None = None):
        """cfg: a validated RunConfig (plant, disturbance, path, TDC gains, sim bounds); ``engine``:
        'auto', 'eager' or 'fused' in place of the config's ``engine`` (None: the config's)."""
        if batch < 1:
            raise ValueError(f"num_envs: must be >= 1, got {batch}")
        check_env_vessel(cfg, opts)
        self.cfg, self.opts, self.B = cfg, opts, batch
        #: the Otter: action (a_X, a_N), nu in the observation (acship.rl.vessels)
        self.underactuated = underactuated(cfg.vessel.kind)
        self.action_dim = len(action_axes(cfg.vessel.kind))
        self.obs_dim = obs_size(opts, self.underactuated)
        self.dtype, self.device = DTYPES[cfg.dtype], resolve_device(cfg.device)
        self.h, self.T = cfg.sim.dt, cfg.steps
        dt, dev, B = self.dtype, self.device, batch
        vessel = None
        if cfg.vessel.kind == "cybership2":
            self.params = ShipParams.from_config(cfg.plant, dt, dev)
            self.plant = CyberShip2(self.params, cfg.disturbance, cfg.sim.substeps)
            if randomised(cfg):   # per-ship parameters, redrawn at each ship's reset (docs/RANDOMISATION.md)
                self.plant = randomised_plant(cfg, self.params)
        else:   # the runner's vessel plant (3 DOF, its own integrator) and nominal planar model
            vessel, self.params, self.plant = vessel_plant(cfg, dt, dev)
        t = torch.arange(self.T + 1, dtype=torch.float64) * self.h   # as Simulation.reference
        self.eta_d, self.eta_d_dot, self.eta_d_ddot = (x.to(dev, dt) for x in build_path(cfg.path).evaluate(t))
        c = cfg.controller
        self.tdc = TDCController(self.h, c.mbar, c.kp, c.kd, c.velocity, opts.tde_recursion)
        self.tdc.reset(B, dt, dev)
        self.gain = residual_gain(self.tdc.mbar, opts)
        # Gamma_tilde_k per ship (D8), drawn at each ship's reset; Gamma_k at each ship's own step
        self.dist = Disturbance(cfg.disturbance, self.T, self.h, 1, 0, dt, dev)
        self.dist.stochastic = torch.zeros(self.T, B, 3, dtype=dt, device=dev)
        self.noise = self.dist.stochastic
        self._input = _ActionInput(self)
        # the config's actuators and sea (None: ideal, paper), each ship reset in its own episode
        self.actuator, sea = build_actuator(cfg, vessel), build_sea(cfg)
        if self.actuator is not None:
            self.actuator.reset(B, dt, dev)
        self.sea = PerShipSea(sea, B, self.T, self.h, dt, dev) if sea is not None else None
        if self.actuator is not None and hasattr(self.plant, "attach_actuator"):
            self.plant.attach_actuator(self.actuator)   # per-ship lag time constants (docs/RANDOMISATION.md)
        self.loop = ClosedLoop(self.plant, self._input, TruthObserver(), self.dist, self.h,
                               divergence_bounds(cfg.sim.position_bound, cfg.sim.velocity_bound, dt, dev),
                               self.actuator, self.sea)
        self.eta0 = self.eta_d[0] + torch.tensor(cfg.initial.offset, dtype=dt, device=dev)   # D11
        self.nu0 = torch.tensor(cfg.initial.nu0, dtype=dt, device=dev)
        z3 = torch.zeros(B, 3, dtype=dt, device=dev)
        self.eta, self.nu = z3.clone(), z3.clone()
        self.last_action = torch.zeros(B, self.action_dim, dtype=dt, device=dev)
        self.k = torch.zeros(B, dtype=torch.long, device=dev)
        self.ships = torch.arange(B, device=dev)
        self.seeds = np.zeros(B, dtype=np.int64)
        self.episodes = np.zeros(B, dtype=np.int64)
        self.sq_err, self.effort = z3.clone(), torch.zeros(B, dtype=dt, device=dev)
        self.n_samples = torch.zeros(B, dtype=torch.long, device=dev)
        self.ret = torch.zeros(B, dtype=torch.float64, device=dev)
        self._started = False
        chosen = choose_env_backend(cfg if engine is None else _with_engine(cfg, engine), opts)
        self.backend = chosen.name
        self._kernel = None
        if chosen.fused:
            from ..engine.fused_env import FusedEnvStep

            self._kernel = FusedEnvStep(chosen.lib, self)

    # ------------------------------------------------------------ episodes
    def reset(self, mask: np.ndarray, seeds: np.ndarray, episodes: np.ndarray) -> None:
        """Start a new episode for the ships in ``mask`` (seed and episode index per ship)."""
        if not self._started and not mask.all():
            raise ValueError("the first reset must reset every ship")
        for i in np.nonzero(mask)[0]:   # once per episode, never per step (D8 streams)
            self.seeds[i], self.episodes[i] = int(seeds[i]), int(episodes[i])
            self.noise[:, i] = self.dist.draw(int(seeds[i]), 1, int(episodes[i]))[:, 0]
            if self.sea is not None:
                self.sea.reset_ship(int(i), int(seeds[i]), int(episodes[i]))
        if hasattr(self.plant, "redraw"):   # ship i's plant as a one-ship run with seed s_i in episode n
            self.plant.redraw(mask, seeds, episodes)
        m = torch.from_numpy(np.asarray(mask, dtype=bool)).to(self.device)
        if self.actuator is not None:
            self.actuator.reset_ships(m, self.B, self.dtype, self.device)
        m3 = m[:, None]
        self.eta = torch.where(m3, self.eta0, self.eta)
        self.nu = torch.where(m3, self.nu0, self.nu)
        if hasattr(self.plant, "reset_ships"):   # a 6-DOF vessel's whole state (acship.plant.vessels.plant)
            self.plant.reset_ships(m, self.eta, self.nu)
        self.k = torch.where(m, 0, self.k)
        self.last_action = torch.where(m3, 0.0, self.last_action)
        tdc = self.tdc
        if not self._started:     # D14: eta(-h) = eta(-2h) = eta(0), u_TDC(-h) = 0, as TDC's own start
            tdc.eta_1 = tdc.eta_2 = self.eta
            self._started = True
        else:
            tdc.eta_1 = torch.where(m3, self.eta, tdc.eta_1)
            tdc.eta_2 = torch.where(m3, self.eta, tdc.eta_2)
            tdc.u_prev = torch.where(m3, 0.0, tdc.u_prev)
        self.sq_err = torch.where(m3, 0.0, self.sq_err)
        self.effort = torch.where(m, 0.0, self.effort)
        self.n_samples = torch.where(m, 0, self.n_samples)
        self.ret = torch.where(m, 0.0, self.ret)

    def reference(self, k: torch.Tensor) -> Reference:
        """The path at each ship's step k: (B,) (clamped to T), each of the Reference's fields (B, 3)."""
        k = k.clamp(max=self.T)
        return Reference(self.eta_d[k], self.eta_d_dot[k], self.eta_d_ddot[k])

    def observe(self) -> torch.Tensor:
        """(B, obs_dim) at the ships' current states; caches u_TDC, e, e_dot for the step."""
        ref = self.reference(self.k)
        self.u_tdc, self.e, self.e_dot = self.tdc.tdc(Observation(eta=self.eta, nu=self.nu), ref)
        return observation(self.e, self.e_dot, self.eta[:, 2], ref, self.u_tdc, self.last_action, self.opts,
                           self.nu if self.underactuated else None)

    def accumulate(self, mask: torch.Tensor | None = None) -> None:
        """Add the current e to the episode's RMSE sums (samples k = 0..T, as D31's `all`)."""
        if mask is None:
            self.sq_err = self.sq_err + squared_error(self.e)
            self.n_samples = self.n_samples + 1
        else:
            self.sq_err = torch.where(mask[:, None], self.sq_err + squared_error(self.e), self.sq_err)
            self.n_samples = torch.where(mask, self.n_samples + 1, self.n_samples)

    # ------------------------------------------------------------ step
    def gamma(self, nu: torch.Tensor) -> torch.Tensor:
        """Gamma_k per ship at its own k (D6-D8): the run's Disturbance at per-ship steps."""
        return self.dist(self.k, nu)[0]

    def step(self, a: torch.Tensor):
        """One control step of every ship with actions a: (B, action_dim) in [-1, 1], through the engine's
        :class:`~acship.engine.step.ClosedLoop`.

        Returns (obs, reward (B,) float64, terminated, truncated (B,) bool tensors, U).
        A ship that diverges (the engine's divergence test) stays at its last finite state and is
        terminated; so does a ship whose action is not finite (NaN, inf): its observation and cost
        are those of that last state with a zero action, and the termination penalty is subtracted.
        Both keep their whole state (the loop's freeze: a 6-DOF vessel's heave, roll and pitch too).
        """
        if self._kernel is not None:
            return self._step_kernel(a)
        wild = ~torch.isfinite(a).all(-1)
        a = torch.where(wild[:, None], torch.zeros_like(a), a)
        self._input.action = a
        out = self.loop.step(self.k, self.eta, self.nu, None, None, ~wild)
        U, bad = out.U, out.bad | wild
        self.eta = torch.where(wild[:, None], self.eta, out.eta)
        self.nu = torch.where(wild[:, None], self.nu, out.nu)
        self.k = self.k + 1
        self.last_action = a
        self.effort = self.effort + effort_increment(U, self.h)     # D31 effort, h sum ||U||^2
        obs = self.observe()
        self.accumulate()
        cost = stage_cost(self.e, self.e_dot, a, self.opts).to(torch.float64)
        reward = -cost - self.opts.termination_penalty * bad.to(torch.float64)
        self.ret = self.ret + reward
        return obs, reward, bad, (self.k >= self.T) & ~bad, U

    def _step_kernel(self, a: torch.Tensor):
        """:meth:`step` with the control step in the kernel (:class:`acship.engine.fused_env.FusedEnvStep`):
        the same state, observation, cost and returns."""
        eta, nu, eta_1, eta_2, u_prev, U, u_tdc, e, e_dot, a, bad = self._kernel.step(self, a)
        tdc = self.tdc
        self.eta, self.nu = eta, nu
        tdc.eta_1, tdc.eta_2, tdc.u_prev, tdc._eta_now = eta_1, eta_2, u_prev, eta
        self.k = self.k + 1
        self.last_action = a
        self.effort = self.effort + effort_increment(U, self.h)     # D31 effort, h sum ||U||^2
        self.u_tdc, self.e, self.e_dot = u_tdc, e, e_dot             # TDC at the new state (observe())
        obs = observation(e, e_dot, eta[:, 2], self.reference(self.k), u_tdc, a, self.opts)
        self.accumulate()
        cost = stage_cost(e, e_dot, a, self.opts).to(torch.float64)
        reward = -cost - self.opts.termination_penalty * bad.to(torch.float64)
        self.ret = self.ret + reward
        return obs, reward, bad, (self.k >= self.T) & ~bad, U

    def episode_stats(self, diverged: torch.Tensor) -> dict:
        """Per-ship numpy summaries of the episodes now ending (tracking/* tags)."""
        n = self.n_samples.clamp(min=1)[:, None].to(self.dtype)
        rmse = rmse_from_sums(self.sq_err, n).double().cpu().numpy()      # D31, as the runner's
        return {"rmse_x": rmse[:, 0], "rmse_y": rmse[:, 1], "rmse_psi": rmse[:, 2],
                "rmse_pos": np.sqrt(rmse[:, 0] ** 2 + rmse[:, 1] ** 2),
                "effort": self.effort.double().cpu().numpy(), "return": self.ret.cpu().numpy(),
                "length": self.k.cpu().numpy().copy(), "diverged": diverged.cpu().numpy().copy()}


def _with_engine(cfg, engine: str):
    """``cfg`` with its top-level ``engine`` replaced (a frozen dataclass copy)."""
    import dataclasses

    return dataclasses.replace(cfg, engine=engine)


class _ActionInput:
    """The agent's action as the loop's controller: U from a and u_TDC (eq. 23, D17; direct: D4)."""

    record_fields: dict = {}

    def __init__(self, batch: ShipBatch):
        self.batch, self.action = batch, None

    def act(self, k, obs, ref):
        """U: (B, 3) for the stored action; u_TDC's memory takes the input D16 names."""
        b = self.batch
        U = input_from_action(self.action, b.u_tdc, b.eta[:, 2], b.gain, b.opts)
        b.tdc.commit(b.u_tdc, U)
        return U, {}

    def applied(self, k, U_applied, saturated) -> None:
        """D16 `applied`: u_TDC's memory takes the input the actuators delivered."""
        self.batch.tdc.applied(k, U_applied, saturated)

    def set_alive(self, alive) -> None:
        """The env resets a diverged ship itself (termination), so nothing is frozen here."""
