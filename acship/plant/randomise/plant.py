"""The plant of B ships with their own parameters (eq. 1, D1-D6), redrawn per episode
(:mod:`acship.plant.randomise`)."""

from __future__ import annotations

import numpy as np
import torch

from ..cybership2 import ShipParams
from ..frames import build_frame
from .draws import DRAW_COLUMNS, Randomiser, build_randomiser, draw_uniforms, ship_inertia, split_inertia


class PerShipParams:
    """The plant parameters of B ships: M, Minv: (B, 3, 3); damping: (B, 5, 3), rows d11, d22, d23, d32, d33.

    ``ship(b)`` is ship b's :class:`~acship.plant.cybership2.ShipParams` (for reference computations)."""

    def __init__(self, M: torch.Tensor, damping: torch.Tensor, dtype, device):
        M = M.double()
        m11, m22, m23, m33 = M[:, 0, 0], M[:, 1, 1], M[:, 1, 2], M[:, 2, 2]
        det = m22 * m33 - m23 * m23          # the 2x2 sway-yaw block (m12 = m13 = 0, D1)
        z = torch.zeros_like(m11)
        Minv = torch.stack((1.0 / m11, z, z, z, m33 / det, -m23 / det, z, -m23 / det, m22 / det), -1).reshape(-1, 3, 3)
        self.M, self.Minv = M.to(device, dtype), Minv.to(device, dtype)
        self.damping = damping.double().to(device, dtype)

    def ship(self, b: int) -> ShipParams:
        """Ship b's parameters as a :class:`ShipParams` (M, Minv: (3, 3); damping: (5, 3))."""
        return ShipParams(self.M[b], self.Minv[b], self.damping[b])


class _PerShipMT:
    """M^T of B ships in the place of a frame's ``M_T`` (D5): ``x @ m`` is x_b M_b^T per ship, x: (B, 3).

    Written entry by entry for CyberShip II's structure (m12 = m13 = 0, M symmetric), so ship b's
    numbers do not depend on B."""

    def __init__(self, m11, m22, m23, m33):
        self.m11, self.m22, self.m23, self.m33 = m11, m22, m23, m33

    def __rmatmul__(self, x: torch.Tensor) -> torch.Tensor:
        x0, x1, x2 = x[..., 0:1], x[..., 1:2], x[..., 2:3]
        return torch.cat((self.m11 * x0, self.m22 * x1 + self.m23 * x2, self.m23 * x1 + self.m33 * x2), -1)


# --------------------------------------------------------------------------- the plant
class RandomisedCyberShip2:
    """CyberShip II with per-ship parameters (eq. 1, D1-D6), redrawn per episode; the runner's plant interface.

    ``reset(B, seed, episode)`` draws ships 0..B-1 of a run (the runner calls it as an episode starts);
    ``redraw(mask, seeds, episodes)`` redraws single ships, ship i as a one-ship run with ``seeds[i]`` in
    ``episodes[i]`` (the Gymnasium batch); ``step`` is RK4 of eq. 1 as :func:`acship.plant.cybership2.rk4_step`.
    ``factors`` holds the current ships' :class:`ShipFactors`; ``time_constant_scale``: (B, 3) the lag factors.
    """

    def __init__(self, nominal: ShipParams, randomiser: Randomiser, frame="paper-eq1", substeps: int = 1,
                 inertia_scale: float = 1.0):
        frame = build_frame(frame)
        if substeps < 1:
            raise ValueError(f"sim.substeps: must be >= 1, got {substeps}")
        self.nominal, self.randomiser, self.substeps = nominal, randomiser, substeps
        self.frame_name, self.frame = frame.kind, frame
        self.dtype, self.device = nominal.M.dtype, nominal.M.device
        self.M_RB, self.M_A = split_inertia(nominal.M, inertia_scale)
        self.D0 = nominal.damping.double().cpu()
        self.u, self.draws = None, 0

    # ------------------------------------------------------------ draws
    def reset(self, batch: int, seed: int, episode: int = 0) -> None:
        """Draw ships 0..batch-1 of a run with ``seed`` in ``episode``."""
        self._set(draw_uniforms(seed, batch, episode))

    def redraw(self, mask, seeds, episodes) -> None:
        """Redraw the ships in ``mask`` ((B,) bool): ship i as a one-ship run with ``seeds[i]`` in ``episodes[i]``."""
        mask = np.asarray(mask, dtype=bool)
        u = torch.zeros(mask.shape[0], len(DRAW_COLUMNS), dtype=torch.float64) if self.u is None else self.u.clone()
        for i in np.nonzero(mask)[0]:   # once per episode of a ship, never per step
            u[i] = draw_uniforms(int(seeds[i]), 1, int(episodes[i]))[0]
        self._set(u)

    def _set(self, u: torch.Tensor) -> None:
        self.u, self.draws = u, self.draws + 1
        f = self.factors = self.randomiser.factors(u)
        self.params = PerShipParams(ship_inertia(self.M_RB, self.M_A, f), self.D0[None] * f.damping[:, :, None],
                                    self.dtype, self.device)
        self.time_constant_scale = f.time_constant.to(self.device, self.dtype)
        M, D = self.params.M, self.params.damping
        Mi = self.params.Minv
        # (B, 1) columns: ship b's entries multiply ship b's row, elementwise (no B-dependent kernels)
        self._m11, self._m22, self._m23, self._m33 = (M[:, i, j, None] for i, j in ((0, 0), (1, 1), (1, 2), (2, 2)))
        self._i11, self._i22, self._i23, self._i33 = (Mi[:, i, j, None] for i, j in ((0, 0), (1, 1), (1, 2), (2, 2)))
        self._k = [[D[:, j, c, None] for c in range(3)] for j in range(5)]
        self._MT = _PerShipMT(self._m11, self._m22, self._m23, self._m33)

    # ------------------------------------------------------------ dynamics
    def derivative(self, eta: torch.Tensor, nu: torch.Tensor, U: torch.Tensor, gamma: torch.Tensor,
                   tau_body: torch.Tensor | None = None, current: torch.Tensor | None = None):
        """(eta_dot, nu_dot): (B, 3) each, eq. 1 with ship b's M_b and D_b (D2, D3 expanded; D4, D5 as the frame).

        ``tau_body`` (B, 3): a held body-frame force added to tau; ``current`` (B, 2): a held NED current V_c^n,
        entering as the relative velocity nu_r = nu - R(psi)^T [V_c^n; 0] in C and D, with nu_dot = nu_r_dot +
        [r v_c, -r u_c, 0] (Fossen 2021, Sec. 10.3, as :mod:`acship.plant.cybership2` writes it)."""
        psi = eta[:, 2:3]
        c, s = torch.cos(psi), torch.sin(psi)
        tau = self.frame.tau(c, s, U, gamma, self._MT)
        if tau_body is not None:
            tau = tau + tau_body
        u, v, r = nu[:, 0:1], nu[:, 1:2], nu[:, 2:3]
        if current is not None:
            uc = c * current[:, 0:1] + s * current[:, 1:2]          # nu_c = R(psi)^T V_c^n
            vc = c * current[:, 1:2] - s * current[:, 0:1]
            u, v = u - uc, v - vc
        a = self._m22 * v + self._m23 * r                    # C(nu_r) nu_r, D2
        b = self._m11 * u
        au, av, ar = u.abs(), v.abs(), r.abs()
        k = self._k
        d11 = k[0][0] + k[0][1] * au + k[0][2] * u * u      # D(nu_r) nu_r, D3
        d22, d23, d32, d33 = (k[j][0] + k[j][1] * av + k[j][2] * ar for j in range(1, 5))
        x0 = tau[:, 0:1] - (d11 * u - a * r)
        x1 = tau[:, 1:2] - (b * r + d22 * v + d23 * r)
        x2 = tau[:, 2:3] - (a * u - b * v + d32 * v + d33 * r)
        nu_dot = torch.cat((self._i11 * x0, self._i22 * x1 + self._i23 * x2, self._i23 * x1 + self._i33 * x2), -1)
        if current is not None:
            nu_dot = nu_dot + torch.cat((r * vc, -r * uc, torch.zeros_like(uc)), -1)
        u, v = nu[:, 0:1], nu[:, 1:2]
        eta_dot = torch.cat((c * u - s * v, s * u + c * v, r), -1)
        return eta_dot, nu_dot

    def step(self, eta, nu, U, gamma, h, tau_body=None, current=None):
        """Advance one control step of length h with U, Gamma, ``tau_body`` and ``current`` held (D6): classical
        RK4, ``substeps`` steps, every stage rotating the current with its own psi."""
        dt = h / self.substeps
        f = self.derivative
        for _ in range(self.substeps):
            k1e, k1n = f(eta, nu, U, gamma, tau_body, current)
            k2e, k2n = f(eta + (0.5 * dt) * k1e, nu + (0.5 * dt) * k1n, U, gamma, tau_body, current)
            k3e, k3n = f(eta + (0.5 * dt) * k2e, nu + (0.5 * dt) * k2n, U, gamma, tau_body, current)
            k4e, k4n = f(eta + dt * k3e, nu + dt * k3n, U, gamma, tau_body, current)
            eta = eta + (dt / 6.0) * (k1e + 2.0 * (k2e + k3e) + k4e)
            nu = nu + (dt / 6.0) * (k1n + 2.0 * (k2n + k3n) + k4n)
        return eta, nu

    # ------------------------------------------------------------ actuator lags
    def attach_actuator(self, actuator) -> None:
        """Give a ``limits`` actuator the current ships' lag time constants T_b = T s_T,b per axis: its exact
        zero-order-hold coefficients a = exp(-h / T_b), g = (T_b / h)(1 - a) (0 for T_b = 0) become (B, 3),
        recomputed after every draw.  Other actuators have no lag to randomise and are left as they are."""
        from ..actuators.limits import Limits

        if not isinstance(actuator, Limits):
            return
        T0 = torch.tensor(actuator.params.time_constant, dtype=torch.float64)
        plant, cache = self, {}

        def coefficients(h: float, like: torch.Tensor):
            key = (h, plant.draws, like.dtype, like.device)
            if cache.get("key") != key:
                T = T0 * plant.factors.time_constant                           # (B, 3)
                lag = T > 0
                safe = torch.where(lag, T, torch.ones_like(T))
                a = torch.where(lag, torch.exp(-h / safe), torch.zeros_like(T))
                g = torch.where(lag, (safe / h) * (1.0 - a), torch.zeros_like(T))
                cache.update(key=key, a=a.to(like.device, like.dtype), g=g.to(like.device, like.dtype))
            return cache["a"], cache["g"]

        actuator._coefficients = coefficients


def randomised_plant(cfg, params: ShipParams, actuator=None) -> RandomisedCyberShip2:
    """The randomised plant of ``cfg`` around the nominal ``params`` (``ShipParams.from_config(cfg.plant)``);
    a ``limits`` ``actuator`` of the run gets the ships' lag time constants
    (:meth:`~RandomisedCyberShip2.attach_actuator`)."""
    plant = RandomisedCyberShip2(params, build_randomiser(cfg.randomise), cfg.disturbance, cfg.sim.substeps,
                                 cfg.plant.inertia_scale)
    if actuator is not None:
        plant.attach_actuator(actuator)
    return plant
