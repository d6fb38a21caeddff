"""6-DOF rigid-body helpers, batched over ships (Fossen 2021, Ch. 2-3; SNAME notation, NED frame).

Every function takes a leading ship dimension: ``a: (B, 3)``, ``nu: (B, 6)``, ``eta: (B, 6)``.
"""

from __future__ import annotations

import torch


def smtrx(a: torch.Tensor) -> torch.Tensor:
    """S(a): (..., 3, 3), the skew-symmetric matrix with S(a) b = a x b (Fossen 2021, Ch. 2)."""
    x, y, z = a.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(a.shape[:-1] + (3, 3))


def hmtrx(r: torch.Tensor) -> torch.Tensor:
    """H(r): (6, 6) system transformation [[I, S(r)^T], [0, I]] from a point r to the CO.

    M_CO = H^T M_CG H (Fossen 2021, Ch. 3)."""
    H = torch.eye(6, dtype=r.dtype, device=r.device)
    H[0:3, 3:6] = smtrx(r).T
    return H


def rzyx(phi: torch.Tensor, theta: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
    """R(Theta): (B, 3, 3), zyx Euler angles, BODY to NED (Fossen 2021, Ch. 2)."""
    cphi, sphi = torch.cos(phi), torch.sin(phi)
    cth, sth = torch.cos(theta), torch.sin(theta)
    cpsi, spsi = torch.cos(psi), torch.sin(psi)
    rows = [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth,
            spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi,
            -sth, cth * sphi, cth * cphi]
    return torch.stack(rows, -1).reshape(phi.shape + (3, 3))


def tzyx(phi: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """T(Theta): (B, 3, 3), body rates to Euler-angle rates (Fossen 2021, Ch. 2; singular at theta = +-90 deg)."""
    cphi, sphi = torch.cos(phi), torch.sin(phi)
    cth, sth = torch.cos(theta), torch.sin(theta)
    o, z = torch.ones_like(phi), torch.zeros_like(phi)
    rows = [o, sphi * sth / cth, cphi * sth / cth, z, cphi, -sphi, z, sphi / cth, cphi / cth]
    return torch.stack(rows, -1).reshape(phi.shape + (3, 3))


def euler_kinematics(eta: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
    """eta_dot = J(eta) nu: (B, 6), with J = diag(R(Theta), T(Theta)) (Fossen 2021, Ch. 2)."""
    phi, theta, psi = eta[:, 3], eta[:, 4], eta[:, 5]
    p_dot = (rzyx(phi, theta, psi) @ nu[:, 0:3, None])[..., 0]
    a_dot = (tzyx(phi, theta) @ nu[:, 3:6, None])[..., 0]
    return torch.cat((p_dot, a_dot), -1)


def current_in_body(psi: torch.Tensor, speed: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
    """nu_c: (B, 3), body components (u_c, v_c, 0) of a current of ``speed`` (m/s) towards ``direction``
    beta_c (rad, from north) in NED: u_c = V_c cos(beta_c - psi), v_c = V_c sin(beta_c - psi) (Fossen 2021, Ch. 10)."""
    d = direction - psi
    return torch.stack((speed * torch.cos(d), speed * torch.sin(d), torch.zeros_like(d)), -1)


def current_acceleration(nu_c: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """d/dt nu_c: (B, 3) for a current constant in NED, seen in BODY: -S([0, 0, r]) nu_c = (r v_c, -r u_c, 0)."""
    return torch.stack((r * nu_c[:, 1], -r * nu_c[:, 0], torch.zeros_like(r)), -1)
