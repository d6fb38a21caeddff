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

Coefficient sets (``coefficients``):

- ``"fossen"`` (the default): the approximations above, with c_x, c_y, c_n;
- ``"blendermann"``: Blendermann (1994), *Parameter identification of wind loads on ships*, J. Wind Eng. Ind.
  Aerodyn. 51, 339-351, in the form of Fossen 2021 Sec. 10.1.2 (the vessel-type table is
  his Table 10.2, as MSS ``LIBRARY/environment/blendermann94.m`` tabulates it): with
  C_Dl = C_Dl,AF(gamma) A_Fw / A_Lw, C_Dl,AF the bow value for |gamma| <= pi/2 and the stern value beyond,

      den = 1 - (delta / 2) (1 - C_Dl / C_Dt) sin^2(2 gamma),
      C_X = -C_Dl,AF cos(gamma) / den,     C_Y = C_Dt sin(gamma) / den,
      C_K = kappa (s_H / H_m) C_Y,  H_m = A_Lw / L_oa,     C_N = (s_L / L_oa - 0.18 (|gamma| - pi/2)) C_Y,

  s_H the height of the centroid of A_Lw above the waterline and s_L its distance forward of the main section.
  The yaw lever arm takes |gamma|: Blendermann's formula is written for 0 <= gamma <= pi, and a ship symmetric
  port-starboard has C_N(-gamma) = -C_N(gamma) (MSS applies the formula as written, so at negative angles its
  C_N differs; its C_X, C_Y, C_K are even, odd, odd as here).  The roll coefficient C_K is returned by
  :func:`blendermann_coefficients`; the sea force is planar (X, Y, N).

- ``"isherwood"``: Isherwood (1972), *Wind resistance of merchant ships*, Trans. RINA 115, 327-338 (Fossen 2021
  Sec. 10.1.2), his regression coefficients at 10 deg steps of |gamma| interpolated linearly (as MSS
  ``isherwood72.m``):

      C_X = -(A_0 + A_1 2 A_Lw / L_oa^2 + A_2 2 A_Fw / B^2 + A_3 L_oa / B + A_4 S / L_oa + A_5 C / L_oa + A_6 M),
      C_Y = (B_0 + B_1 2 A_Lw / L_oa^2 + B_2 2 A_Fw / B^2 + B_3 L_oa / B + B_4 S / L_oa + B_5 C / L_oa
             + B_6 A_SS / A_Lw) sign(gamma),
      C_N = (C_0 + C_1 2 A_Lw / L_oa^2 + C_2 2 A_Fw / B^2 + C_3 L_oa / B + C_4 S / L_oa + C_5 C / L_oa) sign(gamma),

  B the beam, A_SS the superstructure's lateral area, S the perimeter of the lateral projection (waterline and
  slender bodies excluded), C the distance of the centroid of A_Lw from the bow, M the number of mast groups.
  The regression is fitted to merchant ships' wind-tunnel data.

Per-vessel geometry (:data:`VESSEL_WIND`): A_Fw, A_Lw, L_oa, s_H, s_L, the Blendermann vessel type and
Isherwood's B, A_SS, S, C, M that a ``wind`` model on vessel ``vessel.kind`` takes where ``sea.params`` leaves
them out, each with its source.
CyberShip II above the waterline as a box of L_oa 1.255 m, beam 0.29 m and a 0.10 m freeboard-plus-
superstructure height (an estimate: the public sources give no projected areas), A_Fw = 0.29 * 0.10 =
0.029 m^2 and A_Lw = 1.255 * 0.10 = 0.1255 m^2; the supply vessel and the Otter in docs/SEA.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from ...config.fields import opt
from ...errors import ConfigError
from ...seeding import per_ship_uniform
from .base import SEA_MODELS, FroudeScale, SeaModel


def harris(f: torch.Tensor, V10: float, L: float = 1800.0, kappa: float = 0.0026) -> torch.Tensor:
    """Harris gust spectrum S(f) (m^2/s^2 per Hz) at f >= 0 (Hz)."""
    return 4.0 * kappa * L * V10 / (2.0 + (L * f / V10) ** 2) ** (5.0 / 6.0)


def wind_coefficients(gamma_rw: torch.Tensor, cx: float, cy: float, cn: float):
    """(C_X, C_Y, C_N) of Fossen 2021 Sec. 10.1.2."""
    return -cx * torch.cos(gamma_rw), cy * torch.sin(gamma_rw), cn * torch.sin(2.0 * gamma_rw)


#: Blendermann's (1994) coefficients per vessel type, (C_Dt, C_Dl,AF(0), C_Dl,AF(pi), delta, kappa):
#: Fossen 2021 Table 10.2, in the order and with the values of MSS blendermann94.m (the drilling vessel's
#: ranges 0.70-1.00 and 0.75-1.10 taken at their middles, as MSS does)
BLENDERMANN = {
    "car_carrier": (0.95, 0.55, 0.60, 0.80, 1.2),
    "cargo_vessel_loaded": (0.85, 0.65, 0.55, 0.40, 1.7),
    "cargo_vessel_container_on_deck": (0.85, 0.55, 0.50, 0.40, 1.4),
    "container_ship_loaded": (0.90, 0.55, 0.55, 0.40, 1.4),
    "destroyer": (0.85, 0.60, 0.65, 0.65, 1.1),
    "diving_support_vessel": (0.90, 0.60, 0.80, 0.55, 1.7),
    "drilling_vessel": (1.00, 0.5 * (0.70 + 1.00), 0.5 * (0.75 + 1.10), 0.10, 1.7),
    "ferry": (0.90, 0.45, 0.50, 0.80, 1.1),
    "fishing_vessel": (0.95, 0.70, 0.70, 0.40, 1.1),
    "lng_tanker": (0.70, 0.60, 0.65, 0.50, 1.1),
    "offshore_supply_vessel": (0.90, 0.55, 0.80, 0.55, 1.2),
    "passenger_liner": (0.90, 0.40, 0.40, 0.80, 1.2),
    "research_vessel": (0.85, 0.55, 0.65, 0.60, 1.4),
    "speed_boat": (0.90, 0.55, 0.60, 0.60, 1.1),
    "tanker_loaded": (0.70, 0.90, 0.55, 0.40, 3.1),
    "tanker_in_ballast": (0.70, 0.75, 0.55, 0.40, 2.2),
    "tender": (0.85, 0.55, 0.55, 0.65, 1.1),
}


def blendermann_coefficients(gamma_rw: torch.Tensor, vessel_type: str, A_Fw: float, A_Lw: float, s_H: float,
                             s_L: float, L_oa: float):
    """(C_X, C_Y, C_K, C_N) of Blendermann (1994) (module docstring) at gamma_rw: (B,) in [-pi, pi]."""
    CDt, bow, stern, delta, kappa = BLENDERMANN[vessel_type]
    a = gamma_rw.abs()
    CDlAF = torch.where(a <= 0.5 * math.pi, torch.full_like(a, bow), torch.full_like(a, stern))
    CDl = CDlAF * A_Fw / A_Lw
    den = 1.0 - 0.5 * delta * (1.0 - CDl / CDt) * torch.sin(2.0 * gamma_rw) ** 2
    CX = -CDlAF * torch.cos(gamma_rw) / den
    CY = CDt * torch.sin(gamma_rw) / den
    CK = kappa * (s_H / (A_Lw / L_oa)) * CY
    CN = (s_L / L_oa - 0.18 * (a - 0.5 * math.pi)) * CY
    return CX, CY, CK, CN


#: Isherwood's (1972) regression coefficients at gamma = 0, 10, ..., 180 deg (R. M. Isherwood, *Wind resistance
#: of merchant ships*, Trans. RINA 115, 327-338; the values of MSS isherwood72.m): A_0..A_6 of C_X, B_0..B_6 of C_Y,
#: C_0..C_5 of C_N (module docstring)
ISHERWOOD_X = (
    (2.152, -5.0, 0.243, -0.164, 0.0, 0.0, 0.0), (1.714, -3.33, 0.145, -0.121, 0.0, 0.0, 0.0),
    (1.818, -3.97, 0.211, -0.143, 0.0, 0.0, 0.033), (1.965, -4.81, 0.243, -0.154, 0.0, 0.0, 0.041),
    (2.333, -5.99, 0.247, -0.19, 0.0, 0.0, 0.042), (1.726, -6.54, 0.189, -0.173, 0.348, 0.0, 0.048),
    (0.913, -4.68, 0.0, -0.104, 0.482, 0.0, 0.052), (0.457, -2.88, 0.0, -0.068, 0.346, 0.0, 0.043),
    (0.341, -0.91, 0.0, -0.031, 0.0, 0.0, 0.032), (0.355, 0.0, 0.0, 0.0, -0.247, 0.0, 0.018),
    (0.601, 0.0, 0.0, 0.0, -0.372, 0.0, -0.02), (0.651, 1.29, 0.0, 0.0, -0.582, 0.0, -0.031),
    (0.564, 2.54, 0.0, 0.0, -0.748, 0.0, -0.024), (-0.142, 3.58, 0.0, 0.047, -0.7, 0.0, -0.028),
    (-0.677, 3.64, 0.0, 0.069, -0.529, 0.0, -0.032), (-0.723, 3.14, 0.0, 0.064, -0.475, 0.0, -0.032),
    (-2.148, 2.56, 0.0, 0.081, 0.0, 1.27, -0.027), (-2.707, 3.97, -0.175, 0.126, 0.0, 1.81, 0.0),
    (-2.529, 3.76, -0.174, 0.128, 0.0, 1.55, 0.0))
ISHERWOOD_Y = (
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (0.096, 0.22, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.176, 0.71, 0.0, 0.0, 0.0, 0.0, 0.0), (0.225, 1.38, 0.0, 0.023, 0.0, -0.29, 0.0),
    (0.329, 1.82, 0.0, 0.043, 0.0, -0.59, 0.0), (1.164, 1.26, 0.121, 0.0, -0.242, -0.95, 0.0),
    (1.163, 0.96, 0.101, 0.0, -0.177, -0.88, 0.0), (0.916, 0.53, 0.069, 0.0, 0.0, -0.65, 0.0),
    (0.844, 0.55, 0.082, 0.0, 0.0, -0.54, 0.0), (0.889, 0.0, 0.138, 0.0, 0.0, -0.66, 0.0),
    (0.799, 0.0, 0.155, 0.0, 0.0, -0.55, 0.0), (0.797, 0.0, 0.151, 0.0, 0.0, -0.55, 0.0),
    (0.996, 0.0, 0.184, 0.0, -0.212, -0.66, 0.34), (1.014, 0.0, 0.191, 0.0, -0.28, -0.69, 0.44),
    (0.784, 0.0, 0.166, 0.0, -0.209, -0.53, 0.38), (0.536, 0.0, 0.176, -0.029, -0.163, 0.0, 0.27),
    (0.251, 0.0, 0.106, -0.022, 0.0, 0.0, 0.0), (0.125, 0.0, 0.046, -0.012, 0.0, 0.0, 0.0),
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
ISHERWOOD_N = (
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (0.0596, 0.061, 0.0, 0.0, 0.0, -0.074), (0.1106, 0.204, 0.0, 0.0, 0.0, -0.17),
    (0.2258, 0.245, 0.0, 0.0, 0.0, -0.38), (0.2017, 0.457, 0.0, 0.0067, 0.0, -0.472),
    (0.1759, 0.573, 0.0, 0.0118, 0.0, -0.523), (0.1925, 0.48, 0.0, 0.0115, 0.0, -0.546),
    (0.2133, 0.315, 0.0, 0.0081, 0.0, -0.526), (0.1827, 0.254, 0.0, 0.0053, 0.0, -0.443),
    (0.2627, 0.0, 0.0, 0.0, 0.0, -0.508), (0.2102, 0.0, -0.0195, 0.0, 0.0335, -0.492),
    (0.1567, 0.0, -0.0258, 0.0, 0.0497, -0.457), (0.0801, 0.0, -0.0311, 0.0, 0.074, -0.396),
    (-0.0189, 0.0, -0.0488, 0.0101, 0.1128, -0.42), (0.0256, 0.0, -0.0422, 0.01, 0.0889, -0.463),
    (0.0552, 0.0, -0.0381, 0.0109, 0.0689, -0.476), (0.0881, 0.0, -0.0306, 0.0091, 0.0366, -0.415),
    (0.0851, 0.0, -0.0122, 0.0025, 0.0, -0.22), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def _interp10(table, deg: torch.Tensor) -> torch.Tensor:
    """The rows of ``table`` (19 rows at 0, 10, ..., 180 deg) linearly interpolated at deg: (B,) -> (B, columns)."""
    t = torch.tensor(table, dtype=deg.dtype, device=deg.device)
    i = torch.clamp(torch.floor(deg / 10.0), 0, 17).long()
    w = ((deg - 10.0 * i) / 10.0)[:, None]
    return t[i] + w * (t[i + 1] - t[i])


def isherwood_coefficients(gamma_rw: torch.Tensor, A_Fw: float, A_Lw: float, L_oa: float, beam: float, A_SS: float,
                           perimeter: float, centroid_bow: float, masts: float):
    """(C_X, C_Y, C_N) of Isherwood (1972) (module docstring) at gamma_rw: (B,) in [-pi, pi]; C_Y and C_N carry
    the sign of gamma_rw."""
    deg = torch.rad2deg(gamma_rw.abs())
    deg = torch.where(deg > 180.0, 360.0 - deg, deg)
    r = [1.0, 2.0 * A_Lw / L_oa ** 2, 2.0 * A_Fw / beam ** 2, L_oa / beam, perimeter / L_oa, centroid_bow / L_oa]
    a, b, c = (_interp10(tab, deg) for tab in (ISHERWOOD_X, ISHERWOOD_Y, ISHERWOOD_N))
    sgn = torch.sign(gamma_rw)
    CX = -sum(a[:, j] * x for j, x in enumerate(r + [masts]))
    CY = sum(b[:, j] * x for j, x in enumerate(r + [A_SS / A_Lw])) * sgn
    CN = sum(c[:, j] * x for j, x in enumerate(r)) * sgn
    return CX, CY, CN


def relative_wind(nu: torch.Tensor, psi: torch.Tensor, V_w: torch.Tensor, beta_w: torch.Tensor):
    """(V_rw^2, gamma_rw): (B,) each, for nu: (B, 3), psi, V_w, beta_w: (B,) (Fossen 2021 Sec. 10.1); gamma_rw
    is 0 where there is no relative wind (a finite gradient of atan2)."""
    u_rw = nu[:, 0] - V_w * torch.cos(beta_w - psi)
    v_rw = nu[:, 1] - V_w * torch.sin(beta_w - psi)
    V2 = u_rw * u_rw + v_rw * v_rw
    calm = V2 == 0
    gamma = -torch.atan2(torch.where(calm, torch.zeros_like(v_rw), v_rw),
                         torch.where(calm, torch.ones_like(u_rw), u_rw))
    return V2, gamma


def wind_force(nu: torch.Tensor, psi: torch.Tensor, V_w: torch.Tensor, beta_w: torch.Tensor, *, rho_a: float,
               A_Fw: float, A_Lw: float, L_oa: float, cx: float, cy: float, cn: float) -> torch.Tensor:
    """tau_wind: (B, 3) with Fossen's coefficients for nu: (B, 3), psi, V_w, beta_w: (B,) (module docstring)."""
    V2, gamma = relative_wind(nu, psi, V_w, beta_w)
    q = 0.5 * rho_a * V2
    CX, CY, CN = wind_coefficients(gamma, cx, cy, cn)
    return torch.stack([q * CX * A_Fw, q * CY * A_Lw, q * CN * A_Lw * L_oa], -1)


def blendermann_force(nu: torch.Tensor, psi: torch.Tensor, V_w: torch.Tensor, beta_w: torch.Tensor, *,
                      rho_a: float, vessel_type: str, A_Fw: float, A_Lw: float, L_oa: float, s_H: float,
                      s_L: float) -> torch.Tensor:
    """tau_wind: (B, 3) = q (C_X A_Fw, C_Y A_Lw, C_N A_Lw L_oa) with Blendermann's coefficients (module
    docstring); nu: (B, 3), psi, V_w, beta_w: (B,)."""
    V2, gamma = relative_wind(nu, psi, V_w, beta_w)
    q = 0.5 * rho_a * V2
    CX, CY, _, CN = blendermann_coefficients(gamma, vessel_type, A_Fw, A_Lw, s_H, s_L, L_oa)
    return torch.stack([q * CX * A_Fw, q * CY * A_Lw, q * CN * A_Lw * L_oa], -1)


def isherwood_force(nu: torch.Tensor, psi: torch.Tensor, V_w: torch.Tensor, beta_w: torch.Tensor, *,
                    rho_a: float, A_Fw: float, A_Lw: float, L_oa: float, beam: float, A_SS: float, perimeter: float,
                    centroid_bow: float, masts: float) -> torch.Tensor:
    """tau_wind: (B, 3) = q (C_X A_Fw, C_Y A_Lw, C_N A_Lw L_oa) with Isherwood's coefficients (module docstring);
    nu: (B, 3), psi, V_w, beta_w: (B,)."""
    V2, gamma = relative_wind(nu, psi, V_w, beta_w)
    q = 0.5 * rho_a * V2
    CX, CY, CN = isherwood_coefficients(gamma, A_Fw, A_Lw, L_oa, beam, A_SS, perimeter, centroid_bow, masts)
    return torch.stack([q * CX * A_Fw, q * CY * A_Lw, q * CN * A_Lw * L_oa], -1)


@dataclass(frozen=True)
class WindGeometry:
    """A vessel's above-water geometry for the wind loads, and where each number comes from."""

    A_Fw: float     #: frontal projected area (m^2)
    A_Lw: float     #: lateral projected area (m^2)
    L_oa: float     #: length overall (m)
    s_H: float      #: height of the centroid of A_Lw above the waterline (m)
    s_L: float      #: distance of the centroid of A_Lw forward of the main section (m)
    vessel_type: str  #: Blendermann's vessel type (a key of :data:`BLENDERMANN`)
    beam: float     #: beam B (m; Isherwood)
    A_SS: float     #: lateral projected area of the superstructure (m^2; Isherwood)
    perimeter: float  #: perimeter S of the lateral projection, waterline and slender bodies excluded (m; Isherwood)
    centroid_bow: float  #: distance C of the centroid of A_Lw from the bow (m; Isherwood)
    masts: float    #: number M of distinct groups of masts or king posts in the lateral projection (Isherwood)
    source: str     #: where the numbers come from


#: the wind geometry of each vessel the engine steps, used where ``sea.params`` leaves a value out (docs/SEA.md)
VESSEL_WIND = {
    "cybership2": WindGeometry(
        0.029, 0.1255, 1.255, 0.05, 0.0, "offshore_supply_vessel", 0.29, 0.0, 1.455, 0.6275, 0.0,
        "an estimate: a box above water of L_oa 1.255 m, beam 0.29 m and height 0.10 m (the public sources give "
        "no projected areas); CyberShip II is a 1:70 model of a supply ship (Skjetne et al. 2004)"),
    "supply": WindGeometry(
        212.0, 342.9, 76.2, 4.333, 15.875, "offshore_supply_vessel", 17.67, 190.5, 100.2, 22.225, 1.0,
        "an estimate: L_oa = L = 76.2 m (PVS supply.py), beam 17.7 m (MSS's ShipX supply vessel's B / L_pp = "
        "19.2 / 82.8 at 76.2 m), a 2.0 m freeboard along the length and a 10 m high superstructure over the "
        "forward quarter of the length, full beam wide, one mast group on it (docs/SEA.md)"),
    "otter": WindGeometry(
        0.324, 0.60, 2.0, 0.15, 0.0, "speed_boat", 1.08, 0.0, 2.6, 1.0, 0.0,
        "an estimate: a box above water of L 2.0 m and beam 1.08 m (PVS otter.py) and an effective height of "
        "0.30 m (pontoon freeboard, deck and equipment); Blendermann's table has no USV: its speed boat"),
}


def vessel_wind(vessel: str, key: str = "sea.params") -> WindGeometry:
    """The wind geometry :data:`VESSEL_WIND` declares for ``vessel`` (a one-line ConfigError naming ``key``
    where it declares none)."""
    try:
        return VESSEL_WIND[vessel]
    except KeyError:
        raise ConfigError(f"{key}: vessel.kind = {vessel!r} declares no wind geometry; give "
                          f"{', '.join(GEOMETRY_FIELDS)} (vessels with one: "
                          f"{', '.join(repr(v) for v in VESSEL_WIND)})") from None


def froude_scale(L_full: float, vessel: str) -> FroudeScale:
    """lam = L_full / L_oa of ``vessel`` (a ``vessel.kind``; its length overall in :data:`VESSEL_WIND`): the
    scaling of a full-scale sea of a ship of length L_full onto that vessel (docs/SEA.md)."""
    return FroudeScale.from_lengths(L_full, vessel_wind(vessel, "vessel.kind").L_oa)


GEOMETRY_FIELDS = ("A_Fw", "A_Lw", "L_oa", "s_H", "s_L", "vessel_type", "beam", "A_SS", "perimeter", "centroid_bow",
                   "masts")


@dataclass(frozen=True)
class WindParams:
    """Mean wind, gusts, the coefficient set, and the vessel's projected areas (unset: the vessel's own)."""

    speed: float = opt(0.0, "Mean wind speed V_10 (m/s).", lo=0.0)
    direction_deg: float = opt(0.0, "Direction beta_w the air moves towards (deg, NED, 0 = north).")
    gusts: bool = opt(True, "Add Harris-spectrum gusts (when speed > 0).")
    kappa: float = opt(0.0026, "Sea-surface drag coefficient of the Harris spectrum.", lo=0.0)
    length_scale: float = opt(1800.0, "Turbulence length L of the Harris spectrum (m).", lo=0.0, lo_open=True)
    f_max: float = opt(2.0, "Highest gust frequency realised (Hz).", lo=0.0, lo_open=True)
    n_frequencies: int = opt(200, "Sinusoids in the gust realisation.", lo=1)
    rho_a: float = opt(1.226, "Air density (kg/m^3, 15 C).", lo=0.0, lo_open=True)
    coefficients: str = opt("fossen", "Wind coefficient set: Fossen 2021 Sec. 10.1.2's approximations (cx, cy, cn), "
                            "Blendermann 1994 (vessel_type, s_H, s_L) or Isherwood 1972 (beam, A_SS, perimeter, "
                            "centroid_bow, masts).", choices=("fossen", "blendermann", "isherwood"))
    vessel_type: str | None = opt(None, "Blendermann vessel type (Fossen 2021 Table 10.2); unset: the vessel's "
                                  "(docs/SEA.md).", choices=tuple(BLENDERMANN))
    A_Fw: float | None = opt(None, "Frontal projected area above water (m^2); unset: the vessel's.", lo=0.0)
    A_Lw: float | None = opt(None, "Lateral projected area above water (m^2; > 0 for Blendermann); unset: the "
                             "vessel's.", lo=0.0)
    L_oa: float | None = opt(None, "Length overall (m); unset: the vessel's.", lo=0.0, lo_open=True)
    s_H: float | None = opt(None, "Height of the centroid of A_Lw above the waterline (m, Blendermann); unset: the "
                            "vessel's.", lo=0.0)
    s_L: float | None = opt(None, "Distance of the centroid of A_Lw forward of the main section (m, Blendermann); "
                            "unset: the vessel's.")
    beam: float | None = opt(None, "Beam B (m, Isherwood); unset: the vessel's.", lo=0.0, lo_open=True)
    A_SS: float | None = opt(None, "Lateral projected area of the superstructure (m^2, Isherwood); unset: the "
                             "vessel's.", lo=0.0)
    perimeter: float | None = opt(None, "Perimeter S of the lateral projection without the waterline and slender "
                                  "bodies (m, Isherwood); unset: the vessel's.", lo=0.0)
    centroid_bow: float | None = opt(None, "Distance C of the centroid of A_Lw from the bow (m, Isherwood); unset: "
                                     "the vessel's.", lo=0.0)
    masts: float | None = opt(None, "Number M of distinct mast or king-post groups in the lateral projection "
                              "(Isherwood); unset: the vessel's.", lo=0.0)
    cx: float = opt(0.70, "c_x of C_X = -c_x cos(gamma_rw) (Fossen: 0.50 to 0.90).", lo=0.0)
    cy: float = opt(0.825, "c_y of C_Y = c_y sin(gamma_rw) (Fossen: 0.70 to 0.95).", lo=0.0)
    cn: float = opt(0.125, "c_n of C_N = c_n sin(2 gamma_rw) (Fossen: 0.05 to 0.20).", lo=0.0)

    def for_vessel(self, vessel: str, key: str = "sea.params") -> "WindParams":
        """These parameters with each unset geometry field taken from ``vessel``'s :data:`VESSEL_WIND` entry."""
        unset = [f for f in GEOMETRY_FIELDS if getattr(self, f) is None]
        out = self
        if unset:
            g = vessel_wind(vessel, key)
            out = replace(self, **{f: getattr(g, f) for f in unset})
        if out.coefficients != "fossen" and out.A_Lw == 0:
            raise ConfigError(f"{key}.A_Lw: 0.0 is out of range for coefficients = {out.coefficients!r} (the "
                              "coefficients divide by it); allowed (0.0, inf]")
        return out


@SEA_MODELS.register("wind")
class Wind(SeaModel):
    """Mean wind plus gusts per ship, forces from the coefficients (module docstring); the geometry the
    parameters leave out is ``vessel``'s (:data:`VESSEL_WIND`)."""

    Params = WindParams
    record_fields = {"wind_speed": ()}

    def __init__(self, params=None, stream=None, vessel: str = "cybership2"):
        super().__init__(params, stream, vessel)
        self.params = self.params.for_vessel(vessel)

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
        beta = torch.full_like(V, self.beta)
        if p.coefficients == "blendermann":
            return blendermann_force(nu, eta[:, 2], V, beta, rho_a=p.rho_a, vessel_type=p.vessel_type,
                                     A_Fw=p.A_Fw, A_Lw=p.A_Lw, L_oa=p.L_oa, s_H=p.s_H, s_L=p.s_L)
        if p.coefficients == "isherwood":
            return isherwood_force(nu, eta[:, 2], V, beta, rho_a=p.rho_a, A_Fw=p.A_Fw, A_Lw=p.A_Lw, L_oa=p.L_oa,
                                   beam=p.beam, A_SS=p.A_SS, perimeter=p.perimeter, centroid_bow=p.centroid_bow,
                                   masts=p.masts)
        return wind_force(nu, eta[:, 2], V, beta, rho_a=p.rho_a, A_Fw=p.A_Fw,
                          A_Lw=p.A_Lw, L_oa=p.L_oa, cx=p.cx, cy=p.cy, cn=p.cn)

    def record(self, k):
        """The recorded fields at step k: (B,)."""
        return {"wind_speed": self.V[k]}
