"""The closed-loop runner: B ships, T control steps.

The runner is handed a plant, a disturbance, a reference, a controller and an
observer (truth, sensors, or an estimator) and knows none of their insides.
Per control step k (D6, D27):

    obs_k  = observer.observe(k, eta_k, nu_k)
    U_k    = controller.act(k, obs_k, ref_k)
    Gamma_k = disturbance(k, nu_k)                 (held over the step)
    actuators and sea (where not the defaults: acship.engine.step)
    eta_{k+1}, nu_{k+1} = RK4(eta_k, nu_k, U_k, Gamma_k)
    observer.after_control(k, U_k)

Where an actuator model runs, the run also records ``tau_demand``, ``tau_applied``, ``U_applied``
(T, B, 3), ``saturated`` (T, B; 1.0 where the demand was cut) and the actuator's commands, and its
metrics add the share of time in saturation and the total variation of the applied input
(:class:`~acship.engine.metrics.ActuationAccumulator`); where a sea model runs, ``tau_env``,
``current_body`` and the sea's own fields.

Divergence (NaN, inf, or a state beyond the configured bounds) is detected
on the device without a host sync; a diverged ship is frozen whole:
its state stays at its last finite value, the controller is told through
``set_alive`` so that nothing of the ship learns on, its later samples are
NaN in the outputs, and the other ships run on.  The reason names the state
component and the bound it crossed (``|y| = 5.13 > sim.position_bound = 5.1``).

The config is validated where it enters (``Runner``, ``Simulation``,
``simulate``: the loader's checks and messages), and the config's
warnings (windows cut by ``sim.duration``, ...) are logged once per process.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ..config.checks import config_warnings
from ..config.load import validate_config
from ..config.schema import RunConfig
from ..control.base import Reference
from ..logs import get_logger
from ..plant.gnc import wrap_angle
from .backend import choose_backend
from .build import DTYPES, Parts, build_parts, cpu_threads, resolve_device, torch_threads
from .divergence import STATE_NAMES, diverged_ships, divergence_lines, divergence_reason, format_time  # noqa: F401
from .fused_backend import run_fused
from .metrics import ActuationAccumulator, MetricsAccumulator, aggregate
from .recorder import Recorder
from .result import RunResult
from .step import ClosedLoop, divergence_bounds

LOG = get_logger("acship.engine")

__all__ = ["DTYPES", "RunResult", "Runner", "Simulation", "divergence_lines", "divergence_reason", "format_time",
           "resolve_device", "simulate"]

#: the state components in the order the runner stacks them, and the bound each is held to
_WARNED: set[str] = set()


class Runner:
    """One episode of B ships: the loop of D6/D27 over the parts it is handed."""

    def __init__(self, cfg: RunConfig, parts: Parts, episode: int = 0):
        cfg = validate_config(cfg)  # a config built or changed in Python gets the CLI's checks
        self.cfg, self.parts, self.episode = cfg, parts, episode
        self.h, self.T, self.B = cfg.sim.dt, cfg.steps, cfg.batch
        self.dtype, self.device = parts.dtype, parts.device
        self.plant, self.path = parts.plant, parts.path
        self.controller, self.observer = parts.controller, parts.observer
        self.disturbance_factory = parts.disturbance
        self.actuator, self.sea = parts.actuator, parts.sea

    def reference(self):
        """(eta_d, eta_d_dot, eta_d_ddot), each (T+1, 3), on the run's grid, dtype and device."""
        t = torch.arange(self.T + 1, dtype=torch.float64) * self.h
        return tuple(x.to(self.device, self.dtype) for x in self.path.evaluate(t))

    def run(self, progress: bool = False, log=None) -> RunResult:
        """One episode of B ships through the closed loop; its :class:`RunResult`."""
        cfg, B, T, h, dt, dev = self.cfg, self.B, self.T, self.h, self.dtype, self.device
        t0 = time.perf_counter()
        warn_once(cfg)
        dist = self.disturbance_factory(cfg.disturbance, T, h, B, cfg.seed, dt, dev, self.episode)
        eta_d, eta_d_dot, eta_d_ddot = self.reference()
        eta = eta_d[0].expand(B, 3) + torch.tensor(cfg.initial.offset, dtype=dt, device=dev)
        nu = torch.tensor(cfg.initial.nu0, dtype=dt, device=dev).expand(B, 3).clone()
        eta = eta.clone()
        self.controller.reset(B, dt, dev, self.episode)
        if hasattr(self.plant, "reset"):   # a plant drawn per ship and episode (acship.plant.randomise)
            self.plant.reset(B, cfg.seed, self.episode)
        if hasattr(self.plant, "start"):   # a vessel with a full state beyond the planar one (a 6-DOF Otter)
            self.plant.start(eta, nu)
        self.observer.reset(eta, nu, self.episode)
        world = {}
        if self.actuator is not None:
            self.actuator.reset(B, dt, dev)
            world.update({"tau_demand": (3,), "tau_applied": (3,), "U_applied": (3,), "saturated": (),
                          **self.actuator.record_fields})
        if self.sea is not None:
            self.sea.reset(B, T, h, cfg.seed, self.episode, dt, dev)
            world.update({"tau_env": (3,), "current_body": (3,), **self.sea.record_fields})

        step_fields = {"U": (3,), "gamma": (3,), "gamma_tilde": (3,), **self.controller.record_fields, **world}
        state_fields = {"eta": (3,), "nu": (3,), **self.observer.record_fields}
        clash = sorted(set(step_fields) & set(state_fields))
        if clash:   # one name, one array of trajectory.npz
            raise ValueError(f"controller {cfg.controller.kind!r} records {', '.join(clash)}, which the observer "
                             f"({type(self.observer).__name__}) records too; a record field needs a name of its own")
        rec = Recorder(T, B, cfg.record.every, dt, dev, step_fields, state_fields)
        acc = MetricsAccumulator(T, h, cfg.metrics.t_after, B, dt, dev)
        act_acc = ActuationAccumulator(T, h, cfg.metrics.t_after, B, dt, dev) if self.actuator is not None else None

        alive = torch.ones(B, dtype=torch.bool, device=dev)
        self.controller.set_alive(alive)
        div_step = torch.full((B,), T + 1, dtype=torch.long, device=dev)
        div_state = torch.zeros(B, 6, dtype=dt, device=dev)  # [eta, nu] that crossed (for the reason)
        pos_b, vel_b = cfg.sim.position_bound, cfg.sim.velocity_bound
        loop = ClosedLoop(self.plant, self.controller, self.observer, dist, h,
                          divergence_bounds(pos_b, vel_b, dt, dev), self.actuator, self.sea)
        on_cpu = dev.type == "cpu"

        bar = None
        if progress:
            from ..logs import progress_bar

            # a bar on a terminal, a plain line every few seconds elsewhere (a log file, a pipe)
            bar = progress_bar(total=T, desc=f"{cfg.name} ({B} ship{'s' if B != 1 else ''})", unit="step",
                               delay=2.0, leave=False)

        def record(k, U, info, gamma, gamma_tilde, extra=None):
            if k == 0 and (not isinstance(U, torch.Tensor) or tuple(U.shape) != (B, 3)):   # shapes are fixed
                raise ValueError(f"controller {cfg.controller.kind!r}: act() returned U of shape "
                                 f"{tuple(getattr(U, 'shape', ()))} ({type(U).__name__}); expected a ({B}, 3) tensor "
                                 "[X, Y, N] per ship")
            acc.add_input(k, U)
            if extra is None:
                rec.step(k, {"U": U, "gamma": gamma, "gamma_tilde": gamma_tilde, **info})
            else:
                rec.step(k, {"U": U, "gamma": gamma, "gamma_tilde": gamma_tilde, **info, **extra})
                if act_acc is not None:
                    act_acc.add(k, extra["U_applied"], extra["saturated"])
            if log is not None:
                log.step(k, e, U, {**info, "gamma": gamma, "gamma_tilde": gamma_tilde})  # disturbance/ tags

        for k in range(T + 1):
            ref = Reference(eta_d[k:k + 1], eta_d_dot[k:k + 1], eta_d_ddot[k:k + 1])
            e = eta_d[k] - eta
            e = torch.cat([e[:, :2], wrap_angle(e[:, 2:3])], -1)
            acc.add_state(k, e)
            obs, obs_fields = loop.observe(k, eta, nu)
            rec.state(k, eta=eta, nu=nu, **obs_fields)
            if k == T:
                break
            out = loop.step(k, eta, nu, obs, ref, alive, record)
            # a diverged ship: its step and the state that crossed are kept for the reason
            div_step = torch.where(out.bad, k + 1, div_step)
            div_state = torch.where(out.bad[:, None], out.state.detach(), div_state)  # read, never differentiated
            eta, nu, alive = out.eta, out.nu, out.alive
            if bar is not None:
                bar.update(1)
            if on_cpu and k % 100 == 99 and not bool(alive.any()):
                break  # every ship has diverged; nothing left to simulate
        if bar is not None:
            bar.close()

        div_np = div_step.cpu().numpy()
        diverged_mask, diverged = diverged_ships(div_np, div_state.cpu().numpy(), T, h, pos_b, vel_b)
        for line in divergence_lines(diverged):
            LOG.warning(line)

        arrays = rec.numpy(div_np)
        arrays["t"] = arrays["step_index"] * h
        # one path for every ship: a (S, B, 3) view of the (S, 3) path, no B-fold copy (acship.io.lean)
        path = eta_d[arrays["step_index"]].cpu().numpy()
        arrays["eta_d"] = np.broadcast_to(path[:, None, :], (path.shape[0], B, 3))
        arrays["diverged_step"] = np.where(diverged_mask, div_np, -1)
        per_ship = acc.result(diverged_mask)
        if act_acc is not None:
            per_ship.update(act_acc.result(diverged_mask))
        per_ship.update(self.controller.metrics_extra())
        wall = time.perf_counter() - t0
        extra = self.controller.extras()
        arrays.update(extra.get("arrays", {}))
        return RunResult(cfg, arrays, per_ship, aggregate(per_ship), diverged, wall, extra)


class Simulation(Runner):
    """A :class:`Runner` built from a config (parts given are used as they are)."""

    def __init__(self, cfg: RunConfig, controller=None, observer=None, episode: int = 0,
                 disturbance=None):
        cfg = validate_config(cfg)  # before any part is built from it
        super().__init__(cfg, build_parts(cfg, controller, observer, disturbance), episode)


def warn_once(cfg) -> None:
    """The config's warnings (a window cut by sim.duration, ...), each logged once per process:
    train runs one episode after another, a study many runs."""
    for msg in config_warnings(cfg):
        if msg not in _WARNED:
            _WARNED.add(msg)
            LOG.warning(f"acship: warning: {msg}")


def simulate(cfg: RunConfig, progress: bool = False, controller=None, observer=None,
             episode: int = 0, log=None, disturbance=None) -> RunResult:
    """Validate ``cfg`` (the loader's checks and messages) and run one episode on the backend
    :func:`acship.engine.backend.choose_backend` picks (the ``engine`` key): the fused kernel, or the
    eager engine built from parts (any part the caller hands in, and a live ``log``, run there), on
    ``cfg.threads`` torch threads (restored after)."""
    cfg = validate_config(cfg)
    given = [n for n, p in (("a controller", controller), ("an observer", observer),
                            ("a disturbance", disturbance), ("a per-step logger", log)) if p is not None]
    backend = choose_backend(cfg, ", ".join(given))
    if backend.fused:
        warn_once(cfg)
        return run_fused(cfg, episode=episode, progress=progress, lib=backend.lib)
    with torch_threads(cpu_threads(cfg)):
        return Simulation(cfg, controller, observer, episode, disturbance).run(progress=progress, log=log)
