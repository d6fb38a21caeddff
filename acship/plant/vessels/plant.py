"""A registered vessel as the closed-loop engine's plant (acship.engine.step.ClosedLoop), batched over ships.

The engine's step works on the planar state eta = (x, y, psi), nu = (u, v, r): (B, 3) (what the controller,
the recorder and the metrics see, D4, D31).  :class:`VesselPlant` steps a vessel of 3 or 6 DOF with the
interface of :class:`acship.plant.cybership2.CyberShip2`::

    eta, nu = plant.step(eta, nu, U, gamma, h, tau_body=None, current=None)

- the body force is tau = R(psi)^T U + tau_body (U the inertial demand of D4, applied exactly with the
  ``ideal`` actuators; ``tau_body`` the force an actuator model delivers plus a sea model's force), held over
  the step and put into the vessel's DOF by ``vessel.embed_force``;
- ``current`` = V_c^n: (B, 2), held in NED over the step; each substep sees it in its own body frame,
  nu_c = R(psi)^T [V_c^n; 0] (Fossen 2021 Sec. 10.3), and the vessel takes it through its relative velocity;
- the step is the vessel's own integrator (``vessel.step``: for the Otter and the supply vessel PVS's
  semi-implicit Euler), ``substeps`` times with h / substeps;
- a 6-DOF vessel (the Otter) keeps its full state (z, phi, theta; w, p, q) here: ``start`` sets it from the
  planar initial state (heave, roll, pitch and their rates 0), ``step`` advances it and returns its planar view
  (``vessel.horizontal``), ``keep(alive)`` (called by the engine after its divergence check) freezes the
  full state of a diverged ship with its planar one, and ``reset_ships(mask, eta, nu)`` restarts some ships of
  the batch as ``start`` starts all (the Gymnasium batch's per-ship episodes).  A 3-DOF vessel's state is the
  planar state itself.

Gamma, the paper's disturbance of CyberShip II (eq. 3, 4, 53), is not applied: the config check refuses its
windows on another vessel, whose sea is ``[sea]``'s model: its current enters through the relative velocity
(``current``), its wind, waves and drift through ``tau_body`` (docs/SEA.md).
"""

from __future__ import annotations

import torch

from ..cybership2 import ShipParams
from ..frames import rotate_to_body
from .base import Vessel

PLANAR = (0, 1, 5)


def planar_to_full(x: torch.Tensor, dof: int) -> torch.Tensor:
    """(B, 3) planar (x, y, psi) or (u, v, r) as (B, dof), zero in heave, roll and pitch."""
    if dof == 3:
        return x
    z = torch.zeros_like(x[:, :1])
    return torch.cat((x[:, 0:2], z, z, z, x[:, 2:3]), -1)


class VesselPlant:
    """The vessel ``vessel`` behind the engine's plant interface (module docstring)."""

    def __init__(self, vessel: Vessel, substeps: int = 1):
        if substeps < 1:
            raise ValueError(f"sim.substeps: must be >= 1, got {substeps}")
        self.vessel, self.substeps = vessel, substeps
        self.full: tuple[torch.Tensor, torch.Tensor] | None = None
        self._next: tuple[torch.Tensor, torch.Tensor] | None = None

    def start(self, eta: torch.Tensor, nu: torch.Tensor) -> None:
        """The episode's initial state from the planar eta, nu: (B, 3) (a 6-DOF vessel upright and at rest in
        heave, roll and pitch)."""
        d = self.vessel.dof
        self.full = (planar_to_full(eta, d), planar_to_full(nu, d)) if d == 6 else None
        self._next = None

    def reset_ships(self, mask: torch.Tensor, eta: torch.Tensor, nu: torch.Tensor) -> None:
        """Start a new episode for the ships in ``mask`` ((B,) bool) from the planar eta, nu: (B, 3), as
        :meth:`start` starts a whole batch (heave, roll, pitch and their rates 0); the other ships keep their full
        state.  One batched ``torch.where``, no loop over ships (the Gymnasium batch's per-ship reset)."""
        d = self.vessel.dof
        self._next = None
        if d == 3:
            return
        new = (planar_to_full(eta, d), planar_to_full(nu, d))
        if self.full is None or self.full[0].shape[0] != eta.shape[0]:
            self.full = new
            return
        m = mask[:, None]
        self.full = (torch.where(m, new[0], self.full[0]), torch.where(m, new[1], self.full[1]))

    def state(self, eta: torch.Tensor, nu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The full (eta, nu): (B, dof) behind the planar eta, nu: (B, 3) (started from them where no episode
        was started, or the batch changed)."""
        if self.vessel.dof == 3:
            return eta, nu
        if self.full is None or self.full[0].shape[0] != eta.shape[0]:
            self.start(eta, nu)
        return self.full

    def step(self, eta, nu, U, gamma, h, tau_body=None, current=None):
        """One control step of length h (module docstring): eta, nu, U: (B, 3); ``tau_body``: (B, 3) or None;
        ``current``: (B, 2) or None; ``gamma`` unused.  Returns the planar (eta, nu) at k + 1."""
        v = self.vessel
        c, s = torch.cos(eta[:, 2:3]), torch.sin(eta[:, 2:3])
        tau = rotate_to_body(c, s, U)
        if tau_body is not None:
            tau = tau + tau_body
        e, n = self.state(eta, nu)
        hs = h / self.substeps
        Vc = None if current is None else torch.cat((current, torch.zeros_like(current[:, :1])), -1)
        for i in range(self.substeps):
            nu_c = None
            if Vc is not None:   # V_c^n in this substep's body frame (psi: the last entry of eta)
                ci, si = (c, s) if i == 0 else (torch.cos(e[:, -1:]), torch.sin(e[:, -1:]))
                nu_c = rotate_to_body(ci, si, Vc)
            e, n = v.step(e, n, tau, hs, nu_c)
        if v.dof == 3:
            return e, n
        self._next = (e, n)
        return v.horizontal(e, n)

    def keep(self, alive: torch.Tensor) -> None:
        """After the engine's divergence check: the ships in ``alive`` ((B, 1) bool) take the state ``step``
        reached, the others keep theirs (a diverged ship is frozen whole)."""
        if self._next is None:
            return
        self.full = (torch.where(alive, self._next[0], self.full[0]), torch.where(alive, self._next[1], self.full[1]))
        self._next = None


def nominal_params(vessel: Vessel) -> ShipParams:
    """A controller's nominal model of ``vessel`` in the engine's planar form (D1, D3's table): M the planar
    block (surge, sway, yaw) of the vessel's mass matrix and the damping table's constant terms c0 the planar
    block of its linear damping D (d11 = D11, d22 = D22, d23 = D23, d32 = D32, d33 = D33; no |v|, |r| terms).

    For the supply vessel this is its model exactly but for the Coriolis term, which the linear DP model omits
    and CyberShip II's C(nu) of D2 adds (small at station-keeping speeds); for the Otter it leaves out the
    quadratic yaw damping, the cross-flow drag and the coupling to heave, roll and pitch."""
    M = vessel.mass_matrix.detach().to("cpu", torch.float64)
    D = getattr(vessel, "D", None)
    if D is None:
        raise ValueError(f"vessel {vessel.kind!r} has no linear damping matrix D for a nominal model")
    D = D.detach().to("cpu", torch.float64)
    if vessel.dof == 6:
        M, D = M[PLANAR, :][:, PLANAR], D[PLANAR, :][:, PLANAR]
    M = 0.5 * (M + M.T)
    z = torch.zeros((), dtype=torch.float64)
    table = torch.stack([torch.stack((D[i, j], z, z)) for i, j in ((0, 0), (1, 1), (1, 2), (2, 1), (2, 2))])
    dev, dt = vessel.mass_matrix.device, vessel.mass_matrix.dtype
    return ShipParams(M.to(dev, dt), torch.linalg.inv(M).to(dev, dt), table.to(dev, dt))
