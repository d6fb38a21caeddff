"""``waves``: Fossen's linear wave-frequency model and a slowly varying drift force.

Wave spectra (Fossen 2021 Sec. 10.2.1; one-sided, in rad/s, S in m^2 s / rad, integral Hs^2 / 16
for the modified Pierson-Moskowitz spectrum):

- modified Pierson-Moskowitz (Bretschneider form in the peak frequency w0 = 2 pi / Tp):
      S(w) = A w^-5 exp(-B w^-4),   A = (5/16) Hs^2 w0^4,   B = (5/4) w0^4;
- JONSWAP (ITTC 1984 form, T1 = 0.834 Tp, gamma = 3.3 by default):
      S(w) = 155 Hs^2 / (T1^4 w^5) exp(-944 / (T1^4 w^4)) gamma^Y,
      Y = exp(-((0.191 w T1 - 1) / (sqrt(2) sigma))^2),  sigma = 0.07 (w <= 5.24 / T1), 0.09 (w > 5.24 / T1).

Linear wave-frequency model (Fossen 2021 Sec. 10.2.3): per axis i, an independent second-order
filter of white noise w with unit one-sided spectral density (intensity pi, see below),

      y_i = h(s) w_i,    h(s) = K_w s / (s^2 + 2 lambda w0 s + w0^2),    K_w = 2 lambda w0 sigma_w,
      sigma_w = sqrt(S(w0)),

so that |h(j w0)|^2 = S(w0): the filter's spectrum has the wave spectrum's peak and peak frequency.
The damping lambda is the variance match (Fossen's fit uses least squares; this closed form makes
the filter's variance equal the spectrum's, var y = pi K_w^2 / (4 lambda w0) = m0):

      lambda = m0 / (pi w0 S(w0)),   m0 = int_0^inf S(w) dw,

which for the modified PM spectrum is the constant e^{5/4} / (5 pi) = 0.2222 (a given ``damping``
overrides it).  The filter (states x1, x2 = x1_dot; y = K_w x2; white-noise intensity q = pi, the
two-sided density whose one-sided spectrum is |h|^2) is stepped exactly: x_{k+1} = Phi x_k + L n_k,
Phi = exp(A h), L L^T = int_0^h exp(A s) B q B^T exp(A^T s) ds (Van Loan 1978), started in its
stationary distribution (var x1 = q / (4 lambda w0^3), var x2 = q / (4 lambda w0)).

The wave-frequency force is tau_wf,i = gain_i y_i (N per m of elevation: a vessel's first-order
load per unit wave amplitude, user-given); the drift force is a first-order Gauss-Markov process
per axis around its mean, d_dot = -d / T_d + w (Fossen 2021 Sec. 10.2.4), stepped exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ...config.fields import opt
from ...errors import ConfigError
from ...seeding import per_ship_normal
from .base import SEA_MODELS, SeaModel, ou_step_coefficients

#: the white-noise intensity that makes the filter's one-sided spectrum (rad/s) equal |h(j w)|^2
WHITE_INTENSITY = math.pi


def modified_pm(w: torch.Tensor, Hs: float, Tp: float) -> torch.Tensor:
    """S(w) of the modified Pierson-Moskowitz spectrum (m^2 s / rad) at w > 0 (rad/s)."""
    w0 = 2.0 * math.pi / Tp
    A, B = (5.0 / 16.0) * Hs ** 2 * w0 ** 4, 1.25 * w0 ** 4
    return A * w ** -5 * torch.exp(-B * w ** -4)


def jonswap(w: torch.Tensor, Hs: float, Tp: float, gamma: float = 3.3) -> torch.Tensor:
    """S(w) of the JONSWAP spectrum (ITTC 1984 form, T1 = 0.834 Tp) at w > 0 (rad/s)."""
    T1 = 0.834 * Tp
    sigma = torch.where(w <= 5.24 / T1, torch.full_like(w, 0.07), torch.full_like(w, 0.09))
    Y = torch.exp(-(((0.191 * w * T1 - 1.0) / (math.sqrt(2.0) * sigma)) ** 2))
    return 155.0 * Hs ** 2 / (T1 ** 4 * w ** 5) * torch.exp(-944.0 / (T1 ** 4 * w ** 4)) * gamma ** Y


def spectrum(kind: str, w: torch.Tensor, Hs: float, Tp: float, gamma: float = 3.3) -> torch.Tensor:
    """S(w) of ``kind`` ('pm' or 'jonswap')."""
    return modified_pm(w, Hs, Tp) if kind == "pm" else jonswap(w, Hs, Tp, gamma)


def spectral_moment0(kind: str, Hs: float, Tp: float, gamma: float = 3.3, n: int = 200001) -> float:
    """m0 = int_0^inf S dw: the trapezoid rule on [w0 / 50, 20 w0] (below, S < 1e-300) plus the tail above,
    where S = c w^-5 to 1e-5: int_{w_max}^inf c w^-5 dw = S(w_max) w_max / 4."""
    w0 = 2.0 * math.pi / Tp
    w = torch.linspace(w0 / 50.0, 20.0 * w0, n, dtype=torch.float64)
    S = spectrum(kind, w, Hs, Tp, gamma)
    return float(torch.trapezoid(S, w) + S[-1] * w[-1] / 4.0)


def wave_filter(kind: str, Hs: float, Tp: float, gamma: float = 3.3, damping: float = 0.0):
    """(w0, lambda, K_w) of the linear wave model fitted to the spectrum (module docstring)."""
    w0 = 2.0 * math.pi / Tp
    S0 = float(spectrum(kind, torch.tensor([w0], dtype=torch.float64), Hs, Tp, gamma)[0])
    lam = damping if damping > 0 else spectral_moment0(kind, Hs, Tp, gamma) / (math.pi * w0 * S0)
    return w0, lam, 2.0 * lam * w0 * math.sqrt(S0)


def filter_psd(w: torch.Tensor, w0: float, lam: float, K: float) -> torch.Tensor:
    """|h(j w)|^2 = K^2 w^2 / ((w0^2 - w^2)^2 + 4 lambda^2 w0^2 w^2)."""
    return K ** 2 * w ** 2 / ((w0 ** 2 - w ** 2) ** 2 + 4.0 * lam ** 2 * w0 ** 2 * w ** 2)


def exact_discretisation(w0: float, lam: float, h: float, q: float = WHITE_INTENSITY):
    """(Phi (2, 2), L (2, 2)): the filter's exact step over h (Van Loan's method), float64."""
    A = torch.tensor([[0.0, 1.0], [-w0 * w0, -2.0 * lam * w0]], dtype=torch.float64)
    Bq = torch.tensor([[0.0, 0.0], [0.0, q]], dtype=torch.float64)
    C = torch.zeros(4, 4, dtype=torch.float64)
    C[:2, :2], C[:2, 2:], C[2:, 2:] = -A, Bq, A.T
    E = torch.linalg.matrix_exp(C * h)
    Phi = E[2:, 2:].T
    Qd = Phi @ E[:2, 2:]
    Qd = 0.5 * (Qd + Qd.T)
    return Phi, torch.linalg.cholesky(Qd)


@dataclass(frozen=True)
class WavesParams:
    """Sea state and the vessel's wave loads."""

    Hs: float = opt(0.0, "Significant wave height (m).", lo=0.0)
    Tp: float = opt(1.0, "Peak period (s).", lo=0.0, lo_open=True)
    spectrum: str = opt("jonswap", "Wave spectrum the filter is fitted to.", choices=("jonswap", "pm"))
    gamma: float = opt(3.3, "JONSWAP peak enhancement factor.", lo=1.0)
    damping: float = opt(0.0, "Filter damping lambda; 0: the variance match of docs/SEA.md.", lo=0.0)
    gain: list = opt([0.0, 0.0, 0.0], "First-order load per metre of wave elevation [N/m, N/m, N m/m] "
                     "(surge, sway, yaw).", length=3)
    drift_mean: list = opt([0.0, 0.0, 0.0], "Mean drift force [N, N, N m] (body frame).", length=3)
    drift_sigma: list = opt([0.0, 0.0, 0.0], "Intensity of the drift's white noise [N, N, N m per sqrt s].",
                            length=3, lo=0.0)
    drift_time: float = opt(100.0, "Time constant T_d of the drift's Gauss-Markov process (s).", lo=0.0,
                            lo_open=True)

    def check(self, key: str) -> None:
        """Cross-field checks, naming ``key``: a peak period the spectrum can use."""
        if self.Hs > 0 and self.damping == 0 and not 0.05 <= self.Tp <= 1e4:
            raise ConfigError(f"{key}.Tp: {self.Tp!r} is out of range; allowed [0.05, 10000] s")


@SEA_MODELS.register("waves")
class Waves(SeaModel):
    """Wave-frequency force gain_i y_i(t_k) plus the drift d_i(t_k), per ship (stream ``sea-waves``)."""

    Params = WavesParams
    record_fields = {"wave_elevation": (3,), "wave_drift": (3,)}

    def reset(self, batch, steps, h, seed, episode, dtype, device):
        """Draw the episode's first-order wave elevation and slow drift per ship."""
        p = self.params
        T1 = steps + 1
        n = per_ship_normal(seed, self.stream, batch, (T1, 3, 3), torch.float64, "cpu", episode)
        n = n.numpy()                                                  # (B, T+1, 3, 3); numpy: a fast scan
        y = np.zeros((T1, batch, 3))
        if p.Hs > 0:
            w0, lam, K = wave_filter(p.spectrum, p.Hs, p.Tp, p.gamma, p.damping)
            self.w0, self.lam, self.K = w0, lam, K
            Phi, L = (m.numpy() for m in exact_discretisation(w0, lam, h))
            q = WHITE_INTENSITY
            sd0 = np.array([math.sqrt(q / (4 * lam * w0 ** 3)), math.sqrt(q / (4 * lam * w0))])
            x = n[:, 0, :, :2] * sd0                                  # (B, 3, 2): stationary start
            y[0] = K * x[..., 1]
            drive = n[:, :, :, :2] @ L.T                              # (B, T+1, 3, 2)
            PhiT = Phi.T
            for k in range(1, T1):                                   # once per episode, at reset
                x = x @ PhiT + drive[:, k]
                y[k] = K * x[..., 1]
        a, s = ou_step_coefficients(1.0 / p.drift_time, 1.0, h)
        sig = np.array(p.drift_sigma)
        d = np.zeros((T1, batch, 3))
        xd = n[:, 0, :, 2] * sig * math.sqrt(p.drift_time / 2.0)     # stationary start, var sigma^2 T_d / 2
        d[0] = xd
        kick = s * sig * n[:, :, :, 2]
        for k in range(1, T1):
            xd = a * xd + kick[:, k]
            d[k] = xd
        d = d + np.array(p.drift_mean)
        self.elevation = torch.from_numpy(y).to(device, dtype)
        self.drift = torch.from_numpy(d).to(device, dtype)
        self._gain = torch.tensor(p.gain, dtype=dtype, device=device)

    def force(self, k, eta, nu):
        """tau_env: (B, 3), the wave force at step k."""
        return self.elevation[k] * self._gain + self.drift[k]

    def record(self, k):
        """The recorded fields at step k: (B, 3) each."""
        return {"wave_elevation": self.elevation[k], "wave_drift": self.drift[k]}
