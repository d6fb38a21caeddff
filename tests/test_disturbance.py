"""Disturbances Gamma = Gamma_bar + Gamma_tilde (eq. 3, 4, 53; D7-D9): window membership by step
index, the Wiener impulse's variance Delta^2 h, eq. 53 by hand, per-ship seeded streams."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from acship.config import DisturbanceConfig, load_config
from acship.plant.disturbance import Disturbance, delta_schedule, deterministic_gamma, window_mask
from acship.seeding import per_ship_normal, ship_seed

F64 = torch.float64
H = 0.02
T = 1500


CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"


@pytest.fixture(scope="module")
def case1():
    return load_config(CONFIGS / "case1_tdc.toml").disturbance


@pytest.fixture(scope="module")
def case2():
    return load_config(CONFIGS / "case2_tdc.toml").disturbance


# --------------------------------------------------------------------------
# D8: window membership by step index
# --------------------------------------------------------------------------

def test_case1_delta_schedule_by_step_index(case1):
    sched = delta_schedule(case1.stochastic_windows, case1.stochastic_delta, T, H)
    # D9 case 1: 0.3 on [6, 12) s -> steps 300..599, 0.6 on [18, 26) s -> steps 900..1299
    on1 = np.zeros(T, bool)
    on1[300:600] = True
    on2 = np.zeros(T, bool)
    on2[900:1300] = True
    assert (sched[on1] == 0.3).all() and (sched[on2] == 0.6).all()
    assert (sched[~(on1 | on2)] == 0).all()
    assert sched[299].tolist() == [0, 0, 0] and sched[300].tolist() == [0.3] * 3
    assert sched[599].tolist() == [0.3] * 3 and sched[600].tolist() == [0, 0, 0]


def test_window_mask_rounding():
    # t0 / h is not exact in floating point (0.58 / 0.02 = 28.999999999999996): round, not floor
    assert int(0.58 / 0.02) == 28
    m = window_mask([[0.58, 1.16]], T, H)
    assert np.nonzero(m.numpy())[0].tolist() == list(range(29, 58))
    m = window_mask([[6.0, 12.0]], T, H)
    assert int(m.sum()) == 300 and bool(m[300]) and not bool(m[299]) and not bool(m[600])
    m2 = window_mask([[3.0, 6.0], [9.0, 12.0], [15.0, 18.0], [21.0, 24.0]], T, H)
    assert int(m2.sum()) == 4 * 150
    assert np.nonzero(m2.numpy())[0][[0, 149, 150]].tolist() == [150, 299, 450]
    # a window running past the episode is clipped
    assert int(window_mask([[29.0, 40.0]], T, H).sum()) == 50


# --------------------------------------------------------------------------
# D8: the stochastic impulse over a step has variance Delta^2 h
# --------------------------------------------------------------------------

B_STAT = 64


@pytest.fixture(scope="module")
def case1_noise(case1):
    d = Disturbance(case1, T, H, B_STAT, seed=123, dtype=F64, device="cpu")
    return d.stochastic.numpy()          # (T, B, 3), the held Gamma_tilde_k


def _check_variance(impulse, var):
    """Sample variance of N i.i.d. normals: s^2 / sigma^2 ~ chi2(N-1) / (N-1), whose standard
    deviation is sqrt(2 / (N-1)); allow 4 of them (two-sided p ~ 6e-5). Mean: 4 sigma / sqrt(N)."""
    n = impulse.size
    s2 = impulse.var(ddof=1)
    tol = 4.0 * math.sqrt(2.0 / (n - 1))
    assert abs(s2 / var - 1.0) < tol, (s2, var, tol)
    assert abs(impulse.mean()) < 4.0 * math.sqrt(var / n)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_impulse_variance_is_delta_squared_h(case1_noise, axis):
    impulse = H * case1_noise[..., axis]                        # h * Gamma_tilde_k = Delta xi sqrt(h)
    _check_variance(impulse[300:600].ravel(), 0.3 ** 2 * H)     # N = 300 * 64 = 19200
    _check_variance(impulse[900:1300].ravel(), 0.6 ** 2 * H)    # N = 400 * 64 = 25600


def test_impulse_white_and_independent_across_ships(case1_noise):
    x = case1_noise[300:600, :, 0]                  # (300, B)
    n = x[1:].size
    lag1 = np.corrcoef(x[1:].ravel(), x[:-1].ravel())[0, 1]
    assert abs(lag1) < 4.0 / math.sqrt(n)
    ship = np.corrcoef(x[:, 0::2].ravel(), x[:, 1::2].ravel())[0, 1]
    assert abs(ship) < 4.0 / math.sqrt(x[:, 0::2].size)


def test_zero_outside_windows(case1_noise):
    outside = np.ones(T, bool)
    outside[300:600] = False
    outside[900:1300] = False
    assert (case1_noise[outside] == 0).all()
    assert (case1_noise[300] != 0).all() and (case1_noise[599] != 0).all()


def test_call_returns_held_stochastic_part(case1):
    d = Disturbance(case1, T, H, 3, seed=0, dtype=F64, device="cpu")
    nu = torch.randn(3, 3, dtype=F64)
    gamma, g_tilde = d(400, nu)           # case 1: no deterministic part (D9)
    assert torch.equal(gamma, g_tilde) and torch.equal(g_tilde, d.stochastic[400])
    assert torch.equal(d(100, nu)[0], torch.zeros(3, 3, dtype=F64))


def test_delta_scale(case1):
    cfg2 = DisturbanceConfig(**{**case1.__dict__, "delta_scale": 2.0})
    a = Disturbance(case1, T, H, 2, seed=7, dtype=F64, device="cpu").stochastic
    b = Disturbance(cfg2, T, H, 2, seed=7, dtype=F64, device="cpu").stochastic
    assert torch.allclose(b, 2.0 * a, rtol=1e-15, atol=0)
    cfg0 = DisturbanceConfig(**{**case1.__dict__, "delta_scale": 0.0})
    assert not Disturbance(cfg0, T, H, 2, seed=7, dtype=F64, device="cpu").stochastic.any()


# --------------------------------------------------------------------------
# Seeding: ship i of a batch of B is ship i of a batch of B + 1
# --------------------------------------------------------------------------

def test_per_ship_streams_do_not_depend_on_batch(case1):
    a = Disturbance(case1, T, H, 3, seed=11, dtype=F64, device="cpu").stochastic
    b = Disturbance(case1, T, H, 4, seed=11, dtype=F64, device="cpu").stochastic
    assert torch.equal(a, b[:, :3])
    c = Disturbance(case1, T, H, 3, seed=12, dtype=F64, device="cpu").stochastic
    assert not torch.equal(a[300:600], c[300:600])
    assert not torch.equal(a[300:600, 0], a[300:600, 1])          # ships differ


def test_streams_and_episodes_independent():
    assert ship_seed(0, "disturbance", 0) != ship_seed(0, "sensors", 0)
    assert ship_seed(0, "disturbance", 0, episode=0) != ship_seed(0, "disturbance", 0, episode=1)
    assert ship_seed(0, "disturbance", 1) != ship_seed(0, "disturbance", 0)
    x = per_ship_normal(5, "disturbance", 2, (4, 3), F64, "cpu")
    y = per_ship_normal(5, "disturbance", 2, (4, 3), torch.float32, "cpu")
    assert y.dtype == torch.float32 and torch.allclose(y.double(), x, atol=1e-6)


# --------------------------------------------------------------------------
# D7: eq. 53 by hand, in its windows
# --------------------------------------------------------------------------

def test_eq53_by_hand():
    nu = torch.tensor([[0.5, -0.2, 0.1]], dtype=F64)
    g = deterministic_gamma(nu, 1.0)[0].tolist()
    st = 0.01 * 0.8414709848078965                  # 0.01 sin(1)
    assert g == pytest.approx([0.1 * (-0.008) + 0.06 * 0.5 + st,      # 0.1 v^3 + 0.06 u
                               0.5 * 0.1 + 0.1 * 0.5 + st,            # u r + 0.1 u
                               0.4 * 0.5 * 0.1 + 0.04 + st], abs=1e-15)  # 0.4 u r + v^2
    assert g == pytest.approx([0.0376147098, 0.1084147098, 0.0684147098], abs=1e-10)


def test_case2_deterministic_windows(case2):
    cfg = DisturbanceConfig(**{**case2.__dict__, "stochastic_windows": [], "stochastic_delta": []})
    d = Disturbance(cfg, T, H, 2, seed=0, dtype=F64, device="cpu")
    nu = torch.tensor([[0.5, -0.2, 0.1], [0.0, 0.0, 0.0]], dtype=F64)
    zero = torch.zeros(2, 3, dtype=F64)
    # D9: on in [3, 6) s = steps 150..299 etc.; t = k h
    assert torch.equal(d(149, nu)[0], zero)
    assert torch.equal(d(150, nu)[0], deterministic_gamma(nu, 150 * H))
    assert torch.equal(d(299, nu)[0], deterministic_gamma(nu, 299 * H))
    assert torch.equal(d(300, nu)[0], zero)
    assert torch.equal(d(1050, nu)[0], deterministic_gamma(nu, 21.0))
    # the ship at rest feels only the 0.01 sin t term
    assert d(150, nu)[0][1].tolist() == pytest.approx([0.01 * math.sin(3.0)] * 3, abs=1e-15)
    cfg3 = DisturbanceConfig(**{**cfg.__dict__, "deterministic_scale": 0.5})
    d3 = Disturbance(cfg3, T, H, 2, seed=0, dtype=F64, device="cpu")
    assert torch.allclose(d3(150, nu)[0], 0.5 * deterministic_gamma(nu, 3.0), atol=1e-16)


def test_case2_sum_of_parts(case2):
    d = Disturbance(case2, T, H, 2, seed=3, dtype=F64, device="cpu")
    nu = torch.tensor([[0.5, -0.2, 0.1], [0.3, 0.1, -0.2]], dtype=F64)
    gamma, g_tilde = d(200, nu)
    assert torch.allclose(gamma, g_tilde + deterministic_gamma(nu, 4.0), atol=1e-15)
    assert torch.equal(g_tilde, d.stochastic[200])
    _check_variance(H * d.stochastic.numpy().ravel(), 0.3 ** 2 * H)   # [0, 30) s: N = 1500 * 2 * 3
