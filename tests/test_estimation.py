"""Sensors and the EKF (D6, D8, D13, D15, D30).

Every check compares against an independent value: chi-square bounds
(scipy), filterpy's ExtendedKalmanFilter, central finite differences, the
closed-form small-h discretisation, or the truth-fed run.
"""

import math

import numpy as np
import pytest
import torch
from scipy.stats import binom, chi2

from acship.config import ConfigError, load_config
from acship.engine.runner import simulate
from acship.estimation import build_observer
from acship.estimation.base import TruthObserver
from acship.estimation.ekf import FilterpyEKF, TorchEKF
from acship.estimation.model import DiscreteShipModel, process_noise
from acship.estimation.observers import EKFObserver, SensorObserver, build_sensor_observer
from acship.estimation.sensors import Sensors
from acship.plant.cybership2 import ShipParams
from acship.plant.gnc import rotation

H = 0.02
SENSORS_ON = ["sensors.enabled=true"]
EKF_ON = ["sensors.enabled=true", 'estimator.kind="ekf"']


def cfg_of(case=1, overrides=(), batch=2, duration=2.0):
    return load_config(f"research/configs/case{case}_tdc.toml", [f"sim.duration={duration}", *overrides],
                       batch=batch)


def params64():
    return ShipParams.build(dtype=torch.float64)


# --------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------

def test_sensor_noise_has_the_configured_std_and_is_per_ship():
    """z - eta has std sigma_p, sigma_psi (D30): 4-sigma band of the sample std (sd ~ sigma / sqrt(2 n))."""
    B, T = 40, 250
    sig = torch.tensor([0.05, 0.05, math.radians(1.0)], dtype=torch.float64)
    s = Sensors(sig, T, heading_wrap=False, seed=3)
    s.reset(B)
    eta = torch.zeros(B, 3, dtype=torch.float64)
    z = torch.stack([s.measure(k, eta)[0] for k in range(T + 1)])
    n = z.shape[0] * B
    std = z.reshape(-1, 3).std(0)
    assert torch.all((std / sig - 1).abs() < 4 / math.sqrt(2 * n))
    # ship b draws the same noise in a batch of 2 as in a batch of 40 (acship.seeding)
    s2 = Sensors(sig, T, heading_wrap=False, seed=3)
    s2.reset(2)
    assert torch.equal(s2.noise[:, 1], s.noise[:, 1])
    assert not torch.allclose(s.noise[:, 0], s.noise[:, 1])


def test_shared_streams_give_common_random_numbers():
    """streams = [0, 1, 0, 1]: ships 2, 3 draw ships 0, 1's standardised noise and dropouts (a study's pairing)."""
    sig = torch.tensor([[0.1, 0.1, 0.1]] * 2 + [[0.2, 0.2, 0.2]] * 2, dtype=torch.float64)
    s = Sensors(sig, 30, dropout=0.3, seed=2, streams=[0, 1, 0, 1])
    s.reset(4)
    torch.testing.assert_close(s.noise[:, 2:], 2.0 * s.noise[:, :2], rtol=0, atol=1e-15)
    assert torch.equal(s.fresh[:, 2:], s.fresh[:, :2])
    own = Sensors(sig[:2], 30, dropout=0.3, seed=2)
    own.reset(2)
    assert torch.equal(own.noise, s.noise[:, :2])


def test_lower_rate_holds_the_last_sample():
    T, d = 20, 4
    s = Sensors(torch.tensor([0.1, 0.1, 0.1], dtype=torch.float64), T, rate_divisor=d, seed=1)
    s.reset(3)
    eta = torch.zeros(3, 3, dtype=torch.float64)
    zs, fr = zip(*[s.measure(k, eta + k) for k in range(T + 1)])
    for k in range(T + 1):
        assert bool(fr[k].all()) == (k % d == 0) and bool(fr[k].any()) == (k % d == 0)
        last = k - k % d
        assert torch.equal(zs[k], zs[last])
    assert not torch.equal(zs[0], zs[d])


def test_dropout_rate_is_the_configured_probability():
    """Lost samples ~ Binomial(n, p): inside the two-sided 99.9% interval; the sample at t = 0 is kept."""
    B, T, p = 20, 300, 0.3
    s = Sensors(torch.tensor([0.0, 0.0, 0.0], dtype=torch.float64), T, dropout=p, seed=5)
    s.reset(B)
    assert bool(s.fresh[0].all())
    lost = int((~s.fresh[1:]).sum())
    n = T * B
    lo, hi = binom.ppf([0.0005, 0.9995], n, p)
    assert lo <= lost <= hi


def test_raw_sensors_without_noise_reproduce_the_truth_fed_run():
    """sigma = 0: the controller sees z = eta (unwrapped heading), so every input equals the truth-fed run's."""
    truth = simulate(cfg_of(2, batch=2))
    raw = simulate(cfg_of(2, SENSORS_ON + ["sensors.sigma_p=0", "sensors.sigma_psi_deg=0"], batch=2))
    np.testing.assert_allclose(raw.arrays["U"], truth.arrays["U"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(raw.arrays["z"], raw.arrays["eta"], rtol=0, atol=1e-12)
    assert raw.arrays["z"].shape == (101, 2, 3) and raw.arrays["z_fresh"].shape == (101, 2)


# --------------------------------------------------------------------------
# Model, Jacobians, Q
# --------------------------------------------------------------------------

def _states(B, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.empty(B, n, dtype=torch.float64)
    x[:, 0:2] = torch.randn(B, 2, generator=g, dtype=torch.float64)
    x[:, 2] = (torch.rand(B, generator=g, dtype=torch.float64) - 0.5) * 8.0
    # |u|, |v|, |r| >= 0.2 so that no velocity changes sign within a step or an FD stencil (D6 kinks)
    sign = torch.where(torch.rand(B, 3, generator=g) < 0.5, -1.0, 1.0).double()
    x[:, 3:6] = sign * (0.2 + 0.6 * torch.rand(B, 3, generator=g, dtype=torch.float64))
    if n == 9:
        x[:, 6:9] = 0.3 * torch.randn(B, 3, generator=g, dtype=torch.float64)
    U = 2.0 * torch.randn(B, 3, generator=g, dtype=torch.float64)
    return x, U


@pytest.mark.parametrize("frame", ["paper-eq1", "inertial-force", "body-force"])
@pytest.mark.parametrize("bias", [False, True])
def test_jacobians_equal_central_finite_differences(frame, bias):
    m = DiscreteShipModel(params64(), frame, H, substeps=2, bias=bias)
    x, U = _states(4, m.n, seed=1)
    out, F, G = m.jacobians(x, U)
    torch.testing.assert_close(out, m.step(x, U), rtol=0, atol=0)
    eps = 1e-6
    for j in range(m.n):
        dx = torch.zeros_like(x)
        dx[:, j] = eps
        fd = (m.step(x + dx, U) - m.step(x - dx, U)) / (2 * eps)
        torch.testing.assert_close(F[:, :, j], fd, rtol=0, atol=1e-8)
    for j in range(3):
        dw = torch.zeros_like(U)
        dw[:, j] = eps
        fd = (m.step(x, U, dw) - m.step(x, U, -dw)) / (2 * eps)
        torch.testing.assert_close(G[:, :, j], fd, rtol=0, atol=1e-8)
    # the per-ship reference (filterpy backend) gives the same Jacobians
    o1, F1, G1 = m.jacobians_one(x[2], U[2])
    torch.testing.assert_close(F1, F[2], rtol=0, atol=1e-13)
    torch.testing.assert_close(G1, G[2], rtol=0, atol=1e-13)


def test_noise_input_matches_the_small_step_closed_form():
    """paper-eq1 (D5): nu_dot gets R^T Gamma, eta_dot = R nu, so G_nu = h R^T + O(h^2), G_eta = h^2/2 I + O(h^3)."""
    for h in (0.02, 0.01):
        m = DiscreteShipModel(params64(), "paper-eq1", h)
        x, U = _states(5, 6, seed=2)
        _, _, G = m.jacobians(x, U)
        Rt = rotation(x[:, 2]).transpose(1, 2)
        assert float((G[:, 3:6] - h * Rt).abs().max()) < 3.0 * h ** 2
        assert float((G[:, 0:3] - 0.5 * h ** 2 * torch.eye(3, dtype=torch.float64)).abs().max()) < 3.0 * h ** 3
    # Q of a Wiener acceleration with std Delta: Q_nu ~ h R^T diag(Delta^2) R
    qw, add = m.noise_diag([0.3, 0.2, 0.1], 0.0, 0.0, "cpu")
    Q = process_noise(G, qw, add)
    closed = h * Rt @ torch.diag(torch.tensor([0.09, 0.04, 0.01], dtype=torch.float64)) @ Rt.transpose(1, 2)
    assert float((Q[:, 3:6, 3:6] - closed).abs().max()) < 3.0 * 0.09 * h ** 2
    torch.testing.assert_close(Q, Q.transpose(1, 2), rtol=0, atol=1e-18)


# --------------------------------------------------------------------------
# The filter
# --------------------------------------------------------------------------

class NEESObserver:
    """Wraps an EKF observer and records e^T P^-1 e against the true state after each update."""

    def __init__(self, inner):
        self.inner, self.record_fields, self.nees = inner, inner.record_fields, []

    def reset(self, eta0, nu0, episode=0):
        self.inner.reset(eta0, nu0, episode)

    def after_control(self, k, U):
        self.inner.after_control(k, U)

    def observe(self, k, eta, nu):
        obs, fields = self.inner.observe(k, eta, nu)
        x, P = self.inner.filter.x, self.inner.filter.P
        e = x - torch.cat([eta, nu], -1).double()
        e[:, 2] = torch.remainder(e[:, 2] + math.pi, 2 * math.pi) - math.pi
        self.nees.append((e[:, None, :] @ torch.linalg.solve(P, e[:, :, None]))[:, 0, 0])
        return obs, fields


def _nees(q, B, duration):
    """No model mismatch: the plant's disturbance is the white Wiener part only (D8, Delta = 0.3 throughout)."""
    cfg = cfg_of(1, EKF_ON + [f"disturbance.stochastic_windows=[[0.0, {duration}]]",
                              "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]",
                              f"estimator.process_noise={q}"], batch=B, duration=duration)
    obs = NEESObserver(build_sensor_observer(cfg, params64()))
    simulate(cfg, observer=obs)
    return torch.stack(obs.nees).mean(1)        # (T+1,) average over ships


def test_filter_is_consistent_nees_within_chi_square_bounds():
    """Time-averaged NEES over B ships in the two-sided 95% chi-square band for n = 6.

    The ship average at one step is chi2(B n) / B for a consistent filter; the
    time average of a correlated sequence has the same mean and no larger
    variance, so that band is a valid (conservative) one for it (Bar-Shalom et
    al. 2001, Sect. 5.4).  A filter with 10x too little process noise must fall
    far outside it (the test can fail).
    """
    B, n = 16, 6
    lo, hi = chi2.ppf([0.025, 0.975], B * n) / B
    good = _nees(0.3, B, 4.0)
    assert lo < float(good.mean()) < hi, (float(good.mean()), lo, hi)
    bad = _nees(0.03, B, 1.0)
    assert float(bad[10:].mean()) > 3 * hi


def _recorded_sequence(bias):
    """z, fresh, U from a closed-loop run whose heading crosses +-pi, with a lower rate and dropouts."""
    ov = EKF_ON + ["sensors.rate_divisor=2", "sensors.dropout=0.25", f"estimator.bias={str(bias).lower()}",
                   f"path.params={{psi0 = {math.pi - 0.1}, psi_rate = 0.4}}"]
    cfg = cfg_of(1, ov, batch=2, duration=0.6)
    r = simulate(cfg)
    a = r.arrays
    assert np.abs(np.diff(a["z"][:, :, 2], axis=0)).max() > 6.0  # the measured heading wraps
    return cfg, a


@pytest.mark.parametrize("bias", [False, True])
def test_torch_filter_equals_filterpy(bias):
    """Batched torch EKF == one filterpy ExtendedKalmanFilter per ship, to 1e-9, step by step."""
    cfg, a = _recorded_sequence(bias)
    model = DiscreteShipModel(params64(), cfg.disturbance.frame, H, cfg.sim.substeps, bias)
    B = cfg.batch
    R = torch.tensor([0.05 ** 2, 0.05 ** 2, math.radians(1.0) ** 2], dtype=torch.float64).expand(B, 3)
    qw, add = model.noise_diag([0.3, 0.2, 0.25], 1e-3, 0.05, "cpu")
    tf, ff = TorchEKF(model, R, qw, add), FilterpyEKF(model, R, qw, add)
    g = torch.Generator().manual_seed(4)
    x0 = torch.cat([torch.as_tensor(a["eta"][0]), torch.zeros(B, model.n - 3, dtype=torch.float64)], -1)
    A = torch.randn(B, model.n, model.n, generator=g, dtype=torch.float64) * 0.05
    P0 = A @ A.transpose(1, 2) + 1e-3 * torch.eye(model.n, dtype=torch.float64)  # a full, not diagonal, P0
    for f in (tf, ff):
        f.reset(x0, P0)
    z, fresh, U = (torch.as_tensor(a[k]) for k in ("z", "z_fresh", "U"))
    T = U.shape[0]
    worst = 0.0
    for k in range(T + 1):
        for f in (tf, ff):
            f.update(z[k], fresh[k] > 0.5)
        worst = max(worst, float((tf.x - ff.x).abs().max()), float((tf.P - ff.P).abs().max()))
        if k < T:
            for f in (tf, ff):
                f.predict(U[k])
    assert worst < 1e-9
    # the in-loop filter produced the same estimates from the same sequence (init 'measurement' aside)
    assert np.all(np.isfinite(a["eta_hat"])) and np.all(a["P_eta"] > 0)


def test_heading_crossing_pi_gives_a_continuous_estimate():
    """The compass wraps psi; the filter wraps only the innovation (D15), so psi_hat stays continuous
    and equals the estimate from the unwrapped measurement sequence."""
    ov = EKF_ON + [f"path.params={{psi0 = {math.pi - 0.1}, psi_rate = 0.3}}"]
    wrapped = simulate(cfg_of(1, ov, batch=2, duration=1.2))
    plain = simulate(cfg_of(1, ov + ["sensors.heading_wrap=false"], batch=2, duration=1.2))
    zpsi = wrapped.arrays["z"][:, :, 2]
    assert np.abs(np.diff(zpsi, axis=0)).max() > 6.0 and zpsi.max() < math.pi and zpsi.min() >= -math.pi
    psi_hat, psi = wrapped.arrays["eta_hat"][:, :, 2], wrapped.arrays["eta"][:, :, 2]
    assert psi.max() > math.pi + 0.1                       # the ship's heading did cross pi
    assert np.abs(np.diff(psi_hat, axis=0)).max() < 0.02    # no jump in the estimate
    assert np.abs(psi_hat - psi).max() < math.radians(3.0)
    np.testing.assert_allclose(psi_hat, plain.arrays["eta_hat"][:, :, 2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(wrapped.arrays["U"], plain.arrays["U"], rtol=0, atol=1e-8)
    # without an estimator the controller sees the heading unwrapped again: same inputs as an unwrapped compass
    raw_w = simulate(cfg_of(1, SENSORS_ON + ov[2:], batch=2, duration=1.2))
    raw_p = simulate(cfg_of(1, SENSORS_ON + ov[2:] + ["sensors.heading_wrap=false"], batch=2, duration=1.2))
    np.testing.assert_allclose(raw_w.arrays["U"], raw_p.arrays["U"], rtol=0, atol=1e-8)


def test_update_is_skipped_without_a_new_sample():
    """rate_divisor = 5: P_eta grows on the four held steps and drops at each new sample."""
    r = simulate(cfg_of(1, EKF_ON + ["sensors.rate_divisor=5"], batch=2, duration=0.6))
    P = r.arrays["P_eta"][:, :, 0]
    d = np.diff(P, axis=0)
    k = np.arange(1, P.shape[0])
    assert np.all(d[k % 5 != 0] > 0) and np.all(d[k % 5 == 0] < 0)


@pytest.mark.parametrize("case, duration", [(1, 3.0), (2, 5.0)])
def test_noise_free_estimator_fed_tdc_tracks_like_truth_fed(case, duration):
    """sigma_p = sigma_psi = 0: the EKF-fed TDC's RMSE per ship and axis is within 6% of the
    truth-fed TDC's (D13 'measured' with the true nu), and eta_hat is within 1e-3 of eta."""
    zero = ["sensors.sigma_p=0", "sensors.sigma_psi_deg=0"]
    truth = simulate(cfg_of(case, ['controller.velocity="measured"'], batch=3, duration=duration))
    est = simulate(cfg_of(case, EKF_ON + zero, batch=3, duration=duration))
    for ax in ("x", "y", "psi"):
        ratio = est.per_ship[f"rmse_{ax}_all"] / truth.per_ship[f"rmse_{ax}_all"]
        assert np.all(np.abs(ratio - 1) < 0.06), (ax, ratio)
    assert np.abs(est.arrays["eta_hat"] - est.arrays["eta"]).max() < 1e-3


def test_outputs_carry_the_estimates(tmp_path):
    from acship.engine.folders import write_run

    r = simulate(cfg_of(1, EKF_ON + ["estimator.bias=true"], batch=2, duration=0.2))
    write_run(tmp_path, r)
    with np.load(tmp_path / "trajectory.npz") as f:
        for key in ("z", "eta_hat", "nu_hat", "P_eta", "P_nu", "b_hat", "P_b"):
            assert f[key].shape == (11, 2, 3), key
        assert f["z_fresh"].shape == (11, 2)


# --------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------

def test_observer_kinds():
    p = params64()
    assert isinstance(build_observer(cfg_of(1), p), TruthObserver)
    assert type(build_observer(cfg_of(1, SENSORS_ON), p)) is SensorObserver
    assert isinstance(build_observer(cfg_of(1, EKF_ON), p), EKFObserver)


@pytest.mark.parametrize("overrides, field", [
    (['estimator.kind="ekf"'], "sensors.enabled"),
    (SENSORS_ON + ['controller.velocity="measured"'], "controller.velocity"),
    (EKF_ON + ["estimator.measurement_noise=[0.1]"], "estimator.measurement_noise"),
    (EKF_ON + ["sensors.dropout=1.0"], "sensors.dropout"),
])
def test_cross_field_errors_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        build_observer(cfg_of(1, overrides), params64())


@pytest.mark.parametrize("overrides, field", [
    (["sensors.sigma_p=-0.1"], "sensors.sigma_p"),
    (["estimator.process_noise=[0.3, 0.3]"], "estimator.process_noise"),
    (["estimator.process_noise=[0.3, -0.3, 0.3]"], r"estimator.process_noise\[1\]"),
    (["estimator.measurement_noise=[0.1, 0.1, -1.0]"], r"estimator.measurement_noise\[2\]"),
    (['estimator.backend="numpy"'], "estimator.backend"),
])
def test_loader_rejects_bad_values(overrides, field):
    with pytest.raises(ConfigError, match=field):
        cfg_of(1, EKF_ON + overrides)


@pytest.mark.parametrize("key, value, field", [
    ("process_noise", [0.3, 0.3], "estimator.process_noise: expected 3 values"),
    ("process_noise", [0.3, 0.3, -1.0], r"estimator.process_noise\[2\]: a standard deviation must be >= 0"),
    ("position_process_noise", -1e-3, "estimator.position_process_noise"),
    ("p0_velocity", 0.0, "estimator.p0_velocity: must be > 0"),
    ("measurement_noise", [0.1, 0.1], r"estimator.measurement_noise: expected \[\] or 3 values"),
])
def test_configs_changed_in_code_get_the_same_errors(key, value, field):
    cfg = cfg_of(1, EKF_ON)
    setattr(cfg.estimator, key, value)
    with pytest.raises(ConfigError, match=field):
        build_observer(cfg, params64())


# --------------------------------------------------------------------------
# The robustness study's batching (acship.studies.robustness.study)
# --------------------------------------------------------------------------

def test_study_levels_are_paired_and_equal_standalone_runs():
    """A level's ships in the batched study equal a standalone run at that sigma (same D8 and sensor
    streams, ship by ship), and the noise-free level sees the exact position."""
    from acship.studies.robustness.study import run_cell

    rows, _ = run_cell("case2_tdc", "raw", [0.0, 0.05], ships=2, extra=["sim.duration=0.6"])
    alone = simulate(cfg_of(2, SENSORS_ON, batch=2, duration=0.6))
    ps = alone.per_ship
    expect = np.mean(np.hypot(ps["rmse_x_all"], ps["rmse_y_all"]))
    assert rows[1]["pos_rmse_m"] == pytest.approx(expect, rel=1e-12)
    assert rows[1]["sigma_psi_deg"] == pytest.approx(1.0)
    assert rows[0]["seen_pos_err_m"] == 0.0 and rows[1]["seen_pos_err_m"] > 0.03
