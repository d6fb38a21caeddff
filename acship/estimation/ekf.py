"""Extended Kalman filter over [eta, nu] (optionally [eta, nu, b]) for B ships (D30).

Two backends with one interface (``reset``, ``update``, ``predict``, ``x``, ``P``):

- :class:`TorchEKF` (default): all ships at once as (B, n) and (B, n, n)
  tensors, on the run's device.
- :class:`FilterpyEKF`: one ``filterpy.kalman.ExtendedKalmanFilter`` per
  ship, the reference.  It loops over ships at every step (the only per-step
  loop over ships in the project, allowed for this reference backend); use
  it for checks and small batches.

Both run the same algebra, filterpy's (Labbe, filterpy ``EKF.py``):

    predict:  x = f(x, U_k),  P = F P F^T + Q_k                   (model.py)
    update:   S = H P H^T + R,  K = P H^T S^-1,  y = z - H x with y_psi wrapped to [-pi, pi) (D15),
              x = x + K y,  P = (I - K H) P (I - K H)^T + K R K^T  (Joseph form)

with H = [I_3, 0] (position and heading are measured, D30).  A ship without a
new sample at step k (lower rate, dropout) skips its update.  The state keeps
psi continuous (D6): only the innovation is wrapped, so a measurement
sequence that crosses +-pi gives a continuous estimate.  Everything runs in
float64 (covariance updates lose symmetry and definiteness in float32).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..plant.gnc import wrap_angle
from .model import DiscreteShipModel, process_noise


class TorchEKF:
    """Batched EKF.  ``R``: (B, 3) measurement variances [m^2, m^2, rad^2]; ``qw``, ``add``: Q_k's parts."""

    def __init__(self, model: DiscreteShipModel, R: torch.Tensor, qw: torch.Tensor, add: torch.Tensor):
        self.model, self.n = model, model.n
        self.R = torch.diag_embed(R.to(torch.float64))                      # (B, 3, 3)
        self.qw, self.add = qw, add
        dev = R.device
        self.I = torch.eye(self.n, dtype=torch.float64, device=dev)
        self.H = self.I[:3]                                                  # (3, n)

    def reset(self, x0: torch.Tensor, P0: torch.Tensor) -> None:
        """Start the filter at x0: (B, n), P0: (B, n, n)."""
        self.x, self.P = x0.to(torch.float64).clone(), P0.to(torch.float64).clone()

    def update(self, z: torch.Tensor, fresh: torch.Tensor) -> None:
        """Measurement update for the ships with ``fresh``: (B,) True; z: (B, 3)."""
        P, x, R = self.P, self.x, self.R
        PHT = P[:, :, 0:3]                                                   # P H^T
        S = PHT[:, 0:3, :] + R                                               # H P H^T + R
        SI = torch.linalg.inv_ex(S)[0]                                       # no raise on a diverged ship
        K = PHT @ SI                                                         # (B, n, 3)
        y = z.to(torch.float64) - x[:, 0:3]
        y = torch.cat([y[:, 0:2], wrap_angle(y[:, 2:3])], -1)
        x_new = x + (K @ y[:, :, None])[:, :, 0]
        I_KH = self.I - K @ self.H
        P_new = (I_KH @ P) @ I_KH.transpose(1, 2) + (K @ R) @ K.transpose(1, 2)
        m = fresh.to(torch.bool)
        self.x = torch.where(m[:, None], x_new, x)
        self.P = torch.where(m[:, None, None], P_new, P)

    def predict(self, U: torch.Tensor) -> None:
        """Time update over one control step with the applied input U_k: (B, 3) (D6 zero-order hold)."""
        x_next, F, G = self.model.jacobians(self.x, U.to(torch.float64))
        Q = process_noise(G, self.qw, self.add)
        self.x = x_next
        self.P = (F @ self.P) @ F.transpose(1, 2) + Q


def _wrap_np(a):
    return np.mod(a + math.pi, 2.0 * math.pi) - math.pi


def _residual(z, hx):
    """z - h(x) with the heading innovation wrapped to [-pi, pi) (D15)."""
    y = z - hx
    y[2] = _wrap_np(y[2])
    return y


class FilterpyEKF:
    """Reference backend: one filterpy ExtendedKalmanFilter per ship (loops over ships by design)."""

    def __init__(self, model: DiscreteShipModel, R: torch.Tensor, qw: torch.Tensor, add: torch.Tensor):
        from filterpy.kalman import ExtendedKalmanFilter

        class _ShipEKF(ExtendedKalmanFilter):
            # filterpy's predict_x is linear (x = F x + B u); the nonlinear model's
            # prediction, computed with F, is handed in through _x_next.
            def predict_x(self, u=0):
                self.x = self._x_next

        self.model, self.n = model, model.n
        self.device = R.device
        Rn = R.detach().cpu().double().numpy()
        self.filters = []
        for b in range(Rn.shape[0]):
            kf = _ShipEKF(dim_x=self.n, dim_z=3)
            kf.R = np.diag(Rn[b])
            self.filters.append(kf)
        self.qw = qw.detach().cpu().double().numpy()
        self.add = add.detach().cpu().double().numpy()
        self.H = np.eye(3, self.n)

    def reset(self, x0: torch.Tensor, P0: torch.Tensor) -> None:
        """Start each ship's filter at x0: (B, n), P0: (B, n, n)."""
        xs, Ps = x0.detach().cpu().double().numpy(), P0.detach().cpu().double().numpy()
        for b, kf in enumerate(self.filters):
            kf.x = xs[b].reshape(self.n, 1).copy()
            kf.P = Ps[b].copy()

    def update(self, z: torch.Tensor, fresh: torch.Tensor) -> None:
        """The measurement update with z: (B, 3) for the ships whose ``fresh``: (B,) is set."""
        zs, fr = z.detach().cpu().double().numpy(), fresh.detach().cpu().numpy()
        H = self.H
        for b, kf in enumerate(self.filters):
            if fr[b]:
                kf.update(zs[b].reshape(3, 1), lambda x: H, lambda x: H @ x, residual=_residual)

    def predict(self, U: torch.Tensor) -> None:
        """One prediction step with the applied input U: (B, 3), ship by ship."""
        Ud = U.detach().to(torch.float64)
        for b, kf in enumerate(self.filters):
            x = torch.as_tensor(kf.x[:, 0], dtype=torch.float64, device=Ud.device)
            x_next, F, G = self.model.jacobians_one(x, Ud[b])
            G = G.cpu().numpy()
            kf.F = F.cpu().numpy()
            kf.Q = G @ np.diag(self.qw) @ G.T + np.diag(self.add)
            kf._x_next = x_next.cpu().numpy().reshape(self.n, 1)
            kf.predict()

    @property
    def x(self) -> torch.Tensor:
        """The state estimates: (B, n)."""
        return torch.as_tensor(np.stack([kf.x[:, 0] for kf in self.filters]), device=self.device)

    @property
    def P(self) -> torch.Tensor:
        """The covariances: (B, n, n)."""
        return torch.as_tensor(np.stack([kf.P for kf in self.filters]), device=self.device)


BACKENDS = {"torch": TorchEKF, "filterpy": FilterpyEKF}
