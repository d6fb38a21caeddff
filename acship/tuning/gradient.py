"""Gain tuning by backpropagation through whole episodes of the eager (torch) engine.

The eager closed loop is differentiable end to end: the CyberShip II model and its RK4 step, the
disturbance (eq. 53 and the stochastic part, functions of the ship's velocity) and the controller
are torch operations, so the cost of an episode has a gradient with respect to a gain held as a
tensor.  :class:`CostTap` wraps the controller: it puts the searched gains in as tensors after
each ``reset`` and adds up the differentiable cost from what the controller sees at each step
(the true position, no sensors), over the samples t_0..t_(T-1):

    rmse_<ax>_<w> = sqrt(mean_k e_ax,k^2),   rmse_pos_<w> = sqrt(rmse_x^2 + rmse_y^2),
    effort_<w> = h sum_k ||U_k||^2,          tv_<w> = sum_k ||U_k - U_(k-1)||          (D31)

with w = all or after (t_k >= metrics.t_after).  The parameters are theta = log(gain) on a log
scale (a positive gain stays positive) or the gain itself, stepped by Adam and projected back
into [low, high].  One iteration runs ``ships`` ships (split over the tuning seeds as Optuna's
trials are), so N iterations spend the same N * ships ship-episodes as N Optuna trials; where
episodes are long, ``duration`` shortens the tuning episodes (the reported cost is always that of
full episodes, by :func:`acship.tuning.objective.run_chunks`).

A controller is tunable by gradient when, after ``reset``, it holds each tuned gain as a tensor
attribute of the key's last name (TDC: ``kp``, ``kd``, ``mbar``), or when ``GAIN_SLOTS`` names
where its gains live.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from ..errors import ConfigError
from .space import Space, apply_values, current_value

#: controller.kind -> (attribute holding a list of gain tensors, the names of its elements)
GAIN_SLOTS = {"pid_ff": ("gains", ("kp", "ki", "kd", "mff")), "pid": ("gains", ("kp", "ki", "kd", "mff"))}

_SUPPORTED = {f"rmse_{a}_{w}" for a in ("x", "y", "psi", "pos") for w in ("all", "after")} | {
    f"{m}_{w}" for m in ("effort", "tv") for w in ("all", "after")}


def _slot(ctrl, name: str):
    """(getter, setter) of the tensor gain ``name`` on a controller after its reset."""
    if isinstance(getattr(ctrl, name, None), torch.Tensor):
        return (lambda: getattr(ctrl, name)), (lambda t: setattr(ctrl, name, t))
    slot = GAIN_SLOTS.get(getattr(ctrl, "kind", ""))
    if slot is not None and name in slot[1]:
        i = slot[1].index(name)
        lst = getattr(ctrl, slot[0])
        return (lambda: lst[i]), (lambda t: lst.__setitem__(i, t))
    raise ConfigError(f"--method gradient: controller {ctrl.kind!r} does not hold gain {name!r} as a tensor "
                      "after reset; tune it with --method optuna")


class CostTap:
    """Wraps a controller: the searched gains as tensors, and the differentiable D31 cost."""

    def __init__(self, inner, gains: dict, weights: dict, h: float, t_after: float):
        self.inner, self.gains, self.weights, self.h = inner, gains, weights, h
        self.k_after = int(math.ceil(t_after / h - 1e-9))
        self.kind = inner.kind
        self.record_fields = inner.record_fields

    def __getattr__(self, name):  # everything else is the wrapped controller's
        return getattr(self.inner, name)

    def reset(self, batch, dtype, device, episode=0):
        """The inner reset, then each tuned gain replaced by its tensor (B-independent, (n,))."""
        self.inner.reset(batch, dtype, device, episode)
        for name, value in self.gains.items():
            get, put = _slot(self.inner, name)
            put(value.to(dtype=get().dtype, device=get().device).reshape(get().shape))
        z = torch.zeros(batch, dtype=dtype, device=device)
        self.sq = {w: torch.zeros(batch, 3, dtype=dtype, device=device) for w in ("all", "after")}
        self.n = {"all": 0, "after": 0}
        self.effort, self.tv = {"all": z, "after": z}, {"all": z, "after": z}
        self.u_prev = None

    def set_alive(self, alive):
        """Hand the live ships to the wrapped controller."""
        self.inner.set_alive(alive)

    def act(self, k, obs, ref):
        """The wrapped controller's (U, info), accumulating the squared tracking error for the cost."""
        U, info = self.inner.act(k, obs, ref)
        e = ref.eta_d - obs.eta
        e = torch.cat([e[:, :2], torch.atan2(torch.sin(e[:, 2:3]), torch.cos(e[:, 2:3]))], -1)  # D15 wrap
        for w in ("all", "after") if k >= self.k_after else ("all",):
            self.sq[w] = self.sq[w] + e * e
            self.n[w] += 1
            self.effort[w] = self.effort[w] + self.h * (U * U).sum(-1)
            if self.u_prev is not None and (w == "all" or k > self.k_after):
                self.tv[w] = self.tv[w] + torch.sqrt(((U - self.u_prev) ** 2).sum(-1) + 1e-30)
        self.u_prev = U
        return U, info

    def cost(self) -> torch.Tensor:
        """Mean over ships of sum_m w_m metric_m, a scalar with its graph."""
        total = 0.0
        for m, wt in self.weights.items():
            kind, w = m.rsplit("_", 1)
            if kind == "effort":
                v = self.effort[w]
            elif kind == "tv":
                v = self.tv[w]
            else:
                ms = self.sq[w] / max(self.n[w], 1)
                ax = kind.split("_", 1)[1]
                v = (ms[:, 0] + ms[:, 1]).sqrt() if ax == "pos" else ms[:, _axis(ax)].sqrt()
            total = total + wt * v
        return total.mean()


def _axis(ax: str) -> int:
    return {"x": 0, "y": 1, "psi": 2}[ax]


def check_gradient_space(space: Space) -> None:
    """A one-line ConfigError for a space the gradient tuner cannot take."""
    for m in space.cost:
        if m not in _SUPPORTED:
            raise ConfigError(f"{space.source}: cost.{m}: --method gradient takes only "
                              f"{', '.join(sorted(_SUPPORTED))}")
    for p in space.params:
        if p.integer:
            raise ConfigError(f"{space.source}: params.{p.name!r}: an integer parameter cannot be tuned by gradient")
        if not (p.key.startswith("controller.") and p.key.count(".") in (1, 2)):
            raise ConfigError(f"{space.source}: params.{p.name!r}: --method gradient tunes controller gains "
                              "(controller.<k> or controller.params.<k>) only")


class GainVector:
    """The searched parameters as Adam's leaf tensors theta (log or linear), and the gains from them."""

    def __init__(self, space: Space, cfg_dict: dict, values: dict | None = None):
        self.space, self.cfg_dict = space, cfg_dict
        self.theta = {}
        for p in space.params:
            cur = current_value(cfg_dict, p.key, p.name)
            v = values[p.name] if values else (cur[p.index] if p.index is not None else
                                              (float(np.exp(np.mean(np.log(np.abs(cur) + 1e-300))))
                                               if isinstance(cur, list) else cur))
            v = min(max(float(v), p.low), p.high)
            self.theta[p.name] = torch.tensor(math.log(v) if p.log else v, dtype=torch.float64, requires_grad=True)

    def values(self) -> dict:
        """name -> the gain as a float."""
        return {p.name: float(self._gain(p).detach()) for p in self.space.params}

    def _gain(self, p):
        t = self.theta[p.name]
        return t.exp() if p.log else t

    def tensors(self) -> dict:
        """The last name of each tuned key -> its gain tensor (1-D), built from theta with its graph."""
        out = {}
        for key in dict.fromkeys(p.key for p in self.space.params):
            cur = current_value(self.cfg_dict, key, key)
            elems = [torch.tensor(float(x), dtype=torch.float64) for x in cur] if isinstance(cur, list) else \
                [torch.tensor(float(cur), dtype=torch.float64)]
            for p in self.space.params:
                if p.key != key:
                    continue
                if p.index is None:
                    elems = [self._gain(p)] * len(elems)
                else:
                    elems[p.index] = self._gain(p)
            out[key.rsplit(".", 1)[1]] = torch.stack(elems)
        return out

    def project(self) -> None:
        """theta back into its range after a step."""
        with torch.no_grad():
            for p in self.space.params:
                lo, hi = (math.log(p.low), math.log(p.high)) if p.log else (p.low, p.high)
                self.theta[p.name].clamp_(lo, hi)


def episode_cost(cfg_dict: dict, space: Space, gains: GainVector, seed: int, ships: int,
                 overrides=()) -> tuple[torch.Tensor, object]:
    """(differentiable cost, RunResult) of one eager episode of ``ships`` ships on ``seed``."""
    from ..config import load_config
    from ..control.base import CONTROLLERS
    from ..engine.runner import simulate

    cfg = load_config(cfg_dict, list(overrides), batch=ships, seed=seed)
    inner = CONTROLLERS.get(cfg.controller.kind).from_config(cfg)
    tap = CostTap(inner, gains.tensors(), space.cost, cfg.sim.dt, cfg.metrics.t_after)
    from .objective import quiet_divergence

    with quiet_divergence():
        result = simulate(cfg, controller=tap)
    return tap.cost(), result


def tune_gradient(cfg_dict: dict, space: Space, budget: int, lr: float = 0.1, duration: float | None = None,
                  progress=None) -> dict:
    """``budget`` Adam steps, each on ``space.ships`` ships over the tuning seeds (gradients summed
    seed by seed, weighted by ships); returns the best iterate's values and its full-episode cost."""
    from .objective import run_chunks

    check_gradient_space(space)
    gains = GainVector(space, cfg_dict)
    opt = torch.optim.Adam(list(gains.theta.values()), lr=lr)
    over = [f"sim.duration={duration}"] if duration is not None else []
    t0 = time.perf_counter()
    history, spent = [], 0
    for it in range(budget):
        opt.zero_grad()
        total = 0.0
        for seed, n in zip(space.seeds, space.ships_per_seed()):
            c, _ = episode_cost(cfg_dict, space, gains, seed, n, over)
            (c * n / space.ships).backward()
            total += float(c.detach()) * n / space.ships
            spent += n
        history.append({"iteration": it, "cost": total, **gains.values()})
        if not math.isfinite(total) or any(not torch.isfinite(t.grad).all() for t in gains.theta.values()):
            break
        opt.step()
        gains.project()
        if progress is not None:
            progress(f"step {it + 1}/{budget} cost {total:.5g}  ({time.perf_counter() - t0:.0f} s)")
    finite = [h for h in history if math.isfinite(h["cost"])]
    if not finite:
        raise RuntimeError("tune: the gradient tuner's first episode diverged; start from other gains")
    best = min(finite, key=lambda h: h["cost"])
    best_values = {p.name: best[p.name] for p in space.params}
    full = np.concatenate([c for _, c in run_chunks(apply_values(cfg_dict, space, best_values), space)])
    return {"method": "gradient", "best_value": float(np.mean(full)), "best_params": best_values,
            "tuning_cost": best["cost"], "trials": len(history), "ship_episodes": spent,
            "budget_ship_episodes": budget * space.ships, "lr": lr, "duration": duration,
            "history": history, "wall_s": time.perf_counter() - t0}
