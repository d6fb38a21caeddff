"""``wind``: a mean wind with Harris-spectrum gusts, as forces through wind coefficients.

Relative wind (Fossen 2021 Sec. 10.1): with wind speed V_w and direction beta_w (NED, the direction
the air moves towards; the same convention as the current),

    u_rw = u - V_w cos(beta_w - psi),   v_rw = v - V_w sin(beta_w - psi),
    V_rw = sqrt(u_rw^2 + v_rw^2),       gamma_rw = -atan2(v_rw, u_rw),

and the forces, q = rho_a V_rw^2 / 2,

    X_w = q C_X(gamma_rw) A_Fw,   Y_w = q C_Y(gamma_rw) A_Lw,   N_w = q C_N(gamma_rw) A_Lw L_oa,

with the coefficient approximations of Fossen 2021 Sec. 10.1.2 (fitted there to Isherwood's 1972
merchant-ship data): C_X = -c_x cos(gamma_rw), C_Y = c_y sin(gamma_rw), C_N = c_n sin(2 gamma_rw),
c_x in [0.50, 0.90], c_y in [0.70, 0.95], c_n in [0.05, 0.20].

Gusts: V_w(t) = V_mean + v_g(t), v_g a sum of N sinusoids (Shinozuka and Jan 1972) realising the
Harris spectrum (Harris 1971; Fossen 2021 Sec. 10.1.1), in Hz,

    S(f) = 4 kappa L V_10 / (2 + (L f / V_10)^2)^(5/6)    (m^2/s^2 per Hz),

v_g(t) = sum_i sqrt(2 S(f_i) df) cos(2 pi f_i t + phi_i) on f_i = (i + 1/2) df over (0, f_max],
phases phi_i uniform per ship (stream ``sea-wind``); its variance is sum_i S(f_i) df.  kappa is the
sea-surface drag coefficient and L the turbulence length (1800 m at full scale; a model-scale run
takes L / lambda and V / sqrt(lambda), :class:`FroudeScale`).

Default areas: CyberShip II above the waterline as a box of L_oa 1.255 m, beam 0.29 m and a 0.10 m
freeboard-plus-superstructure height (an estimate: the public sources give no projected areas),
A_Fw = 0.29 * 0.10 = 0.029 m^2 and A_Lw = 1.255 * 0.10 = 0.1255 m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ...config.fields import opt
from ...seeding import per_ship_uniform
from .base import SEA_MODELS, SeaModel


def harris(f: torch.Tensor, V10: float, L: float = 1800.0, kappa: float = 0.0026) -> torch.Tensor:
    """Harris gust spectrum S(f) (m^2/s^2 per Hz) at f >= 0 (Hz)."""
    return 4.0 * kappa * L * V10 / (2.0 + (L * f / V10) ** 2) ** (5.0 / 6.0)


def wind_coefficients(gamma_rw: torch.Tensor, cx: float, cy: float, cn: float):
    """(C_X, C_Y, C_N) of Fossen 2021 Sec. 10.1.2."""
    return -cx * torch.cos(gamma_rw), cy * torch.sin(gamma_rw), cn * torch.sin(2.0 * gamma_rw)


def wind_force(nu: torch.Tensor, psi: torch.Tensor, V_w: torch.Tensor, beta_w: torch.Tensor, *, rho_a: float,
               A_Fw: float, A_Lw: float, L_oa: float, cx: float, cy: float, cn: float) -> torch.Tensor:
    """tau_wind: (B, 3) for nu: (B, 3), psi, V_w, beta_w: (B,) (module docstring)."""
    u_rw = nu[:, 0] - V_w * torch.cos(beta_w - psi)
    v_rw = nu[:, 1] - V_w * torch.sin(beta_w - psi)
    V2 = u_rw * u_rw + v_rw * v_rw
    q = 0.5 * rho_a * V2
    calm = V2 == 0                       # no relative wind: no force (and a finite gradient of atan2)
    gamma = -torch.atan2(torch.where(calm, torch.zeros_like(v_rw), v_rw),
                         torch.where(calm, torch.ones_like(u_rw), u_rw))
    CX, CY, CN = wind_coefficients(gamma, cx, cy, cn)
    return torch.stack([q * CX * A_Fw, q * CY * A_Lw, q * CN * A_Lw * L_oa], -1)


@dataclass(frozen=True)
class WindParams:
    """Mean wind, gusts, and the vessel's projected areas and coefficients."""

    speed: float = opt(0.0, "Mean wind speed V_10 (m/s).", lo=0.0)
    direction_deg: float = opt(0.0, "Direction beta_w the air moves towards (deg, NED, 0 = north).")
    gusts: bool = opt(True, "Add Harris-spectrum gusts (when speed > 0).")
    kappa: float = opt(0.0026, "Sea-surface drag coefficient of the Harris spectrum.", lo=0.0)
    length_scale: float = opt(1800.0, "Turbulence length L of the Harris spectrum (m).", lo=0.0, lo_open=True)
    f_max: float = opt(2.0, "Highest gust frequency realised (Hz).", lo=0.0, lo_open=True)
    n_frequencies: int = opt(200, "Sinusoids in the gust realisation.", lo=1)
    rho_a: float = opt(1.226, "Air density (kg/m^3, 15 C).", lo=0.0, lo_open=True)
    A_Fw: float = opt(0.029, "Frontal projected area above water (m^2).", lo=0.0)
    A_Lw: float = opt(0.1255, "Lateral projected area above water (m^2).", lo=0.0)
    L_oa: float = opt(1.255, "Length overall (m).", lo=0.0, lo_open=True)
    cx: float = opt(0.70, "c_x of C_X = -c_x cos(gamma_rw) (Fossen: 0.50 to 0.90).", lo=0.0)
    cy: float = opt(0.825, "c_y of C_Y = c_y sin(gamma_rw) (Fossen: 0.70 to 0.95).", lo=0.0)
    cn: float = opt(0.125, "c_n of C_N = c_n sin(2 gamma_rw) (Fossen: 0.05 to 0.20).", lo=0.0)


@SEA_MODELS.register("wind")
class Wind(SeaModel):
    """Mean wind plus gusts per ship, forces from the coefficients (module docstring)."""

    Params = WindParams
    record_fields = {"wind_speed": ()}

    def reset(self, batch, steps, h, seed, episode, dtype, device):
        """Draw the episode's wind speed (with gusts) over the steps."""
        p = self.params
        t = torch.arange(steps + 1, dtype=torch.float64) * h
        V = torch.full((steps + 1, batch), p.speed, dtype=torch.float64)
        if p.gusts and p.speed > 0:
            df = p.f_max / p.n_frequencies
            f = (torch.arange(p.n_frequencies, dtype=torch.float64) + 0.5) * df
            amp = torch.sqrt(2.0 * harris(f, p.speed, p.length_scale, p.kappa) * df)        # (N,)
            phi = 2.0 * math.pi * per_ship_uniform(seed, self.stream, batch, (p.n_frequencies,), torch.float64,
                                                   "cpu", episode)                        # (B, N)
            V = V + (amp * torch.cos(2.0 * math.pi * f * t[:, None, None] + phi)).sum(-1)  # (T+1, B)
            self.gust_variance = float((amp ** 2).sum() / 2.0)
        self.V = V.to(device, dtype)
        self.beta = math.radians(p.direction_deg)

    def force(self, k, eta, nu):
        """tau_wind: (B, 3) at step k for the ships' velocity nu and heading."""
        p = self.params
        V = self.V[k]
        return wind_force(nu, eta[:, 2], V, torch.full_like(V, self.beta), rho_a=p.rho_a, A_Fw=p.A_Fw,
                          A_Lw=p.A_Lw, L_oa=p.L_oa, cx=p.cx, cy=p.cy, cn=p.cn)

    def record(self, k):
        """The recorded fields at step k: (B,)."""
        return {"wind_speed": self.V[k]}
