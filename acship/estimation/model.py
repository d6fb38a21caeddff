"""The EKF's process model: the nominal CyberShip II discretised exactly like the plant (D6).

State x = [eta (3), nu (3)] or, with the bias augmented, [eta, nu, b (3)].
One control step of length h maps

    x_{k+1} = f(x_k, U_k, Gamma_k),   Gamma_k = b_k + w_k   (w_k = 0 in the mean)

with f the plant's classical RK4 under zero-order hold of U_k and Gamma_k
(:class:`acship.plant.CyberShip2`, same ``substeps`` and D5 frame), and
b_{k+1} = b_k.  Gamma is the disturbance of paper eq. 3-4: the filter's model
has no deterministic part (eq. 53) and a zero-mean white part w_k, held over
the step like the plant's Gamma_tilde_k = Delta xi_k / sqrt(h) (D8).

Jacobians come from torch autograd (``torch.func.jacrev``): F = df/dx and
G = df/dw at w = 0.  The ships are independent, so the Jacobian of
sum_b f(x_b) with respect to x is the stack of the per-ship Jacobians; one
reverse pass per state component gives all B of them at once (no loop over
ships).  :meth:`DiscreteShipModel.jacobians_one` is the plain per-ship
``torch.autograd.functional.jacobian`` used by the filterpy reference backend.

Process noise (D8 consistency).  The plant's stochastic impulse over a step
is Gamma_tilde_k held for h with covariance diag(Delta^2) / h, entering f
exactly as w does, so to first order

    Q_k = G_k diag(q^2 / h) G_k^T + h diag(s_eta^2 I_3, 0_3 [, s_b^2 I_3])

with q = ``estimator.process_noise`` (Delta of D8).  For the D5 'paper-eq1'
frame, tau_env = M R^T Gamma, so nu_dot gets R(psi)^T Gamma directly and
G_nu ~ h R^T: Q_nu ~ h R^T diag(q^2) R, the Wiener-acceleration discretisation
(Bar-Shalom et al. 2001, Sect. 6.2), and G_eta ~ (h^2 / 2) R R^T couples eta.
The other frames (inertial-force, body-force) pick up M^-1 through the same G.
s_eta (``position_process_noise``) keeps P regular; s_b is ``bias_noise``
(the bias is a random walk, b_{k+1} = b_k + N(0, s_b^2 h)).
"""

from __future__ import annotations

import torch

from ..plant.cybership2 import CyberShip2, ShipParams


class DiscreteShipModel:
    """f(x, U, w) of one control step (D6), batched over ships; float64 throughout.

    ``params``: ShipParams (rebuilt in float64 if given in float32); ``frame``:
    the D5 frame of Gamma (a name or the ``[disturbance]`` section,
    :func:`acship.plant.frames.build_frame`); ``h``, ``substeps`` as the plant's; ``bias``: augment.
    """

    def __init__(self, params: ShipParams, frame, h: float, substeps: int = 1, bias: bool = False):
        if params.M.dtype != torch.float64:
            params = ShipParams(params.M.double(), params.Minv.double(), params.damping.double())
        self.params, self.h, self.substeps, self.bias = params, float(h), substeps, bias
        self.n = 9 if bias else 6
        self.plant = CyberShip2(params, frame, substeps)
        self.frame = self.plant.frame   # the frame's registered name

    def step(self, x: torch.Tensor, U: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
        """x_{k+1}: (B, n) from x_k: (B, n), U_k: (B, 3) and the held noise w_k: (B, 3) (default 0)."""
        gamma = x[:, 6:9] if self.bias else torch.zeros_like(U)
        if w is not None:
            gamma = gamma + w
        eta, nu = self.plant.step(x[:, 0:3], x[:, 3:6], U, gamma, self.h)
        parts = [eta, nu, x[:, 6:9]] if self.bias else [eta, nu]
        return torch.cat(parts, -1)

    def jacobians(self, x: torch.Tensor, U: torch.Tensor):
        """(x_{k+1}: (B, n), F = df/dx: (B, n, n), G = df/dw at w = 0: (B, n, 3)), batched."""
        x = x.detach()
        U = U.detach().to(x.dtype)
        w = torch.zeros_like(U)

        def summed(xx, ww):
            out = self.step(xx, U, ww)
            return out.sum(0), out

        (jx, jw), out = torch.func.jacrev(summed, argnums=(0, 1), has_aux=True)(x, w)
        return out.detach(), jx.permute(1, 0, 2), jw.permute(1, 0, 2)

    def jacobians_one(self, x: torch.Tensor, U: torch.Tensor):
        """Per-ship reference: (x_{k+1}: (n,), F: (n, n), G: (n, 3)) for one ship's x: (n,), U: (3,)."""
        x = x.detach()
        U = U.detach().to(x.dtype)
        w = torch.zeros(3, dtype=x.dtype, device=x.device)

        def one(xx, ww):
            return self.step(xx[None], U[None], ww[None])[0]

        F, G = torch.autograd.functional.jacobian(one, (x, w))
        return one(x, w).detach(), F, G

    def noise_diag(self, q, s_eta: float, s_b: float, device) -> tuple[torch.Tensor, torch.Tensor]:
        """(diag(q^2 / h): (3,), the additive diagonal h diag(s_eta^2, 0, [s_b^2]): (n,)) of Q_k."""
        qw = torch.as_tensor(q, dtype=torch.float64, device=device) ** 2 / self.h
        add = torch.zeros(self.n, dtype=torch.float64, device=device)
        add[0:3] = s_eta ** 2 * self.h
        if self.bias:
            add[6:9] = s_b ** 2 * self.h
        return qw, add


def process_noise(G: torch.Tensor, qw: torch.Tensor, add: torch.Tensor) -> torch.Tensor:
    """Q = G diag(qw) G^T + diag(add) (module docstring); G: (..., n, 3) -> (..., n, n)."""
    return (G * qw) @ G.transpose(-1, -2) + torch.diag_embed(add)
