"""Nonlinear model-predictive control with input limits over the 3-DOF model (``controller.kind = "mpc"``).

At each control step, per ship, the multiple-shooting NLP (J. B. Rawlings, D. Q. Mayne, M. M. Diehl,
Model Predictive Control: Theory, Computation, and Design, 2nd ed. 2017, the direct multiple-shooting
method of its numerical-optimal-control chapter)

    min over U_0..U_(N-1), X_1..X_N
        sum_(j=1..N) (eta_j - eta_r(t_j))^T Q (eta_j - eta_r(t_j))
      + sum_(j=0..N-1) U_j^T R U_j + (U_j - U_(j-1))^T S (U_j - U_(j-1))     (U_(-1): the input applied last)
    s.t. X_0 = [eta, nu] (measured),  X_(j+1) = RK4(X_j, U_j; dt_mpc),  |U_j| <= u_max (per axis)
         and, with ``tau_max`` given, |R(psi_j)^T U_j| <= tau_max (per axis; psi_j the heading of X_j)

is solved with IPOPT through CasADi, and U_0 is applied (held over the control step, D6).  With
``hold`` = n > 1 the NLP is solved at every n-th control step only (steps 0, n, 2n, ... of the episode)
and its U_0 is held over the n steps between: a zero-order hold at the MPC update rate 1 / (n h);
``hold`` = dt_mpc / h holds U_0 over one prediction step, the input the NLP's own model assumes.  X is
[eta, nu]; the model is eq. 1 with D2, D3 and D4 (tau = R(psi)^T U) on the nominal M and D(nu)
(the plant's own, D1, D3, times ``inertia_scale``, ``damping_scale``) without disturbance, its
|u|, |v|, |r| of D3 smoothed to sqrt(y^2 + 1e-6) (IPOPT needs a twice-differentiable NLP: with
the kink at 0 it cycles when a velocity crosses zero); the input limit is on U itself, the input
the plant takes (D4).  ``tau_max`` adds a body-frame limit on tau = R(psi_j)^T U_j (D4) at the heading the
model predicts at the start of prediction step j (X_0's for j = 0): an actuator envelope is a body-frame
box (docs/ACTUATORS.md, ``max_forces``), which no inertial box on U equals at every heading; empty (the
default) adds no constraint and leaves the NLP as above.  The reference ahead is the second-order
Taylor extrapolation of what every controller is handed at t_k, eta_r(t_k + tau) = eta_d + tau eta_d_dot
+ tau^2 / 2 eta_d_ddot (no preview of the path beyond it); its heading is shifted by a multiple of 2 pi to
within pi of the ship's (D15).  nu is R(psi)^T eta_dot with eta_dot by D13 (``controller.velocity``).

CasADi over acados: CasADi's wheels are pip-installable with IPOPT bundled and need no code
generation toolchain.  CasADi does not batch NLPs, so each ship is its own solve of one NLP
built once: in this process one ship after another (``workers = 0``), or in ``workers`` processes
each holding its own copy (chunks of ships per step; the same results, IPOPT being deterministic).
Each solve is warm-started from that ship's previous solution (primal and dual; unshifted, the
control step being a fraction of ``dt_mpc``; with ``hold`` = dt_mpc / h it is one prediction step
old, still unshifted, and IPOPT starts from it as from any other guess); its wall time is recorded per ship and step
(``solve_time``).  A solve that IPOPT does not report successful is recorded per ship and step
(``solver_failed``, a log line naming ship, step and IPOPT's status) and that ship's input is NaN,
so the runner marks it diverged at the next step and freezes it; the other ships run on.
"""

from __future__ import annotations

import time
import weakref
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import ConfigError
from ..logs import get_logger
from ..plant.gnc import inertial_to_body, wrap_angle
from .base import Controller, register_controller
from .common import VelocitySource, check_gains, nominal_model

LOG = get_logger("acship.control")
SMOOTH = 1e-3  # |y| ~ sqrt(y^2 + SMOOTH^2) in the model (m/s, rad/s): IPOPT needs a smooth NLP
EXTRA = "controller.kind = 'mpc' needs the optional extra 'mpc' (CasADi): pip install 'acship[mpc]'"


def require_casadi():
    """The casadi module, or a ConfigError naming the extra to install."""
    try:
        import casadi
    except ImportError:
        raise ConfigError(EXTRA) from None
    return casadi


def model_rhs(ca, M: np.ndarray, damping: np.ndarray, x, U):
    """[eta_dot, nu_dot] of eq. 1 (D2, D3, D4, no disturbance) as a CasADi expression; x: 6, U: 3."""
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = ca.cos(psi), ca.sin(psi)
    tau = ca.vertcat(c * U[0] + s * U[1], -s * U[0] + c * U[1], U[2])
    a = M[1, 1] * v + M[1, 2] * r
    b = M[0, 0] * u
    d = damping
    au, av, ar = (ca.sqrt(y * y + SMOOTH * SMOOTH) for y in (u, v, r))
    d11 = d[0, 0] + d[0, 1] * au + d[0, 2] * u * u
    d22, d23, d32, d33 = (d[i, 0] + d[i, 1] * av + d[i, 2] * ar for i in range(1, 5))
    cd = ca.vertcat(d11 * u - a * r, b * r + d22 * v + d23 * r, a * u - b * v + d32 * v + d33 * r)
    nu_dot = ca.mtimes(ca.DM(np.linalg.inv(M)), tau - cd)
    return ca.vertcat(c * u - s * v, s * u + c * v, r, nu_dot)


class MPCProblem:
    """The NLP of the module docstring, built once; :meth:`solve` for one ship."""

    def __init__(self, p, M: np.ndarray, damping: np.ndarray):
        ca = require_casadi()
        self.p, N, dt = p, p.horizon, p.dt_mpc
        x, U = ca.SX.sym("x", 6), ca.SX.sym("U", 3)
        f = ca.Function("f", [x, U], [model_rhs(ca, M, damping, x, U)])
        k1 = f(x, U)
        k2 = f(x + 0.5 * dt * k1, U)
        k3 = f(x + 0.5 * dt * k2, U)
        k4 = f(x + dt * k3, U)
        F = ca.Function("F", [x, U], [x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)])
        # parameters: x0 (6), eta_d, eta_d_dot, eta_d_ddot (3 each, at t_k), U applied last (3)
        P = ca.SX.sym("P", 18)
        Us = [ca.SX.sym(f"U{j}", 3) for j in range(N)]
        Xs = [ca.SX.sym(f"X{j + 1}", 6) for j in range(N)]
        Q, R, S = (ca.diag(ca.DM(v)) for v in (p.q, p.r, p.r_rate))
        J, g, xk, uk = 0, [], P[0:6], P[15:18]
        for j in range(N):
            g.append(Xs[j] - F(xk, Us[j]))
            t = (j + 1) * dt
            err = Xs[j][0:3] - (P[6:9] + t * P[9:12] + (0.5 * t * t) * P[12:15])
            du = Us[j] - uk
            J += ca.mtimes([err.T, Q, err]) + ca.mtimes([Us[j].T, R, Us[j]]) + ca.mtimes([du.T, S, du])
            xk, uk = Xs[j], Us[j]
        n_dyn = 6 * N
        if p.tau_max:                   # |R(psi_j)^T U_j| <= tau_max, psi_j the heading of X_j (X_0 = P[0:6])
            for j in range(N):
                psi = P[2] if j == 0 else Xs[j - 1][2]
                c, s = ca.cos(psi), ca.sin(psi)
                g.append(ca.vertcat(c * Us[j][0] + s * Us[j][1], -s * Us[j][0] + c * Us[j][1], Us[j][2]))
        w = ca.vertcat(*Us, *Xs)
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.max_iter": p.max_iter, "ipopt.tol": p.tol, "ipopt.warm_start_init_point": "yes"}
        self.solver = ca.nlpsol("mpc", "ipopt", {"x": w, "p": P, "f": J, "g": ca.vertcat(*g)}, opts)
        umax = np.tile(np.asarray(p.u_max, dtype=float), N)
        self.lbx = np.concatenate([-umax, np.full(6 * N, -np.inf)])
        self.ubx = np.concatenate([umax, np.full(6 * N, np.inf)])
        self.n_w, self.n_g = 9 * N, n_dyn + (3 * N if p.tau_max else 0)
        if p.tau_max:                   # dynamics rows = 0, body-frame rows within +-tau_max
            tmax = np.tile(np.asarray(p.tau_max, dtype=float), N)
            self.lbg = np.concatenate([np.zeros(n_dyn), -tmax])
            self.ubg = np.concatenate([np.zeros(n_dyn), tmax])
        else:
            self.lbg = self.ubg = 0.0

    def cold_start(self, x0: np.ndarray) -> tuple:
        """(w0, lam_x0, lam_g0): zero input, the state held at x0, zero multipliers."""
        N = self.p.horizon
        return (np.concatenate([np.zeros(3 * N), np.tile(x0, N)]), np.zeros(self.n_w), np.zeros(self.n_g))

    def solve(self, param: np.ndarray, warm) -> tuple:
        """(U_0 (3,), warm start for the next step, success, IPOPT status, iterations, seconds) for one ship;
        ``param``: (18,) as laid out in ``__init__``; ``warm``: (w0, lam_x0, lam_g0) or None."""
        if warm is None:
            warm = self.cold_start(param[0:6])
        t0 = time.perf_counter()
        sol = self.solver(x0=warm[0], lam_x0=warm[1], lam_g0=warm[2], p=param, lbx=self.lbx, ubx=self.ubx,
                          lbg=self.lbg, ubg=self.ubg)
        seconds = time.perf_counter() - t0
        st = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        nxt = (w, np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel())
        ok = bool(st.get("success", False)) and bool(np.isfinite(w).all())
        return w[0:3].copy(), nxt, ok, str(st.get("return_status", "")), int(st.get("iter_count", -1)), seconds


_WORKER: MPCProblem | None = None


def _init_worker(p, M, damping) -> None:
    global _WORKER
    torch.set_num_threads(1)
    _WORKER = MPCProblem(p, M, damping)


def _solve_chunk(tasks: list) -> list:
    """Solve ``[(param, warm), ...]`` in a worker process, one ship after another."""
    return [_WORKER.solve(param, warm) for param, warm in tasks]


@register_controller("mpc")
class MPCController(Controller):
    """NMPC, one CasADi/IPOPT solve per ship and step; state: each ship's warm start and last input."""

    @dataclass(frozen=True)
    class Params:
        """Horizon, weights, input limits and solver settings of the NLP (module docstring)."""

        #: N, the number of prediction steps
        horizon: int = 10
        #: dt_mpc, the prediction step (s); the horizon spans N dt_mpc
        dt_mpc: float = 0.1
        #: diagonal of Q, the weight on the pose error (x, y in m; psi in rad)
        q: list = field(default_factory=lambda: [100.0, 100.0, 100.0])
        #: diagonal of R, the weight on U
        r: list = field(default_factory=lambda: [1e-3, 1e-3, 1e-3])
        #: diagonal of S, the weight on the change of U from one prediction step to the next
        r_rate: list = field(default_factory=lambda: [1e-2, 1e-2, 1e-2])
        #: |U_i| <= u_max_i (N, N, N m), the input the plant takes (D4)
        u_max: list = field(default_factory=lambda: [50.0, 50.0, 10.0])
        #: |(R(psi)^T U)_i| <= tau_max_i (N, N, N m), the body-frame input at the predicted heading; [] for none
        tau_max: list = field(default_factory=list)
        #: IPOPT's iteration limit per solve
        max_iter: int = 100
        #: IPOPT's convergence tolerance
        tol: float = 1e-6
        #: solve at every hold-th control step and hold U_0 over the steps between (module docstring)
        hold: int = 1
        #: 0: solve the ships one after another in this process; n: in n worker processes
        workers: int = 0
        #: the model's M is the plant's (D1) times this
        inertia_scale: float = 1.0
        #: the model's D(nu) is the plant's (D3) times this
        damping_scale: float = 1.0

    record_fields = {"solve_time": (), "solver_failed": (), "solver_iterations": ()}
    tensorboard_scalars = {"solve_time": "control"}

    @classmethod
    def parse_params(cls, params):
        """``[controller.params]`` as ``Params``; positive horizon, weights and limits, whole-number counts."""
        p = super().parse_params(params)
        check_gains(p, 0.0, strict=True, names=("horizon", "dt_mpc", "q", "u_max", "max_iter", "tol",
                                                 "inertia_scale", "hold"))
        check_gains(p, 0.0, strict=False, names=("r", "r_rate", "workers", "damping_scale"))
        if p.tau_max and (not isinstance(p.tau_max, (list, tuple)) or len(p.tau_max) != 3):
            raise ConfigError(f"controller.params.tau_max: {p.tau_max!r}; allowed: [] or three values > 0 "
                              "(surge N, sway N, yaw N m)")
        check_gains(p, 0.0, strict=True, names=("tau_max",))
        for key in ("horizon", "max_iter", "workers", "hold"):
            if not isinstance(getattr(p, key), int):
                raise ConfigError(f"controller.params.{key}: expected a whole number, got {getattr(p, key)!r}")
        return p

    @classmethod
    def check_config(cls, cfg) -> None:
        """Parse the Params and require CasADi (the NLP solver)."""
        cls.parse_params(cfg.controller.params)
        require_casadi()

    def __init__(self, params=None, h: float = 0.02, velocity: str = "difference", plant_params=None):
        self.p, self.h = params or self.Params(), h
        self.vel = VelocitySource(h, velocity)
        M, D = nominal_model(plant_params, self.p.inertia_scale, self.p.damping_scale)
        self.M, self.damping = M.numpy(), D.numpy()
        self.problem = MPCProblem(self.p, self.M, self.damping) if self.p.workers == 0 else None
        self.pool = None
        self._alive = None

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg``: its Params, the step h, the velocity source and the plant's model."""
        return cls(cls.parse_params(cfg.controller.params), cfg.sim.dt, cfg.controller.velocity, plant_params)

    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: no warm starts, zero last inputs."""
        self.B, self.dtype, self.device = batch, dtype, device
        self.vel.reset()
        self.warm = [None] * batch
        self.u_last = np.zeros((batch, 3))
        self.u_held = np.full((batch, 3), np.nan)
        self.steps = 0
        self._alive = None
        self.failures: list[dict] = []
        self.time_sum = np.zeros(batch)
        self.time_max = np.zeros(batch)
        self.n_solves = np.zeros(batch)
        if self.p.workers > 0 and self.pool is None:
            import multiprocessing

            self.pool = ProcessPoolExecutor(self.p.workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_init_worker, initargs=(self.p, self.M, self.damping))
            weakref.finalize(self, self.pool.shutdown, wait=False, cancel_futures=True)

    def set_alive(self, alive) -> None:
        """The (B,) bool of live ships: a diverged ship is not solved for."""
        self._alive = alive

    def _solve(self, params: np.ndarray, ships: list) -> list:
        """One solve per ship in ``ships`` (in this process or the pool), in the order given."""
        tasks = [(params[b], self.warm[b]) for b in ships]
        if self.pool is None:
            return [self.problem.solve(param, warm) for param, warm in tasks]
        n = self.p.workers
        chunks = [tasks[i::n] for i in range(n)]
        done = list(self.pool.map(_solve_chunk, chunks))
        out = [None] * len(tasks)
        for i, res in enumerate(done):
            out[i::n] = res
        return out

    def act(self, k, obs, ref):
        """(U_k: (B, 3), solver outputs): one NLP solve per live ship, or, on a step between two solves
        (``hold`` > 1), the input of the last solve held (solve_time and solver_iterations NaN: no solve)."""
        eta = obs.eta
        eta_dot = self.vel(obs)       # every step: the difference velocity (D13) needs each step's pose
        B = eta.shape[0]
        as_t = lambda a: torch.as_tensor(a, dtype=self.dtype).to(self.device)   # noqa: E731
        step, self.steps = self.steps, self.steps + 1
        if step % self.p.hold:
            nan = np.full(B, np.nan)
            return as_t(self.u_held), {"solve_time": as_t(nan), "solver_failed": as_t(np.zeros(B)),
                                       "solver_iterations": as_t(nan)}
        nu = inertial_to_body(eta[:, 2], eta_dot)
        eta_d = ref.eta_d.expand(B, 3)
        # heading of the reference within pi of the ship's (D15): psi + ssa(psi_d - psi)
        psi_r = eta[:, 2:3] + wrap_angle(eta_d[:, 2:3] - eta[:, 2:3])
        eta_r = torch.cat([eta_d[:, :2], psi_r], -1)
        x = torch.cat([eta, nu, eta_r, ref.eta_d_dot.expand(B, 3), ref.eta_d_ddot.expand(B, 3)], -1)
        params = np.concatenate([x.detach().to("cpu", torch.float64).numpy(), self.u_last], 1)
        alive = (np.ones(B, bool) if self._alive is None else self._alive.detach().cpu().numpy())
        ships = [b for b in range(B) if alive[b]]
        U = np.full((B, 3), np.nan)
        seconds, failed, iters = np.full(B, np.nan), np.zeros(B), np.full(B, np.nan)
        for b, (u0, nxt, ok, status, n_iter, sec) in zip(ships, self._solve(params, ships)):
            seconds[b], iters[b] = sec, n_iter
            self.time_sum[b] += sec
            self.time_max[b] = max(self.time_max[b], sec)
            self.n_solves[b] += 1
            if ok:
                U[b], self.warm[b], self.u_last[b] = u0, nxt, u0
            else:
                failed[b] = 1.0
                self.failures.append({"ship": b, "step": k, "t": round(k * self.h, 9), "status": status})
                LOG.warning(f"acship: mpc: ship {b}, step {k} (t = {k * self.h:.12g} s): IPOPT returned "
                            f"{status!r}; the ship is stopped (NaN input) and marked diverged")
        self.u_held = U
        return as_t(U), {"solve_time": as_t(seconds), "solver_failed": as_t(failed),
                         "solver_iterations": as_t(iters)}

    def metrics_extra(self) -> dict:
        """Per ship: mean and max solve time per step (s), and the number of failed solves."""
        n = np.maximum(self.n_solves, 1)
        fails = np.zeros(self.B)
        for f in self.failures:
            fails[f["ship"]] += 1
        return {"mpc_solve_time_mean": self.time_sum / n, "mpc_solve_time_max": self.time_max,
                "mpc_failures": fails}

    def extras(self) -> dict:
        """``mpc_failures``: (n, 2) int array of [ship, step] for each failed solve (also in trajectory.npz)."""
        arr = np.array([[f["ship"], f["step"]] for f in self.failures], dtype=np.int64).reshape(-1, 2)
        return {"arrays": {"mpc_failures": arr}, "mpc_failures": list(self.failures)}


__all__ = ["EXTRA", "MPCController", "MPCProblem", "require_casadi"]
