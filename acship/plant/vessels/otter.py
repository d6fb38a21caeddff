"""Maritime Robotics' Otter USV (L = 2 m): 6 DOF, two fixed propellers, underactuated (surge and yaw only).

The equations are those of the Python Vehicle Simulator's ``vehicles/otter.py`` (Fossen, PVS commit
c717e073d7a839dcb5956cf20c595132f1fa249a), written for B ships at once (Fossen 2021, Ch. 3, 4, 6, 10):

    M nu_dot_r + C(nu_r) nu_r + D nu_r + d_N(r_r) + G eta = tau + tau_crossflow(nu_r) + g_0(eta),
    nu_dot = nu_c_dot + nu_dot_r,   nu_r = nu - nu_c,   nu_c_dot = (r v_c, -r u_c, 0, 0, 0, 0),

with M = H(r_g)^T M_RB,CG H(r_g) + M_A (hull plus payload), C = C_RB(nu_r) + C_A(nu_r) (both in the
relative velocity), D linear (surge from the bollard pull at the maximum speed, sway and yaw from time
constants, heave, roll and pitch from relative damping factors), d_N = -10 D_66 |r_r| r_r a quadratic yaw
damping, G the pontoons' restoring matrix moved from the centre of flotation to the CO, tau_crossflow
Hoerner's 2-D drag integrated over 21 strips, and g_0 the payload's weight expressed in BODY.

Heave, roll and pitch couple into surge, sway and yaw through M (r_g has a vertical offset) and the payload
moment, so the model is kept in 6 DOF; ``horizontal`` gives the (x, y, psi; u, v, r) view.  The parameters and
how they differ from MSS's ``otter.m`` are listed in docs/VESSELS.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .base import Actuation, ActuatorModel, Vessel, param, register_vessel
from .kinematics import current_acceleration, euler_kinematics, hmtrx, smtrx

#: Hoerner's 2-D cross-flow drag coefficient C_D against B/(2T) (Hoerner 1965, digitised as in MSS's Hoerner.m
#: and PVS's gnc.Hoerner); linear interpolation between the points.
HOERNER_B_2T = (0.0109, 0.1766, 0.3530, 0.4519, 0.4728, 0.4929, 0.4933, 0.5585, 0.6464, 0.8336,
                0.9880, 1.3081, 1.6392, 1.8600, 2.3129, 2.6000, 3.0088, 3.4508, 3.7379, 4.0031)
HOERNER_CD = (1.9661, 1.9657, 1.8976, 1.7872, 1.5837, 1.2786, 1.2108, 1.0836, 0.9986, 0.8796,
              0.8284, 0.7599, 0.6914, 0.6571, 0.6307, 0.5962, 0.5868, 0.5859, 0.5599, 0.5593)
KNOT = 0.5144  # m/s, as PVS writes it


@register_vessel("otter")
class Otter(Vessel):
    """The Otter USV; eta, nu, tau: (B, 6).  Its propellers are :attr:`actuators`."""

    dof = 6
    actuation = Actuation(("surge", "yaw"),
                          ("left propeller (thrust in surge, moment in yaw)",
                           "right propeller (thrust in surge, moment in yaw)"),
                          ("n1: left shaft speed (rad/s)", "n2: right shaft speed (rad/s)"))
    integrator = "euler-pvs"

    @dataclass(frozen=True)
    class Params:
        """The Otter's parameters (defaults: PVS ``otter.py``)."""

        mass: float = param(55.0, "hull mass m (kg)", lo=0.0, lo_open=True)
        payload_mass: float = param(25.0, "payload mass m_p (kg); MSS allows 0 to 45", lo=0.0)
        payload_position: tuple = param((0.05, 0.0, -0.35), "payload location r_p from the CO (m)")
        cg_hull: tuple = param((0.2, 0.0, -0.2), "hull CG r_g from the CO, before the payload correction (m)")
        length: float = param(2.0, "length L (m)", lo=0.0, lo_open=True)
        beam: float = param(1.08, "beam B (m)", lo=0.0, lo_open=True)
        gyration: tuple = param((0.4, 0.25, 0.25), "radii of gyration R44/B, R55/L, R66/L (-)", lo=0.0)
        added_mass: tuple = param((0.1, 1.5, 1.0, 0.2, 0.8, 1.7),
                                  "-Xudot/m, -Yvdot/m, -Zwdot/m, -Kpdot/Ig11, -Mqdot/Ig22, -Nrdot/Ig33 (-)", lo=0.0)
        T_sway: float = param(1.0, "sway time constant, Yv = -M22 / T_sway (s)", lo=0.0, lo_open=True)
        T_yaw: float = param(1.0, "yaw time constant, Nr = -M66 / T_yaw (s)", lo=0.0, lo_open=True)
        max_speed_knots: float = param(6.0, "maximum forward speed (knots): Xu = -bollard_forward g / U_max",
                                       lo=0.0, lo_open=True)
        damping_ratios: tuple = param((0.3, 0.2, 0.4), "relative damping in heave, roll, pitch (-)", lo=0.0)
        yaw_quadratic: float = param(10.0, "quadratic yaw damping factor: N = -D66 (1 + k |r|) r (-)", lo=0.0)
        pontoon_beam: float = param(0.25, "beam of one pontoon (m)", lo=0.0, lo_open=True)
        pontoon_offset: float = param(0.395, "centreline to a pontoon's waterline centroid, also the propeller "
                                             "lever arm (m)", lo=0.0, lo_open=True)
        Cw_pontoon: float = param(0.75, "waterline area coefficient of one pontoon (-)", lo=0.0, lo_open=True)
        Cb_pontoon: float = param(0.4, "block coefficient of one pontoon (-)", lo=0.0, lo_open=True)
        lcf: float = param(-0.2, "longitudinal centre of flotation from the CO (m)")
        rho: float = param(1025.0, "water density in the mass and restoring terms (kg/m^3)", lo=0.0, lo_open=True)
        rho_crossflow: float = param(1026.0, "water density in the cross-flow drag (kg/m^3; PVS's crossFlowDrag)",
                                     lo=0.0, lo_open=True)
        g: float = param(9.81, "acceleration of gravity (m/s^2)", lo=0.0, lo_open=True)
        k_pos: float = param(0.02216 / 2, "thrust coefficient of one propeller, n > 0: T = k n|n| (N s^2)",
                             lo=0.0, lo_open=True)
        k_neg: float = param(0.01289 / 2, "thrust coefficient of one propeller, n <= 0 (N s^2)",
                             lo=0.0, lo_open=True)
        bollard_forward: float = param(24.4, "forward bollard pull of both propellers (kgf): n_max", lo=0.0,
                                       lo_open=True)
        bollard_reverse: float = param(13.6, "reverse bollard pull of both propellers (kgf): n_min", lo=0.0,
                                       lo_open=True)
        T_n: float = param(0.1, "propeller shaft-speed time constant (s)", lo=0.0, lo_open=True)

    def __init__(self, params=None, dtype: torch.dtype = torch.float64, device="cpu"):
        super().__init__(params, dtype, device)
        p = self.params
        t = lambda x: torch.as_tensor(np.asarray(x, float), dtype=torch.float64)  # noqa: E731
        m, mp, L, g, rho = p.mass, p.payload_mass, p.length, p.g, p.rho
        self.m_total = m + mp
        rp = t(p.payload_position)
        rg = (m * t(p.cg_hull) + mp * rp) / (m + mp)                 # CG with the payload
        S_rg, S_rp = smtrx(rg), smtrx(rp)
        H_rg = hmtrx(rg)
        R44, R55, R66 = p.gyration[0] * p.beam, p.gyration[1] * L, p.gyration[2] * L
        nabla = (m + mp) / rho
        self.draft = nabla / (2 * p.Cb_pontoon * p.pontoon_beam * L)
        Ig = m * torch.diag(t([R44 ** 2, R55 ** 2, R66 ** 2])) - m * S_rg @ S_rg - mp * S_rp @ S_rp
        MRB_CG = torch.zeros(6, 6, dtype=torch.float64)
        MRB_CG[0:3, 0:3] = (m + mp) * torch.eye(3, dtype=torch.float64)
        MRB_CG[3:6, 3:6] = Ig
        MRB = H_rg.T @ MRB_CG @ H_rg
        a = p.added_mass
        MA = torch.diag(t([a[0] * m, a[1] * m, a[2] * m, a[3] * Ig[0, 0], a[4] * Ig[1, 1], a[5] * Ig[2, 2]]))
        M = MRB + MA
        # restoring (Fossen 2021, Ch. 4): two pontoons, moved from the CF to the CO
        Cw, Bp, yp = p.Cw_pontoon, p.pontoon_beam, p.pontoon_offset
        Aw = Cw * L * Bp
        I_T = 2 * (1 / 12) * L * Bp ** 3 * (6 * Cw ** 3 / ((1 + Cw) * (1 + 2 * Cw))) + 2 * Aw * yp ** 2
        I_L = 0.8 * 2 * (1 / 12) * Bp * L ** 3
        KB = (1 / 3) * (5 * self.draft / 2 - 0.5 * nabla / (L * Bp))
        KG = self.draft - float(rg[2])
        GM_T, GM_L = KB + I_T / nabla - KG, KB + I_L / nabla - KG
        G33, G44, G55 = rho * g * (2 * Aw), rho * g * nabla * GM_T, rho * g * nabla * GM_L
        H_cf = hmtrx(t([p.lcf, 0.0, 0.0]))
        G = H_cf.T @ torch.diag(t([0, 0, G33, G44, G55, 0])) @ H_cf
        w3, w4, w5 = math.sqrt(G33 / M[2, 2]), math.sqrt(G44 / M[3, 3]), math.sqrt(G55 / M[4, 4])
        z = p.damping_ratios
        Xu = -p.bollard_forward * g / (p.max_speed_knots * KNOT)
        D = -torch.diag(torch.stack([torch.as_tensor(Xu, dtype=torch.float64), -M[1, 1] / p.T_sway,
                                     -2 * z[0] * w3 * M[2, 2], -2 * z[1] * w4 * M[3, 3],
                                     -2 * z[2] * w5 * M[4, 4], -M[5, 5] / p.T_yaw]))
        # cross-flow strips (PVS's crossFlowDrag: 21 stations x = -L/2 + i L/20, each of width L/20)
        dx, xs, x = L / 20, [], -L / 2
        for _ in range(21):
            xs.append(x)
            x += dx
        cd = float(np.interp(Bp / (2 * self.draft), HOERNER_B_2T, HOERNER_CD))
        self.cf_gain = 0.5 * p.rho_crossflow * self.draft * cd * dx
        kw = dict(dtype=dtype, device=self.device)
        self._M, self.Minv = M.to(**kw), torch.linalg.inv(M).to(**kw)
        self.MA, self.G, self.D = MA.to(**kw), G.to(**kw), D.to(**kw)
        self.Ig = Ig.to(**kw)
        self.rg, self.rp, self.d_diag = rg.to(**kw), rp.to(**kw), torch.diagonal(D).to(**kw)
        self.strips = torch.tensor(xs, **kw)
        self.payload_weight = mp * g
        self._act = OtterPropellers(p, dtype, self.device)

    @property
    def mass_matrix(self) -> torch.Tensor:
        """M: (6, 6) = H(r_g)^T M_RB,CG H(r_g) + M_A."""
        return self._M

    @property
    def actuators(self) -> "OtterPropellers":
        """The two propellers."""
        return self._act

    def kinematics(self, eta: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
        """eta_dot = J(eta) nu: (B, 6)."""
        return euler_kinematics(eta, nu)

    def derivative(self, eta, nu, tau, nu_c=None):
        """(eta_dot, nu_dot): (B, 6) each; ``tau``: (B, 6) or (B, 3) as (X, Y, N); ``nu_c``: (B, 3) or None."""
        return euler_kinematics(eta, nu), self.accelerations(eta, nu, tau, nu_c)

    def accelerations(self, eta, nu, tau, nu_c=None):
        """nu_dot: (B, 6), the kinetics alone (what the integrator needs before the kinematics)."""
        if tau.shape[-1] == 3:
            tau = self.embed_force(tau)
        if nu_c is None:
            nu_r, nu_c_dot = nu, 0.0
        else:
            z = torch.zeros_like(nu[:, 2:6])                    # the current has no w, p, q, r component
            nu_r = nu - torch.cat((nu_c[:, 0:2], z), -1)
            nu_c_dot = torch.cat((current_acceleration(nu_c, nu[:, 5])[:, 0:2], z), -1)
        v1, w = nu_r[:, 0:3], nu[:, 3:6]                        # w_r = w: the current does not rotate
        cross = torch.linalg.cross
        # C_RB(nu) nu_r = H^T C_RB,CG H nu_r with C_RB,CG = diag(m S(w), -S(I_g w)) (Fossen 2021, Ch. 3):
        # H nu_r = (v1 + w x r_g, w), H^T (a, b) = (a, r_g x a + b)
        a = self.m_total * cross(w, v1 + cross(w, self.rg.expand_as(w)))
        b = -cross(w @ self.Ig.T, w)
        # C_A(nu_r) nu_r = (nu2 x A1, nu1 x A1 + nu2 x A2), A = M_A nu_r (Kirchhoff, Fossen 2021, Ch. 6)
        A = nu_r @ self.MA.T
        A1, A2 = A[:, 0:3], A[:, 3:6]
        Cnu = torch.cat((a + cross(w, A1), cross(self.rg.expand_as(a), a) + b + cross(v1, A1) + cross(w, A2)), -1)
        # payload weight in BODY, R(Theta)^T (0, 0, m_p g), and its moment r_p x f about the CO
        phi, theta = eta[:, 3], eta[:, 4]
        cth = torch.cos(theta)
        f_p = self.payload_weight * torch.stack((-torch.sin(theta), cth * torch.sin(phi), cth * torch.cos(phi)), -1)
        g0 = torch.cat((f_p, cross(self.rp.expand_as(f_p), f_p)), -1)
        # linear damping plus quadratic yaw damping
        rr = nu_r[:, 5]
        damp = -nu_r * self.d_diag
        n_yaw = damp[:, 5] - self.params.yaw_quadratic * self.d_diag[5] * rr.abs() * rr
        # cross-flow drag (Fossen 2021, Ch. 6, strip theory with Hoerner's C_D)
        vx = nu_r[:, 1:2] + self.strips * rr[:, None]          # (B, 21)
        ucf = vx.abs() * vx
        Yh = -self.cf_gain * ucf.sum(-1)
        Nh = -self.cf_gain * (self.strips * ucf).sum(-1)
        damp = torch.cat((damp[:, 0:1], damp[:, 1:2] + Yh[:, None], damp[:, 2:5], (n_yaw + Nh)[:, None]), -1)
        total = tau + damp - Cnu - eta @ self.G.T + g0
        return nu_c_dot + total @ self.Minv.T


class OtterPropellers(ActuatorModel):
    """The Otter's two fixed propellers at y = -+ pontoon_offset (PVS ``otter.py``): u = (n1, n2), rad/s.

    T_i = k_pos n_i |n_i| for n_i > 0, k_neg n_i |n_i| otherwise, n_i in [n_min, n_max] with
    n_max = sqrt(bollard_forward g / 2 / k_pos), n_min = -sqrt(bollard_reverse g / 2 / k_neg);
    tau = (T1 + T2, 0, 0, 0, 0, -l1 T1 - l2 T2) with l1 = -offset, l2 = +offset."""

    names = ("n1", "n2")

    def __init__(self, p, dtype=torch.float64, device="cpu"):
        self.k_pos, self.k_neg, self.T_n = p.k_pos, p.k_neg, p.T_n
        self.l1, self.l2 = -p.pontoon_offset, p.pontoon_offset
        self.n_max = math.sqrt((0.5 * p.bollard_forward * p.g) / p.k_pos)
        self.n_min = -math.sqrt((0.5 * p.bollard_reverse * p.g) / p.k_neg)
        Bmat = p.k_pos * np.array([[1, 1], [-self.l1, -self.l2]])
        self.Binv = torch.as_tensor(np.linalg.inv(Bmat), dtype=dtype, device=device)

    def saturate(self, u):
        """(B, 2) clipped to [n_min, n_max]."""
        return u.clamp(self.n_min, self.n_max)

    def thrust(self, u):
        """(T1, T2): (B, 2) in N, of the saturated shaft speeds."""
        n = self.saturate(u)
        return torch.where(n > 0, self.k_pos * n, self.k_neg * n) * n.abs()

    def force(self, u):
        """(B, 6): surge force and yaw moment of the two propellers."""
        T = self.thrust(u)
        z = torch.zeros_like(T[:, 0])
        return torch.stack((T[:, 0] + T[:, 1], z, z, z, z, -self.l1 * T[:, 0] - self.l2 * T[:, 1]), -1)

    def rate(self, u, u_cmd):
        """n_dot = (n_cmd - sat(n)) / T_n: (B, 2)."""
        return (u_cmd - self.saturate(u)) / self.T_n

    def allocate(self, tau3):
        """(n1, n2): (B, 2) for (X, ., N): (B, 3) by PVS's ``controlAllocation``: B^-1 (X, N) with B from k_pos,
        then n = sign(a) sqrt|a| (the sway demand cannot be met and is ignored; not saturated here)."""
        a = torch.stack((tau3[:, 0], tau3[:, 2]), -1) @ self.Binv.T
        return torch.sign(a) * a.abs().sqrt()
