"""The gradient of the truncated cost with respect to the policy's weights, over the horizon.

For H control steps from t = 0 of episode 0 (the policy fixed, no critic),

    J_H(theta) = 1/(H B) sum_ships sum_{k<H} c_k(theta)         (the step cost of acship.apg.rollout)

and ||dJ_H/dtheta||_2 over every policy weight.  Through a long horizon the chain of Jacobians of the
closed loop (RK4 of eq. 1 and the TDC's TDE recursion, eq. 17-18) makes this gradient grow or vanish;
short windows with a terminal value (acship.apg.train) are the remedy (Xu et al., ICLR 2022, Sect. 3).
"""

from __future__ import annotations

import time

import torch

from ..engine.build import cpu_threads, torch_threads
from .network import build_policy, policy_from_state, read_policy_file
from .options import check_horizon
from .policy import APGPolicyController
from .rollout import Rollout


def truncated_cost(cfg, settings, policy, H: int, episode: int = 0) -> torch.Tensor:
    """J_H (module docstring) with its graph: a scalar."""
    ctrl = APGPolicyController(cfg, policy, settings.env)
    roll = Rollout(cfg, ctrl, episode, (settings.w_pos, settings.w_psi, settings.w_effort))
    total = 0.0
    for _ in range(H):
        total = total + roll.step()
    return total.mean() / H


def gradient_norms(config, horizons, overrides=(), policy_file=None, ships=None, output_init=None) -> list[dict]:
    """[{horizon, grad_norm, cost, wall_s}] for each H of ``horizons`` (each checked as apg.horizon)."""
    import dataclasses

    from .train import load_training_config

    extra = [f"apg.ships={ships}"] if ships is not None else []
    if output_init is not None:
        extra.append(f"apg.output_init={output_init}")
    cfg, st = load_training_config(config, [*overrides, *extra])
    for H in horizons:
        check_horizon(dataclasses.replace(st, horizon=H), cfg.steps)
    if policy_file is not None:
        policy = policy_from_state(read_policy_file(policy_file, "--policy"))
    else:
        policy = build_policy(st.env.obs_dim, st.hidden, cfg.seed, st.output_init)
    rows = []
    with torch_threads(cpu_threads(cfg)):
        for H in horizons:
            t0 = time.perf_counter()
            policy.zero_grad()
            J = truncated_cost(cfg, st, policy, H)
            J.backward()
            g = torch.sqrt(sum((p.grad ** 2).sum() for p in policy.parameters() if p.grad is not None))
            rows.append({"horizon": H, "grad_norm": float(g), "cost": float(J.detach()),
                         "wall_s": time.perf_counter() - t0})
    return rows
