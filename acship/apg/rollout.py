"""One episode of B ships through the engine's :class:`~acship.engine.step.ClosedLoop`, with its graph.

The eager engine is differentiable end to end: the RK4 step of eq. 1 (D6), the disturbance (eq. 3, 4,
53; its stochastic part fixed at set-up, eq. 53 a function of nu), the TDC law (eq. 17-18) and the
policy are torch operations, and the loop's freeze of a diverged ship is a ``torch.where``.
:class:`Rollout` steps such an episode one control step at a time, adds up the step cost (below) with
its graph, and cuts the graph where a training window ends (:meth:`Rollout.detach`).

Step cost (D31's tracking errors and effort, squared), of the step k -> k+1::

    c_k = w_pos (e_x,k+1^2 + e_y,k+1^2) + w_psi e_psi,k+1^2 + w_effort ||U_k||^2,    e = eta_d - eta (D15 wrap)

on the true state (not what sensors report).  The per-episode plant and disturbance come from
:func:`episode_parts`, the one place a training episode's ship is built: a domain randomisation wraps
or replaces it to draw each episode's ships.
"""

from __future__ import annotations

import torch

from ..control.base import Observation, Reference
from ..engine.build import Parts, build_parts
from ..engine.step import ClosedLoop, divergence_bounds
from ..plant.gnc import wrap_angle


def episode_parts(cfg, controller, episode: int) -> Parts:
    """The parts of training episode ``episode`` of ``cfg`` around ``controller`` (the plant, the
    disturbance factory, the path, the observer): the hook for per-episode ships."""
    parts = build_parts(cfg, controller=controller)
    if hasattr(parts.plant, "reset"):   # a randomised plant: episode ``episode``'s ships (acship.plant.randomise)
        parts.plant.reset(cfg.batch, cfg.seed, episode)
    return parts


def tracking_error(eta_d: torch.Tensor, eta: torch.Tensor) -> torch.Tensor:
    """e = eta_d - eta with e_psi wrapped (eq. 5, D15): (B, 3)."""
    e = eta_d - eta
    return torch.cat([e[:, :2], wrap_angle(e[:, 2:3])], -1)


def step_cost(e: torch.Tensor, U: torch.Tensor, w_pos: float, w_psi: float, w_effort: float) -> torch.Tensor:
    """(B,) the step cost of the module docstring from e: (B, 3) and U: (B, 3)."""
    return w_pos * (e[:, 0] ** 2 + e[:, 1] ** 2) + w_psi * e[:, 2] ** 2 + w_effort * (U * U).sum(-1)


def _detached(v):
    if isinstance(v, torch.Tensor):
        return v.detach()
    if isinstance(v, list):
        return [_detached(x) for x in v]
    if isinstance(v, tuple):
        return tuple(_detached(x) for x in v)
    return v


def detach_observer(observer) -> None:
    """Detach every tensor an observer carries from step to step (a sensor's delay line, a filter's
    estimate), so that no graph reaches past a window's end."""
    for name, v in list(vars(observer).items()):
        d = _detached(v)
        if d is not v:
            setattr(observer, name, d)
    for name, v in list(vars(observer).items()):   # a deque of samples
        if hasattr(v, "maxlen") and hasattr(v, "clear"):
            items = [_detached(x) for x in v]
            v.clear()
            v.extend(items)


class Rollout:
    """Episode ``episode`` of ``cfg.batch`` ships under ``controller`` (an :class:`APGPolicyController`),
    stepped by :meth:`step`; ``k`` is the next control step, ``T`` the episode's steps."""

    def __init__(self, cfg, controller, episode: int, weights: tuple[float, float, float]):
        parts = episode_parts(cfg, controller, episode)
        self.cfg, self.controller, self.weights = cfg, controller, weights
        self.T, self.h, B = cfg.steps, cfg.sim.dt, cfg.batch
        dt, dev = parts.dtype, parts.device
        dist = parts.disturbance(cfg.disturbance, self.T, self.h, B, cfg.seed, dt, dev, episode)
        t = torch.arange(self.T + 1, dtype=torch.float64) * self.h     # as the runner's reference
        self.eta_d, self.eta_d_dot, self.eta_d_ddot = (x.to(dev, dt) for x in parts.path.evaluate(t))
        self.eta = (self.eta_d[0].expand(B, 3) + torch.tensor(cfg.initial.offset, dtype=dt, device=dev)).clone()
        self.nu = torch.tensor(cfg.initial.nu0, dtype=dt, device=dev).expand(B, 3).clone()
        controller.reset(B, dt, dev, episode)
        parts.observer.reset(self.eta, self.nu, episode)
        self.observer = parts.observer
        self.alive = torch.ones(B, dtype=torch.bool, device=dev)
        controller.set_alive(self.alive)
        self.loop = ClosedLoop(parts.plant, controller, parts.observer, dist, self.h,
                               divergence_bounds(cfg.sim.position_bound, cfg.sim.velocity_bound, dt, dev))
        self.k = 0
        self.obs, _ = self.loop.observe(0, self.eta, self.nu)
        self.sq = torch.zeros(B, 3, dtype=dt, device=dev)        # sum of e^2 (detached), for the report
        self.effort = torch.zeros(B, dtype=dt, device=dev)

    def reference(self, k: int) -> Reference:
        """The path at step k, rows (1, 3)."""
        return Reference(self.eta_d[k:k + 1], self.eta_d_dot[k:k + 1], self.eta_d_ddot[k:k + 1])

    def step(self) -> torch.Tensor:
        """One control step k -> k+1; returns the step cost c_k: (B,) with its graph."""
        k = self.k
        out = self.loop.step(k, self.eta, self.nu, self.obs, self.reference(k), self.alive)
        self.eta, self.nu, self.alive = out.eta, out.nu, out.alive
        self.k = k + 1
        self.obs, _ = self.loop.observe(self.k, self.eta, self.nu)
        e = tracking_error(self.eta_d[self.k], self.eta)
        with torch.no_grad():   # report only: D31's sums, never differentiated
            self.sq += e.detach() ** 2
            self.effort += self.h * (out.U.detach() ** 2).sum(-1)
        return step_cost(e, out.U, *self.weights)

    def features(self) -> torch.Tensor:
        """The critic's input at the current state: [policy observation, k / T]: (B, obs_dim + 1)."""
        x, _, _ = self.controller.observe(self.obs, self.reference(min(self.k, self.T)))
        frac = torch.full((x.shape[0], 1), self.k / self.T, dtype=x.dtype, device=x.device)
        return torch.cat([x, frac], -1)

    def detach(self) -> None:
        """Cut the graph here: the state, the observation, the controller's and observer's histories."""
        self.eta, self.nu = self.eta.detach(), self.nu.detach()
        o = self.obs
        self.obs = Observation(o.eta.detach(), None if o.nu is None else o.nu.detach(), o.velocity_estimated)
        self.controller.detach_state()
        detach_observer(self.observer)

    def metrics(self) -> dict:
        """Per-ship D31-style figures of the steps so far (samples k = 1..k): rmse_pos, rmse_psi, effort (B,)."""
        n = max(self.k, 1)
        ms = self.sq / n
        return {"rmse_pos": (ms[:, 0] + ms[:, 1]).sqrt(), "rmse_psi": ms[:, 2].sqrt(), "effort": self.effort}
