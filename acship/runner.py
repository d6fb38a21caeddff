"""The closed-loop runner: B ships, T control steps (issue 2).

The runner is handed a plant, a disturbance, a reference, a controller and an
observer (truth, sensors, or an estimator) and knows none of their insides.
Per control step k (D6, D27):

    obs_k  = observer.observe(k, eta_k, nu_k)
    U_k    = controller.act(k, obs_k, ref_k)
    Gamma_k = disturbance(k, nu_k)                 (held over the step)
    eta_{k+1}, nu_{k+1} = RK4(eta_k, nu_k, U_k, Gamma_k)
    observer.after_control(k, U_k)

Divergence (NaN, inf, or a state beyond the configured bounds) is detected
on the device without a host sync; a diverged ship is frozen at its last
finite state, its later samples are NaN in the outputs, and the other ships
run on.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from .config import RunConfig
from .controllers import Observation, Reference, build_controller
from .controllers.tdc import wrap_angle
from .disturbance import Disturbance
from .metrics import MetricsAccumulator, aggregate
from .paths import build_path
from .plant import CyberShip2, ShipParams

DTYPES = {"float64": torch.float64, "float32": torch.float32}


def resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device: 'cuda' was asked for but torch sees no CUDA device; allowed here: 'cpu'")
    return torch.device(name)


class TruthObserver:
    """The paper's assumption (Sect. 2.1): the controller sees the exact state."""

    record_fields: dict = {}

    def reset(self, eta0, nu0, episode=0):
        pass

    def observe(self, k, eta, nu):
        return Observation(eta=eta, nu=nu), {}

    def after_control(self, k, U):
        pass


@dataclass
class RunResult:
    config: RunConfig
    arrays: dict                        # name -> numpy array (T+1 or T, B, ...)
    per_ship: dict                      # metric name -> (B,)
    aggregate: dict                     # metric name -> summary
    diverged: list = field(default_factory=list)  # [{"ship", "step", "t", "reason"}]
    wall_time: float = 0.0
    extra: dict = field(default_factory=dict)      # controller extras (weights, ...)

    def metrics_json(self) -> dict:
        return {"per_ship": self.per_ship, "aggregate": self.aggregate,
                "diverged": self.diverged, "n_ships": self.config.batch,
                "n_diverged": len(self.diverged), "wall_time_s": self.wall_time}


class Recorder:
    """Preallocated (T+1 | T, B, ...) device buffers, every ``every``-th sample kept."""

    def __init__(self, steps, batch, every, dtype, device, step_fields: dict, state_fields: dict):
        self.every = every
        self.state_idx = list(range(0, steps + 1, every))
        if self.state_idx[-1] != steps:
            self.state_idx.append(steps)  # the final state is always kept
        self.step_idx = list(range(0, steps, every))
        self._spos = {k: i for i, k in enumerate(self.state_idx)}
        self._upos = {k: i for i, k in enumerate(self.step_idx)}
        self.buf = {}
        for name, shape in state_fields.items():
            self.buf[name] = torch.full((len(self.state_idx), batch) + tuple(shape), float("nan"),
                                        dtype=dtype, device=device)
        for name, shape in step_fields.items():
            self.buf[name] = torch.full((len(self.step_idx), batch) + tuple(shape), float("nan"),
                                        dtype=dtype, device=device)
        self.kind = {**{n: "state" for n in state_fields}, **{n: "step" for n in step_fields}}

    def state(self, k, **values):
        i = self._spos.get(k)
        if i is not None:
            for n, v in values.items():
                self.buf[n][i] = v

    def step(self, k, values: dict):
        i = self._upos.get(k)
        if i is not None:
            for n, v in values.items():
                if n in self.buf:
                    self.buf[n][i] = v

    def numpy(self, diverged_step: np.ndarray) -> dict:
        out = {}
        s_idx, u_idx = np.array(self.state_idx), np.array(self.step_idx)
        for n, b in self.buf.items():
            a = b.detach().cpu().numpy()
            if a.dtype.kind == "f":
                idx = s_idx if self.kind[n] == "state" else u_idx
                # samples at or after a ship's divergence step are NaN (issue 2)
                after = idx[:, None] >= diverged_step[None, :]
                a[after] = np.nan
            out[n] = a
        out["step_index"] = s_idx
        out["input_step_index"] = u_idx
        return out


class Simulation:
    """One episode of B ships under one controller, built from a config."""

    def __init__(self, cfg: RunConfig, controller=None, observer=None, episode: int = 0,
                 disturbance=None):
        """``disturbance``: a callable with :class:`Disturbance`'s signature (the class itself by
        default), called once per run, so a study can share or reshape the noise across ships."""
        self.cfg = cfg
        self.disturbance_factory = disturbance or Disturbance
        self.dtype = DTYPES[cfg.dtype]
        self.device = resolve_device(cfg.device)
        if self.device.type == "cpu" and cfg.threads > 0:
            torch.set_num_threads(cfg.threads)
        self.h = cfg.sim.dt
        self.T = cfg.steps
        self.B = cfg.batch
        self.episode = episode
        self.params = ShipParams.from_config(cfg.plant, self.dtype, self.device)
        self.plant = CyberShip2(self.params, cfg.disturbance.frame, cfg.sim.substeps)
        self.path = build_path(cfg.path)
        self.controller = controller or build_controller(cfg, self.params, cfg.seed)
        if observer is None:
            from .estimation import build_observer

            observer = build_observer(cfg, self.params)
        self.observer = observer

    def reference(self):
        t = torch.arange(self.T + 1, dtype=torch.float64) * self.h
        return tuple(x.to(self.device, self.dtype) for x in self.path.evaluate(t))

    def run(self, progress: bool = False, log=None) -> RunResult:
        cfg, B, T, h, dt, dev = self.cfg, self.B, self.T, self.h, self.dtype, self.device
        t0 = time.perf_counter()
        dist = self.disturbance_factory(cfg.disturbance, T, h, B, cfg.seed, dt, dev, self.episode)
        eta_d, eta_d_dot, eta_d_ddot = self.reference()
        eta = eta_d[0].expand(B, 3) + torch.tensor(cfg.initial.offset, dtype=dt, device=dev)
        nu = torch.tensor(cfg.initial.nu0, dtype=dt, device=dev).expand(B, 3).clone()
        eta = eta.clone()
        self.controller.reset(B, dt, dev, self.episode)
        self.observer.reset(eta, nu, self.episode)

        step_fields = {"U": (3,), "gamma": (3,), "gamma_tilde": (3,), **self.controller.record_fields}
        state_fields = {"eta": (3,), "nu": (3,), **self.observer.record_fields}
        rec = Recorder(T, B, cfg.record.every, dt, dev, step_fields, state_fields)
        acc = MetricsAccumulator(T, h, cfg.metrics.t_after, B, dt, dev)

        alive = torch.ones(B, dtype=torch.bool, device=dev)
        div_step = torch.full((B,), T + 1, dtype=torch.long, device=dev)
        reason = torch.zeros(B, dtype=torch.long, device=dev)
        pos_b, vel_b = cfg.sim.position_bound, cfg.sim.velocity_bound
        on_cpu = dev.type == "cpu"

        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=T, desc=cfg.name, unit="step", delay=2.0, leave=False, file=sys.stderr)

        obs_fields = {}
        for k in range(T + 1):
            ref = Reference(eta_d[k:k + 1], eta_d_dot[k:k + 1], eta_d_ddot[k:k + 1])
            e = eta_d[k] - eta
            e = torch.cat([e[:, :2], wrap_angle(e[:, 2:3])], -1)
            acc.add_state(k, e)
            obs, obs_fields = self.observer.observe(k, eta, nu)
            rec.state(k, eta=eta, nu=nu, **obs_fields)
            if k == T:
                break
            U, info = self.controller.act(k, obs, ref)
            gamma, gamma_tilde = dist(k, nu)
            acc.add_input(k, U)
            rec.step(k, {"U": U, "gamma": gamma, "gamma_tilde": gamma_tilde, **info})
            if log is not None:
                log.step(k, e, U, info)
            eta_n, nu_n = self.plant.step(eta, nu, U, gamma, h)
            self.observer.after_control(k, U)
            # divergence (issue 2), on the device
            finite = torch.isfinite(eta_n).all(-1) & torch.isfinite(nu_n).all(-1)
            big = (eta_n.abs() > pos_b).any(-1) | (nu_n.abs() > vel_b).any(-1)
            bad = alive & (~finite | big)
            div_step = torch.where(bad, torch.full_like(div_step, k + 1), div_step)
            reason = torch.where(bad, torch.where(finite, 2, 1), reason)
            alive = alive & ~bad
            a = alive[:, None]
            eta = torch.where(a, eta_n, eta)
            nu = torch.where(a, nu_n, nu)
            if bar is not None:
                bar.update(1)
            if on_cpu and k % 100 == 99 and not bool(alive.any()):
                break  # every ship has diverged; nothing left to simulate
        if bar is not None:
            bar.close()

        div_np = div_step.cpu().numpy()
        reasons = reason.cpu().numpy()
        diverged_mask = div_np <= T
        diverged = []
        for b in np.nonzero(diverged_mask)[0]:
            s = int(div_np[b])
            why = "state not finite" if reasons[b] == 1 else "state beyond sim.position_bound/velocity_bound"
            diverged.append({"ship": int(b), "step": s, "t": s * h, "reason": why})
            print(f"acship: ship {b} diverged at step {s} (t = {s * h:.2f} s): {why}; "
                  "its later samples are NaN", file=sys.stderr)

        arrays = rec.numpy(div_np)
        arrays["t"] = arrays["step_index"] * h
        arrays["eta_d"] = eta_d[arrays["step_index"]].cpu().numpy()[:, None, :].repeat(B, 1)
        arrays["diverged_step"] = np.where(diverged_mask, div_np, -1)
        per_ship = acc.result(diverged_mask)
        per_ship.update(self.controller.metrics_extra())
        wall = time.perf_counter() - t0
        extra = self.controller.extras() if hasattr(self.controller, "extras") else {}
        arrays.update(extra.get("arrays", {}))
        return RunResult(cfg, arrays, per_ship, aggregate(per_ship), diverged, wall, extra)


def simulate(cfg: RunConfig, progress: bool = False, controller=None, observer=None,
             episode: int = 0, log=None, disturbance=None) -> RunResult:
    return Simulation(cfg, controller, observer, episode, disturbance).run(progress=progress, log=log)

