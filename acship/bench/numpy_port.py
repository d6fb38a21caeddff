"""The per-ship NumPy port of one AC-TDC episode: what acship is measured against.

A direct port of the paper's MATLAB would be written so: one ship at a time,
per-ship NumPy arrays, the critic loop (D25 `nlms`) and the actor loop (D25
`plain`) iterated step by step (D26), the plant's RK4 in NumPy.  It is also a
check: it gives the same trajectory as acship for one ship (tests/test_fast.py).
"""

from __future__ import annotations

import math
import time

import numpy as np


def _np_sigma(z):
    """eq. 31 / D19, computed as tanh(z / 2) (the printed quotient overflows for z < -709)."""
    return np.tanh(0.5 * z)


def _np_wrap(x):
    """[-pi, pi) (D15)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


class NumpyPlant:
    """CyberShip II (eq. 1, D1-D5) for one ship, the matrices written out as in the paper."""

    def __init__(self, cfg):
        import torch

        from ..plant.cybership2 import ShipParams

        params = ShipParams.from_config(cfg.plant, torch.float64, "cpu")
        self.M = params.M.numpy().copy()
        self.Minv = np.linalg.inv(self.M)
        self.d = params.damping.numpy().copy()            # rows d11, d22, d23, d32, d33 (D3)
        self.frame = cfg.disturbance.frame

    def derivative(self, eta, nu, U, gamma):
        """(eta_dot, nu_dot), each (3,), of one ship for inertial input U and held Gamma (D4, D5)."""
        psi = eta[2]
        c, s = math.cos(psi), math.sin(psi)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        M, d = self.M, self.d
        if self.frame == "paper-eq1":
            tau = R.T @ U + M @ (R.T @ gamma)             # D4, D5
        elif self.frame == "inertial-force":
            tau = R.T @ (U + gamma)
        else:
            tau = R.T @ U + gamma
        u, v, r = nu
        C = np.array([[0.0, 0.0, -M[1, 1] * v - M[1, 2] * r],            # D2
                      [0.0, 0.0, M[0, 0] * u],
                      [M[1, 1] * v + M[1, 2] * r, -M[0, 0] * u, 0.0]])
        d11 = d[0, 0] + d[0, 1] * abs(u) + d[0, 2] * u * u                # D3 / eq. 52
        d22, d23, d32, d33 = (d[i, 0] + d[i, 1] * abs(v) + d[i, 2] * abs(r) for i in range(1, 5))
        D = np.array([[d11, 0.0, 0.0], [0.0, d22, d23], [0.0, d32, d33]])
        nu_dot = self.Minv @ (tau - C @ nu - D @ nu)                      # eq. 1
        return R @ nu, nu_dot

    def rk4(self, eta, nu, U, gamma, h):
        """Classical RK4 over one control step, U and Gamma held (D6)."""
        k1e, k1n = self.derivative(eta, nu, U, gamma)
        k2e, k2n = self.derivative(eta + 0.5 * h * k1e, nu + 0.5 * h * k1n, U, gamma)
        k3e, k3n = self.derivative(eta + 0.5 * h * k2e, nu + 0.5 * h * k2n, U, gamma)
        k4e, k4n = self.derivative(eta + h * k3e, nu + h * k3n, U, gamma)
        return (eta + (h / 6.0) * (k1e + 2.0 * (k2e + k3e) + k4e),
                nu + (h / 6.0) * (k1n + 2.0 * (k2n + k3n) + k4n))


def _check_port_config(cfg) -> None:
    c, lc = cfg.controller, cfg.controller.learner
    need = {"controller.kind": (c.kind, "actdc"), "controller.velocity": (c.velocity, "difference"),
            "controller.tde_recursion": (c.tde_recursion, "own"), "controller.learner.rule": (lc.rule, "paper"),
            "controller.learner.critic_target": (lc.critic_target, "hdp"),
            "controller.learner.actor_step": (lc.actor_step, "plain"),
            "controller.learner.actor": (lc.actor, "network"), "controller.learner.bias": (lc.bias, False),
            "controller.learner.weight_renorm": (lc.weight_renorm, False), "sim.substeps": (cfg.sim.substeps, 1),
            "sensors.enabled": (cfg.sensors.enabled, False), "estimator.kind": (cfg.estimator.kind, "none")}
    for key, (have, want) in need.items():
        if have != want:
            raise ValueError(f"the NumPy port implements {key} = {want!r} only; the config has {have!r}")
    if len(lc.actor_hidden) != 1 or len(lc.critic_hidden) != 1:
        raise ValueError("the NumPy port implements one hidden layer per network (controller.learner.*_hidden)")


def numpy_port_inputs(cfg, ships: int, steps: int | None = None) -> dict:
    """What the port takes from acship as data: the reference path, the held noise and the
    initial weights of ``ships`` ships (each ship's own seeded streams, D8, D21)."""
    import torch

    from ..learning import build_learner
    from ..plant.disturbance import Disturbance
    from ..plant.paths import build_path

    T = cfg.steps if steps is None else steps
    h = cfg.sim.dt
    t = torch.arange(T + 1, dtype=torch.float64) * h
    ref = [x.numpy().copy() for x in build_path(cfg.path).evaluate(t)]
    dist = Disturbance(cfg.disturbance, cfg.steps, h, ships, cfg.seed, torch.float64, "cpu")
    weights = build_learner(cfg.controller.learner, ships, cfg.seed, torch.float64, "cpu").export()
    return {"eta_d": ref[0], "eta_d_dot": ref[1], "eta_d_ddot": ref[2], "steps": T,
            "gamma_tilde": dist.stochastic.numpy()[:T].copy(), "weights": weights}


def numpy_port_episode(cfg, inputs: dict, ship: int = 0, stop_at: float | None = None) -> dict:
    """One ship's AC-TDC episode, written as a direct port of the paper's algorithm would be.

    Per control step (D27): TDC (eq. 17-18, D13 difference, D14, D15, D16 own);
    q = [omega(t-h), omega(t)] (D18); u_AC = actor(q) (eq. 41-44); r (eq. 24);
    the critic loop (eq. 29, D23 hdp: target held, J(c(t-h)) recomputed every
    step; D25 nlms or plain; D26); the actor loop (eq. 45-48, D24, D25 plain;
    D26); U = u_TDC + Mbar^-1 u_AC (eq. 23, D17); the plant by RK4 (D6).
    ``stop_at``: a perf_counter time after which the episode ends early (the
    benchmark's budget); the result says how many steps were run.
    """
    _check_port_config(cfg)
    c, lc = cfg.controller, cfg.controller.learner
    h, T = cfg.sim.dt, inputs["steps"]
    mbar, kp, kd = (np.asarray(x, dtype=np.float64) for x in (c.mbar, c.kp, c.kd))
    gain = 1.0 / mbar if lc.gain == "inverse" else mbar
    scale, exact, nlms_c = lc.action_scale, lc.actor_gradient == "exact", lc.critic_step == "nlms"
    plant = NumpyPlant(cfg)
    W = {k: v[ship].copy() for k, v in inputs["weights"].items()}
    Wa1, Wa2, Wc1, Wc2 = W["W_a1"], W["W_a2"], W["W_c1"], W["W_c2"]
    eta_d, eta_d_dot, eta_d_ddot = inputs["eta_d"], inputs["eta_d_dot"], inputs["eta_d_ddot"]
    g_tilde = inputs["gamma_tilde"][:, ship]
    dwin = [(int(round(t0 / h)), int(round(t1 / h))) for t0, t1 in cfg.disturbance.deterministic_windows]
    d_scale = cfg.disturbance.deterministic_scale

    eta = eta_d[0] + np.asarray(cfg.initial.offset, dtype=np.float64)
    nu = np.asarray(cfg.initial.nu0, dtype=np.float64).copy()
    eta_1 = eta_2 = None
    u_prev = np.zeros(3)                       # D14
    omega_prev, c_prev = None, None
    out = {n: [] for n in ("U", "u_ac", "u_tdc", "J", "e_c", "e_a", "n_c", "n_a")}
    etas = [eta.copy()]
    k_run = T
    for k in range(T):
        # ---- TDC, eq. 17-18
        if eta_1 is None:
            eta_1 = eta_2 = eta
        eta_dot = (eta - eta_1) / h                                      # D13
        e = eta_d[k] - eta
        e[2] = _np_wrap(e[2])                                            # D15
        e_dot = eta_d_dot[k] - eta_dot
        eta_ddot_prev = (eta - 2.0 * eta_1 + eta_2) / (h * h)            # eq. 18
        u_tdc = u_prev - mbar * eta_ddot_prev + mbar * (eta_d_ddot[k] + kd * e_dot + kp * e)   # eq. 17
        # ---- AC, D18, D27
        omega = np.array([e[0], e_dot[0], e[1], e_dot[1], e[2], e_dot[2]])
        if omega_prev is None:
            omega_prev = omega
        q = np.concatenate([omega_prev, omega])
        rho = max(lc.lr_floor, lc.lr_start - lc.lr_decrement * (k // lc.lr_every))   # D28
        h_a = _np_sigma(q @ Wa1)                                         # eq. 41-42
        u_ac = scale * _np_sigma(h_a @ Wa2)                              # eq. 43-44, D17
        r = lc.reward_weight * (q @ q + u_ac @ u_ac)                     # eq. 24, D22
        n_c, e_c = 0, 0.0
        if c_prev is not None and lc.n_c > 0:
            c_now = np.concatenate([q, u_ac])
            target = lc.zeta * (_np_sigma(c_now @ Wc1) @ Wc2)[0] + r     # eq. 29, held (D23 hdp)
            for i in range(lc.n_c):
                phi = _np_sigma(c_prev @ Wc1)                            # eq. 32-33 at c(t-h)
                err = target - (phi @ Wc2)[0]                            # e_c, eq. 29
                if i == 0:
                    e_c = err
                if 0.5 * err * err <= lc.tol_c:                          # D26
                    break
                grad = -phi[:, None]                                     # d e_c / d W_c2 (eq. 35)
                if nlms_c:
                    Wc2 -= rho * err * grad / (lc.nlms_eps + np.sum(grad * grad))   # D25 nlms
                else:
                    Wc2 -= rho * err * grad                              # D25 plain (eq. 39)
                n_c += 1
        n_a, e_a = 0, None
        if lc.n_a > 0:
            for i in range(lc.n_a):
                h_a = _np_sigma(q @ Wa1)
                a = _np_sigma(h_a @ Wa2)
                cc = np.concatenate([q, scale * a])
                th = _np_sigma(cc @ Wc1)
                J = th @ Wc2[:, 0]                                       # e_a = J - O_d, O_d = 0 (eq. 45)
                if i == 0:
                    e_a = J
                if 0.5 * J * J <= lc.tol_a:                              # D26
                    break
                alpha = 0.5 * (1.0 - th * th) * Wc1[12:, :]              # alpha_jk, eq. 48 (as (3, Nc))
                dJ_du = alpha @ Wc2[:, 0]
                dgam = dJ_du * scale * (0.5 * (1.0 - a * a) if exact else 1.0)   # D24
                grad = np.outer(h_a, dgam)                               # eq. 46-47
                Wa2 -= rho * J * grad                                    # D25 plain
                n_a += 1
        h_a = _np_sigma(q @ Wa1)
        u_ac = scale * _np_sigma(h_a @ Wa2)                              # with the updated actor (D27)
        c_prev = np.concatenate([q, u_ac])
        J = (_np_sigma(c_prev @ Wc1) @ Wc2)[0]
        if e_a is None:
            e_a = J
        U = u_tdc + gain * u_ac                                          # eq. 23
        u_prev = u_tdc                                                   # D16 own
        eta_2, eta_1 = eta_1, eta
        omega_prev = omega
        # ---- disturbance (D6-D8) and plant
        gamma = g_tilde[k].copy()
        if d_scale > 0 and any(a0 <= k < a1 for a0, a1 in dwin):
            uu, vv, rr = nu
            st = 0.01 * math.sin(k * h)
            gamma += d_scale * np.array([0.1 * vv ** 3 + 0.06 * uu + st, uu * rr + 0.1 * uu + st,
                                         0.4 * uu * rr + vv * vv + st])   # eq. 53
        eta, nu = plant.rk4(eta, nu, U, gamma, h)
        etas.append(eta.copy())
        for name, val in (("U", U), ("u_ac", u_ac), ("u_tdc", u_tdc), ("J", J), ("e_c", e_c), ("e_a", e_a),
                          ("n_c", n_c), ("n_a", n_a)):
            out[name].append(val)
        if stop_at is not None and time.perf_counter() > stop_at:
            k_run = k + 1
            break
    res = {n: np.asarray(v) for n, v in out.items()}
    res["eta"] = np.asarray(etas)
    res["steps_run"] = k_run
    res["weights"] = {"W_a1": Wa1, "W_a2": Wa2, "W_c1": Wc1, "W_c2": Wc2}
    return res


# ============================================================================
# One configuration, in a fresh process
# ============================================================================
