"""CyberShip II, 3 DOF, fully actuated, batched over ships (paper eq. 1, D1-D6).

    M nu_dot + C(nu) nu + D(nu) nu = tau + tau_env,   eta_dot = R(psi) nu

All functions take a leading ship dimension: ``eta, nu: (B, 3)``.

Beside the paper's inputs (the inertial U of D4 and the held Gamma of D5) the plant takes, where an
actuator or sea model runs, a body-frame force ``tau_body`` (B, 3) held over the step (the actuators'
delivered force, which turns with the hull, plus the sea's force) and an ocean current held in NED
over the step, ``current`` = V_c^n (B, 2).  With a current the model is the relative-velocity form
(Fossen 2021, Sec. 10.3, Property 10.1, an irrotational current constant in NED):

    nu_c = R(psi)^T [V_c^n; 0],   nu_r = nu - nu_c,
    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau + tau_env,
    nu_dot = nu_r_dot + nu_c_dot,  nu_c_dot = [r v_c, -r u_c, 0],   eta_dot = R(psi) nu,

each RK4 stage rotating V_c^n with its own psi.  Without either (the default) the step is the code
path of eq. 1 alone, operation for operation.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..config.checks import register_check
from ..errors import ConfigError
from .frames import build_frame
from .gnc import rotation

# D1: inertia presets.
INERTIA_PRESETS = {
    "paper": [[25.8, 0.0, 0.0], [0.0, 33.8, 1.0115], [0.0, 1.0115, 2.76]],
    # Table 1: m = 23.8, Iz = 1.76, xg = 0.046, Xudot = -2, Yvdot = -10, Yrdot = 0,
    # Nvdot = 0, Nrdot = -1  ->  m23 = m32 = m xg - Yrdot = 1.0948.
    "skjetne2004": [[23.8 + 2.0, 0.0, 0.0], [0.0, 23.8 + 10.0, 23.8 * 0.046],
                    [0.0, 23.8 * 0.046, 1.76 + 1.0]],
}

# D3: damping presets.  d11 = c0 + c1 |u| + c2 u^2; the others c0 + c1 |v| + c2 |r|.
DAMPING_PRESETS = {
    "paper": {  # eq. 52 as printed
        "d11": [0.72, 1.33, 5.87],
        "d22": [0.8896, 36.5, 0.805],
        "d23": [7.25, 0.8451, 3.45],
        "d32": [0.0313, 3.96, 0.13],
        "d33": [1.9, -0.08, 0.75],
    },
    "skjetne2004": {
        "d11": [0.72253, 1.32742, 5.86643],
        "d22": [0.88965, 36.47287, 0.805],
        "d23": [7.250, 0.845, 3.450],
        "d32": [-0.0313, -3.95645, -0.130],
        "d33": [1.900, -0.080, 0.750],
    },
}

@dataclass
class ShipParams:
    """Plant parameters as tensors on the run's device and dtype.

    M: (3, 3); Minv: (3, 3); damping: (5, 3) rows d11, d22, d23, d32, d33.
    """

    M: torch.Tensor
    Minv: torch.Tensor
    damping: torch.Tensor

    @classmethod
    def build(cls, inertia="paper", damping="paper", inertia_matrix=None, inertia_scale=1.0,
              damping_coefficients=None, dtype=torch.float64, device="cpu") -> "ShipParams":
        """M and D(nu) from the presets (D1, D3) or a user's matrix and coefficients, in ``dtype`` on ``device``."""
        M = torch.tensor(inertia_matrix if inertia_matrix else INERTIA_PRESETS[inertia],
                         dtype=torch.float64) * inertia_scale
        if not torch.allclose(M, M.T):
            raise ValueError("plant.inertia_matrix: must be symmetric (D2 assumes a symmetric M)")
        if M[0, 1] != 0 or M[0, 2] != 0:
            raise ValueError("plant.inertia_matrix: m12 and m13 must be 0 (CyberShip II structure, D1)")
        if torch.linalg.eigvalsh(M).min() <= 0:
            raise ValueError("plant.inertia_matrix: must be positive definite")
        table = dict(DAMPING_PRESETS[damping])
        table.update(damping_coefficients or {})
        D = torch.tensor([table[k] for k in ("d11", "d22", "d23", "d32", "d33")], dtype=torch.float64)
        return cls(M.to(device, dtype), torch.linalg.inv(M).to(device, dtype), D.to(device, dtype))

    @classmethod
    def from_config(cls, pc, dtype, device) -> "ShipParams":
        """The parameters of a ``[plant]``-shaped section ``pc``."""
        return cls.build(pc.inertia, pc.damping, pc.inertia_matrix or None, pc.inertia_scale,
                         pc.damping_coefficients, dtype, device)


def coriolis(M: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
    """C(nu): (B, 3, 3), rigid body plus added mass for a symmetric M (D2)."""
    u, v, r = nu.unbind(-1)
    a = M[1, 1] * v + M[1, 2] * r
    b = M[0, 0] * u
    z = torch.zeros_like(u)
    return torch.stack([z, z, -a, z, z, b, a, -b, z], -1).reshape(nu.shape[:-1] + (3, 3))


def coriolis_times(M: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
    """C(nu) nu: (B, 3), D2 expanded."""
    u, v, r = nu.unbind(-1)
    a = M[1, 1] * v + M[1, 2] * r
    b = M[0, 0] * u
    return torch.stack([-a * r, b * r, a * u - b * v], -1)


def damping_matrix(coef: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
    """D(nu): (B, 3, 3) with d11, d22, d23, d32, d33 (eq. 52, D3); other entries 0."""
    u, v, r = nu.unbind(-1)
    au, av, ar = u.abs(), v.abs(), r.abs()
    d11 = coef[0, 0] + coef[0, 1] * au + coef[0, 2] * u * u
    d = [coef[i, 0] + coef[i, 1] * av + coef[i, 2] * ar for i in range(1, 5)]
    z = torch.zeros_like(u)
    return torch.stack([d11, z, z, z, d[0], d[1], z, d[2], d[3]], -1).reshape(nu.shape[:-1] + (3, 3))


def damping_times(coef: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
    """D(nu) nu: (B, 3)."""
    u, v, r = nu.unbind(-1)
    au, av, ar = u.abs(), v.abs(), r.abs()
    d11 = coef[0, 0] + coef[0, 1] * au + coef[0, 2] * u * u
    d22 = coef[1, 0] + coef[1, 1] * av + coef[1, 2] * ar
    d23 = coef[2, 0] + coef[2, 1] * av + coef[2, 2] * ar
    d32 = coef[3, 0] + coef[3, 1] * av + coef[3, 2] * ar
    d33 = coef[4, 0] + coef[4, 1] * av + coef[4, 2] * ar
    return torch.stack([d11 * u, d22 * v + d23 * r, d32 * v + d33 * r], -1)


def derivative_reference(params: ShipParams, frame: str, eta, nu, U, gamma):
    """(eta_dot, nu_dot) written as eq. 1 reads, with explicit matrices (for tests)."""
    psi = eta[..., 2]
    R = rotation(psi)
    tau = (R.transpose(-1, -2) @ U[..., None])[..., 0] + build_frame(frame).env_force(params.M, psi, gamma)
    Cn = (coriolis(params.M, nu) @ nu[..., None])[..., 0]
    Dn = (damping_matrix(params.damping, nu) @ nu[..., None])[..., 0]
    nu_dot = torch.linalg.solve(params.M, (tau - Cn - Dn)[..., None])[..., 0]
    return (R @ nu[..., None])[..., 0], nu_dot


class _Fast:
    """Python-float copies of the parameters, so the hot path multiplies by scalars."""

    def __init__(self, params: ShipParams, frame):
        M, D = params.M.double().cpu(), params.damping.double().cpu()
        self.m11, self.m22, self.m23 = float(M[0, 0]), float(M[1, 1]), float(M[1, 2])
        self.d11 = [float(x) for x in D[0]]
        # rows [d22, d23, d32, d33] = c0 + [|v|, |r|] @ C
        self.c0 = params.damping[1:, 0].clone()
        self.C = params.damping[1:, 1:].T.contiguous()          # (2, 4)
        self.Minv_T = params.Minv.T.contiguous()
        self.M_T = params.M.T.contiguous()
        self.M, self.D = params.M, params.damping
        self.frame = build_frame(frame)


def _derivative_fast(f: _Fast, eta, nu, U, gamma):
    """(eta_dot, nu_dot): eq. 1 with D2, D3, D5 expanded for few tensor ops (hot path)."""
    psi = eta[:, 2:3]
    c, s = torch.cos(psi), torch.sin(psi)
    u, v, r = nu[:, 0:1], nu[:, 1:2], nu[:, 2:3]
    tau = f.frame.tau(c, s, U, gamma, f.M_T)  # D4, D5: tau = R^T U + tau_env
    # C(nu) nu (D2) and D(nu) nu (D3)
    a = f.m22 * v + f.m23 * r
    b = f.m11 * u
    au = u.abs()
    d11u = (f.d11[0] + f.d11[1] * au + f.d11[2] * u * u) * u
    # (B, 4): d22, d23, d32, d33.  Not addmm: on CPU its kernel for B <= 2 rounds differently
    # from B >= 3, which would break 'ship i of a batch of B equals ship i of B + 1'.
    dv = f.c0 + nu[:, 1:].abs() @ f.C
    vr = nu[:, 1:]
    lat = torch.cat(((dv[:, 0:2] * vr).sum(-1, keepdim=True), (dv[:, 2:4] * vr).sum(-1, keepdim=True)), -1)
    cd = torch.cat((d11u - a * r, b * r + lat[:, 0:1], a * u - b * v + lat[:, 1:2]), -1)
    nu_dot = (tau - cd) @ f.Minv_T
    eta_dot = torch.cat((c * u - s * v, s * u + c * v, r), -1)
    return eta_dot, nu_dot


def _derivative_world(f: _Fast, eta, nu, U, gamma, tau_b, Vc):
    """(eta_dot, nu_dot) with a held body force ``tau_b`` (B, 3) or None and a NED current ``Vc`` (B, 2) or None
    (module docstring); U, gamma as in :func:`_derivative_fast`."""
    psi = eta[:, 2:3]
    c, s = torch.cos(psi), torch.sin(psi)
    tau = f.frame.tau(c, s, U, gamma, f.M_T)
    if tau_b is not None:
        tau = tau + tau_b
    if Vc is None:
        nu_r, acc = nu, None
    else:
        uc = c * Vc[:, 0:1] + s * Vc[:, 1:2]               # nu_c = R(psi)^T V_c^n
        vc = c * Vc[:, 1:2] - s * Vc[:, 0:1]
        nu_r = nu - torch.cat((uc, vc, torch.zeros_like(uc)), -1)
        r = nu[:, 2:3]
        acc = torch.cat((r * vc, -r * uc, torch.zeros_like(uc)), -1)
    cd = coriolis_times(f.M, nu_r) + damping_times(f.D, nu_r)
    nu_dot = (tau - cd) @ f.Minv_T
    if acc is not None:
        nu_dot = nu_dot + acc
    u, v, r = nu[:, 0:1], nu[:, 1:2], nu[:, 2:3]
    eta_dot = torch.cat((c * u - s * v, s * u + c * v, r), -1)
    return eta_dot, nu_dot


def _rk4_world(f: _Fast, eta, nu, U, gamma, h: float, substeps: int, tau_b, Vc):
    """:func:`_rk4` with the held body force and NED current of :func:`_derivative_world`."""
    dt = h / substeps
    d = _derivative_world
    for _ in range(substeps):
        k1e, k1n = d(f, eta, nu, U, gamma, tau_b, Vc)
        k2e, k2n = d(f, eta + (0.5 * dt) * k1e, nu + (0.5 * dt) * k1n, U, gamma, tau_b, Vc)
        k3e, k3n = d(f, eta + (0.5 * dt) * k2e, nu + (0.5 * dt) * k2n, U, gamma, tau_b, Vc)
        k4e, k4n = d(f, eta + dt * k3e, nu + dt * k3n, U, gamma, tau_b, Vc)
        eta = eta + (dt / 6.0) * (k1e + 2.0 * (k2e + k3e) + k4e)
        nu = nu + (dt / 6.0) * (k1n + 2.0 * (k2n + k3n) + k4n)
    return eta, nu


def derivative(params: ShipParams, frame: str, eta: torch.Tensor, nu: torch.Tensor,
               U: torch.Tensor, gamma: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(eta_dot, nu_dot) for inertial-frame input U (D4) and held Gamma (D5); eta, nu: (B, 3)."""
    return _derivative_fast(_Fast(params, frame), eta, nu, U, gamma)


def rk4_step(params: ShipParams, frame: str, eta: torch.Tensor, nu: torch.Tensor,
             U: torch.Tensor, gamma: torch.Tensor, h: float, substeps: int = 1):
    """Advance one control step of length h with U and Gamma held (D6).

    Classical RK4, ``substeps`` steps of h / substeps; every stage maps frames
    with its own psi.  psi stays continuous.
    """
    return _rk4(_Fast(params, frame), eta, nu, U, gamma, h, substeps)


def _rk4(f: _Fast, eta, nu, U, gamma, h: float, substeps: int):
    dt = h / substeps
    for _ in range(substeps):
        k1e, k1n = _derivative_fast(f, eta, nu, U, gamma)
        k2e, k2n = _derivative_fast(f, eta + (0.5 * dt) * k1e, nu + (0.5 * dt) * k1n, U, gamma)
        k3e, k3n = _derivative_fast(f, eta + (0.5 * dt) * k2e, nu + (0.5 * dt) * k2n, U, gamma)
        k4e, k4n = _derivative_fast(f, eta + dt * k3e, nu + dt * k3n, U, gamma)
        eta = eta + (dt / 6.0) * (k1e + 2.0 * (k2e + k3e) + k4e)
        nu = nu + (dt / 6.0) * (k1n + 2.0 * (k2n + k3n) + k4n)
    return eta, nu


class CyberShip2:
    """Stateful shell over :func:`rk4_step` for the runner.  ``frame``: the D5 frame, a registered name, the
    ``[disturbance]`` section (its ``frame`` and ``frame_params``) or a built frame
    (:func:`acship.plant.frames.build_frame`); ``self.frame`` is its registered name."""

    def __init__(self, params: ShipParams, frame="paper-eq1", substeps: int = 1):
        frame = build_frame(frame)  # a ConfigError naming disturbance.frame and the registered frames
        if substeps < 1:
            raise ValueError(f"sim.substeps: must be >= 1, got {substeps}")
        self.params, self.frame, self.substeps = params, frame.kind, substeps
        self._fast = _Fast(params, frame)

    def step(self, eta, nu, U, gamma, h, tau_body=None, current=None):
        """One control step (D6): U (B, 3) inertial and gamma held; ``tau_body`` (B, 3) a held body-frame force
        and ``current`` (B, 2) a held NED current V_c^n, each None by default (the path of eq. 1 alone)."""
        if tau_body is None and current is None:
            return _rk4(self._fast, eta, nu, U, gamma, h, self.substeps)
        return _rk4_world(self._fast, eta, nu, U, gamma, h, self.substeps, tau_body, current)


@register_check("plant")
def _check_plant(cfg) -> None:
    """M symmetric, m12 = m13 = 0, positive definite (D1, D2): checked at load, not at run time."""
    pc = cfg.plant
    try:
        ShipParams.build(pc.inertia, pc.damping, pc.inertia_matrix or None, pc.inertia_scale,
                         pc.damping_coefficients)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
