"""Sea models against their formulas: spectra at hand-computed points, the wave filter's variance and peak
against the analytic spectrum over a long run (Welch), current and wind forces by hand, batch invariance."""

import math
import tomllib

import numpy as np
import pytest
import torch
from scipy import signal
from scipy.integrate import quad

from acship.config.load import config_from_dict, preset_path
from acship.errors import ConfigError
from acship.plant.disturbance import Disturbance
from acship.plant.sea import SEA_MODELS, FroudeScale, build_sea, current_body_rate, ned_to_body_current
from acship.plant.sea.waves import filter_psd, jonswap, modified_pm, spectral_moment0, wave_filter
from acship.plant.sea.wind import harris, wind_force

D = torch.float64
W = torch.tensor


def test_registry():
    assert {"paper", "current", "wind", "waves", "composite"} <= set(SEA_MODELS.names())
    with pytest.raises(ConfigError, match=r"sea.kind: 'storm' is not allowed; allowed values: .*'paper'"):
        build_sea("storm")


def test_spectra_at_hand_points():
    """Hs = 2 m, Tp = 8 s, w0 = 2 pi / 8 = 0.7853981634 rad/s.
    Modified PM: S(w) = (5/16) Hs^2 w0^4 w^-5 exp(-(5/4) w0^4 w^-4); at w0: (5/16) Hs^2 / w0 e^{-5/4}
    = 1.25 / 0.7853981634 * 0.2865047969 = 0.4559865464.
    JONSWAP: T1 = 0.834 * 8 = 6.672 s; at w0, Y = exp(0) = 1 (0.191 w0 T1 = 1.0009), gamma^Y ~ 3.3."""
    w = W([0.5, 2 * math.pi / 8, 1.2], dtype=D)
    pm = modified_pm(w, 2.0, 8.0)
    assert pm.tolist() == pytest.approx([0.007540523391904453, 0.45598654639838593, 0.1519663252513038], rel=1e-13)
    js = jonswap(w, 2.0, 8.0)
    assert js.tolist() == pytest.approx([0.004901559263078063, 0.9878499730828828, 0.099928569646502], rel=1e-13)
    # m0 = Hs^2 / 16 for the modified PM spectrum (A / (4 B)); JONSWAP's ITTC form gives 1.0011 of it
    assert spectral_moment0("pm", 2.0, 8.0) == pytest.approx(0.25, rel=1e-9)
    assert spectral_moment0("jonswap", 2.0, 8.0) == pytest.approx(0.25 * 1.00113, rel=1e-4)


def test_filter_fit_closed_form():
    """PM: lambda = m0 / (pi w0 S(w0)) = e^{5/4} / (5 pi) = 0.2222021339; |h(j w0)|^2 = S(w0)."""
    w0, lam, K = wave_filter("pm", 2.0, 8.0)
    assert lam == pytest.approx(math.exp(1.25) / (5 * math.pi), rel=1e-9)
    assert float(filter_psd(W([w0], dtype=D), w0, lam, K)[0]) == pytest.approx(0.45598654639838593, rel=1e-12)
    # the filter's variance pi K^2 / (4 lambda w0) equals m0 = Hs^2 / 16
    assert math.pi * K * K / (4 * lam * w0) == pytest.approx(0.25, rel=1e-9)


@pytest.mark.parametrize("spec", ["jonswap", "pm"])
def test_filter_variance_and_peak_over_a_long_run(spec):
    """100 000 steps of 0.02 s (2000 peak periods at Tp = 1 s), 3 ships x 3 axes: the sample variance within
    3 % of pi K^2 / (4 lambda w0), the Welch spectrum's peak frequency within one bin (0.0244 Hz) of w0 / 2 pi
    and its value there within 10 % of S(w0) (Welch's one-sided density per Hz / 2 pi = per rad/s)."""
    Hs, Tp, h, T = 0.05, 1.0, 0.02, 100_000
    sea = build_sea("waves", {"Hs": Hs, "Tp": Tp, "spectrum": spec, "gain": [1.0, 1.0, 1.0]})
    sea.reset(3, T, h, 7, 0, D, "cpu")
    y = sea.elevation.numpy().reshape(T + 1, -1)                 # (T+1, 9)
    w0, lam, K = sea.w0, sea.lam, sea.K
    var = math.pi * K * K / (4 * lam * w0)
    assert y.var(0).mean() == pytest.approx(var, rel=0.03)
    f, P = signal.welch(y, fs=1 / h, nperseg=2048, axis=0)
    P = P.mean(-1) / (2 * math.pi)
    S0 = float(spectrum_at(spec, w0, Hs, Tp))
    assert abs(f[P.argmax()] - w0 / (2 * math.pi)) <= f[1]
    assert P.max() == pytest.approx(S0, rel=0.10)


def spectrum_at(spec, w, Hs, Tp):
    w = W([w], dtype=D)
    return (modified_pm(w, Hs, Tp) if spec == "pm" else jonswap(w, Hs, Tp))[0]


def test_drift_force_statistics():
    """Drift: Gauss-Markov around its mean, stationary std sigma sqrt(T_d / 2) = 0.2 sqrt(5) = 0.447 N."""
    sea = build_sea("waves", {"drift_mean": [0.5, 0.0, 0.0], "drift_sigma": [0.2, 0.2, 0.2], "drift_time": 10.0})
    sea.reset(8, 50_000, 0.05, 1, 0, D, "cpu")
    d = sea.drift.numpy()
    assert d[:, :, 0].mean() == pytest.approx(0.5, abs=0.05)
    assert d.std(0).mean() == pytest.approx(0.2 * math.sqrt(5.0), rel=0.05)
    f = sea.force(3, torch.zeros(8, 3, dtype=D), torch.zeros(8, 3, dtype=D))
    assert torch.equal(f, sea.drift[3])                          # Hs = 0: no wave-frequency part


def test_current_body_frame_by_hand():
    """V_c = 0.2 m/s towards east (beta_c = 90 deg): psi = 0 -> nu_c = [0, 0.2, 0]; psi = 90 deg -> [0.2, 0, 0];
    psi = 30 deg -> [0.2 cos 60, 0.2 sin 60, 0] = [0.1, 0.1732050808, 0]."""
    sea = build_sea("current", {"speed": 0.2, "direction_deg": 90.0})
    sea.reset(3, 10, 0.1, 0, 0, D, "cpu")
    eta = W([[0.0, 0.0, 0.0], [1.0, 2.0, math.pi / 2], [0.0, 0.0, math.pi / 6]], dtype=D)
    nu_c = sea.current(4, eta)
    want = W([[0.0, 0.2, 0.0], [0.2, 0.0, 0.0], [0.1, 0.2 * math.sqrt(3) / 2, 0.0]], dtype=D)
    assert torch.allclose(nu_c, want, atol=1e-15, rtol=0)
    assert torch.equal(sea.force(4, eta, torch.zeros(3, 3, dtype=D)), torch.zeros(3, 3, dtype=D))
    # a current constant in NED rotates in the body frame: d/dt R(psi)^T v = -S(r) R^T v = [r v_c, -r u_c, 0]
    r = torch.full((3,), 0.3, dtype=D)
    psi, dt = eta[:, 2], 1e-6
    fd = (ned_to_body_current(psi + r * dt, sea.V[0], sea.beta[0]) - ned_to_body_current(psi - r * dt, sea.V[0],
                                                                                          sea.beta[0])) / (2 * dt)
    assert torch.allclose(current_body_rate(nu_c, r), fd, atol=1e-9, rtol=0)


def test_current_gauss_markov_statistics_and_bounds():
    """mu = 0.1 /s, sigma = 0.01: stationary std sigma / sqrt(2 mu) = 0.02236 m/s (no bound active at 0.5 +- 0.1)."""
    sea = build_sea("current", {"speed": 0.5, "speed_mu": 0.1, "speed_sigma": 0.01, "speed_max": 2.0})
    sea.reset(16, 40_000, 0.1, 3, 0, D, "cpu")
    V = sea.V.numpy()[2000:]
    assert V.std(0).mean() == pytest.approx(0.01 / math.sqrt(0.2), rel=0.1)
    bounded = build_sea("current", {"speed": 0.1, "speed_sigma": 0.05, "speed_min": 0.05, "speed_max": 0.15})
    bounded.reset(4, 5000, 0.1, 3, 0, D, "cpu")
    assert bounded.V.min() >= 0.05 and bounded.V.max() <= 0.15
    assert (bounded.V == 0.15).any() and (bounded.V == 0.05).any()       # the bounds are reached and held


def test_wind_forces_by_hand():
    """rho_a = 1.226, V_w = 2 m/s, q = 0.5 * 1.226 * 4 = 2.452 Pa; c_x = 0.7, c_y = 0.825, c_n = 0.125;
    A_Fw = 0.029, A_Lw = 0.1255, L_oa = 1.255.
    head wind (towards south, ship north): gamma = 0, X = -0.7 q A_Fw = -0.0497756 N, Y = N = 0;
    beam wind (towards east): gamma = pi / 2, Y = 0.825 q A_Lw = 0.25387395 N;
    wind towards south-west (225 deg): u_rw = v_rw = 1.41421, gamma = -pi / 4:
    X = -0.7 q cos(-pi/4) A_Fw = -0.0351966643, Y = 0.825 q sin(-pi/4) A_Lw = -0.1795159916,
    N = 0.125 q sin(-pi/2) A_Lw L_oa = -0.04827451625."""
    kw = dict(rho_a=1.226, A_Fw=0.029, A_Lw=0.1255, L_oa=1.255, cx=0.7, cy=0.825, cn=0.125)
    nu, psi = torch.zeros(3, 3, dtype=D), torch.zeros(3, dtype=D)
    beta = torch.tensor([math.pi, math.pi / 2, 5 * math.pi / 4], dtype=D)
    tau = wind_force(nu, psi, torch.full((3,), 2.0, dtype=D), beta, **kw)
    want = [[-0.0497756, 0.0, 0.0], [0.0, 0.25387395, 0.0], [-0.03519666429762912, -0.1795159916116145,
                                                             -0.048274516249999996]]
    assert np.abs(tau.numpy() - np.array(want)).max() <= 1e-12
    # the model with gusts off gives the same numbers
    sea = build_sea("wind", {"speed": 2.0, "direction_deg": 180.0, "gusts": False})
    sea.reset(1, 5, 0.1, 0, 0, D, "cpu")
    assert sea.force(2, torch.zeros(1, 3, dtype=D), torch.zeros(1, 3, dtype=D))[0].tolist() == pytest.approx(
        want[0], abs=1e-12)


def test_harris_and_gust_variance():
    """S(0) = 4 kappa L V / 2^(5/6): 4 * 0.0026 * 1800 * 10 / 1.7817974 = 105.06245 m^2/s^2/Hz; the realised gust
    variance (time average of a long run) matches sum S(f_i) df, itself within 1 % of int_0^f_max S df."""
    assert float(harris(torch.tensor(0.0, dtype=D), 10.0)) == pytest.approx(4 * 0.0026 * 1800 * 10 / 2 ** (5 / 6),
                                                                           rel=1e-14)
    sea = build_sea("wind", {"speed": 10.0, "length_scale": 30.0, "f_max": 2.0, "n_frequencies": 200})
    sea.reset(2, 40_000, 0.05, 5, 0, D, "cpu")
    g = sea.V.numpy() - 10.0
    integral = quad(lambda f: float(harris(torch.tensor(f, dtype=D), 10.0, 30.0)), 0.0, 2.0)[0]
    assert sea.gust_variance == pytest.approx(integral, rel=0.01)
    assert g.var(0).mean() == pytest.approx(sea.gust_variance, rel=0.03)


def test_froude_scaling():
    """A 76 m supply ship to CyberShip II (1.255 m): lambda = 60.558; Hs 2.5 m -> 41.28 mm; Tp 8 s -> 1.0280 s;
    10 m/s wind -> 1.2850 m/s; 1000 kN -> 4.497 N."""
    s = FroudeScale.from_lengths(76.0, 1.255)
    assert s.lam == pytest.approx(60.55776892430279, rel=1e-14)
    assert s.length(2.5) == pytest.approx(2.5 / 60.55776892430279, rel=1e-14)
    assert s.time(8.0) == pytest.approx(8.0 / math.sqrt(60.55776892430279), rel=1e-14)
    assert s.speed(10.0) == pytest.approx(1.2850, abs=5e-5)
    assert s.force(1.0e6) == pytest.approx(1.0e6 / 60.55776892430279 ** 3, rel=1e-14)
    with pytest.raises(ConfigError, match="froude scaling: lengths must be > 0"):
        FroudeScale.from_lengths(0.0, 1.0)


def test_paper_model_is_the_disturbance_bit_for_bit():
    data = tomllib.loads(preset_path("case2_tdc").read_text())
    c = config_from_dict(data)
    T, h = c.steps, c.sim.dt
    sea = build_sea("paper")
    sea.cfg = c.disturbance
    sea.reset(4, T, h, c.seed, 0, D, "cpu")
    dist = Disturbance(c.disturbance, T, h, 4, c.seed, D, "cpu", 0)
    nu = torch.randn(4, 3, dtype=D)
    for k in (0, 1, T // 2, T - 1):
        a, b = sea.gamma(k, nu), dist(k, nu)
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def _composite():
    return build_sea("composite", {"parts": [
        {"kind": "current", "params": {"speed": 0.1, "speed_sigma": 0.01}},
        {"kind": "waves", "params": {"Hs": 0.04, "Tp": 1.0, "gain": [10.0, 10.0, 1.0], "drift_sigma": [0.1] * 3}},
        {"kind": "wind", "params": {"speed": 1.3}},
        {"kind": "current", "params": {"speed": 0.05, "speed_sigma": 0.02}}]})


def test_ship_i_of_b_invariance():
    a, b = _composite(), _composite()
    a.reset(5, 50, 0.02, 11, 2, D, "cpu")
    b.reset(3, 50, 0.02, 11, 2, D, "cpu")
    g = torch.Generator().manual_seed(0)
    eta, nu = torch.randn(5, 3, generator=g, dtype=D), torch.randn(5, 3, generator=g, dtype=D)
    for k in (0, 7, 49):
        assert torch.equal(a.force(k, eta, nu)[:3], b.force(k, eta[:3], nu[:3]))
        assert torch.equal(a.current(k, eta)[:3], b.current(k, eta[:3]))
    # the two current parts draw from different streams
    assert not torch.equal(a.models[0].V - 0.1, a.models[3].V - 0.05)


@pytest.mark.parametrize("kind,params,msg", [
    ("waves", {"Hs": -1.0}, r"sea.params.Hs: -1.0 is out of range; allowed \[0.0, inf\]"),
    ("waves", {"Tp": 0.0}, r"sea.params.Tp: 0.0 is out of range; allowed \(0.0, inf\]"),
    ("waves", {"spectrum": "bretschneider"}, r"sea.params.spectrum: 'bretschneider' is not allowed; allowed values: "
                                             r"'jonswap', 'pm'"),
    ("waves", {"height": 1.0}, r"unknown key 'sea.params.height' for sea model 'waves'; allowed keys: Hs, Tp"),
    ("current", {"speed": -0.1}, r"sea.params.speed: -0.1 is out of range; allowed \[0.0, inf\]"),
    ("current", {"speed": 3.0, "speed_max": 2.0}, r"sea.params.speed: 3.0 is out of range; allowed \[speed_min, "),
    ("wind", {"speed": -2.0}, r"sea.params.speed: -2.0 is out of range"),
    ("composite", {"parts": [{"kind": "tide"}]}, r"sea.kind: 'tide' is not allowed"),
    ("composite", {"parts": [{"kind": "waves", "params": {"Hs": -1.0}}]},
     r"sea.params.parts\[0\].params.Hs: -1.0 is out of range"),
    ("composite", {"parts": []}, r"sea.params.parts: expected at least one part"),
])
def test_bad_input(kind, params, msg):
    with pytest.raises(ConfigError, match=msg):
        build_sea(kind, params)


def test_wind_force_gradient_finite_in_calm():
    """Zero relative wind gives zero force and a finite gradient (atan2 at the origin is guarded)."""
    nu = torch.zeros(2, 3, dtype=D, requires_grad=True)
    V = torch.tensor([0.0, 1.0], dtype=D)
    tau = wind_force(nu, torch.zeros(2, dtype=D), V, torch.zeros(2, dtype=D), rho_a=1.226, A_Fw=0.029, A_Lw=0.1255,
                     L_oa=1.255, cx=0.7, cy=0.825, cn=0.125)
    assert tau[0].abs().max() == 0
    tau.sum().backward()
    assert torch.isfinite(nu.grad).all()


def test_record_fields():
    """Each model's record(k) gives exactly its record_fields, (B, *shape) each."""
    sea = _composite()
    sea.reset(2, 10, 0.02, 0, 0, D, "cpu")
    rec = sea.record(3)
    assert set(rec) == set(sea.record_fields)
    for name, shape in sea.record_fields.items():
        assert tuple(rec[name].shape) == (2,) + tuple(shape), name
    assert build_sea("paper").record(0) == {}
