"""Run metrics (D31): the streamed accumulator against numpy and against a tiny example worked
by hand; the 95% Student-t interval of summarize() by hand."""

import math
import sys

import numpy as np
import pytest
import torch

from acship.engine.metrics import AXES, MetricsAccumulator, metrics_from_arrays, summarize, t_quantile

F64 = torch.float64


def streamed(e, U, h, t_after, diverged=None):
    T, B = U.shape[0], U.shape[1]
    acc = MetricsAccumulator(T, h, t_after, B, F64, "cpu")
    for k in range(T + 1):
        acc.add_state(k, torch.as_tensor(e[k], dtype=F64))
        if k < T:
            acc.add_input(k, torch.as_tensor(U[k], dtype=F64))
    return acc.result(np.zeros(B, bool) if diverged is None else diverged)


# --------------------------------------------------------------------------
# A tiny example by hand: T = 4, h = 0.5, t_after = 1.0 (samples k = 2, 3, 4), one ship
# --------------------------------------------------------------------------

H = 0.5
E = np.zeros((5, 1, 3))
E[:, 0, 0] = [1.0, -2.0, 3.0, 0.0, 1.0]     # e_x
E[:, 0, 2] = 0.5                             # e_psi constant, e_y = 0
U = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0], [3.0, 4.0, 0]])[:, None, :]   # (T, B, 3)

BY_HAND = {
    "rmse_x_all": math.sqrt((1 + 4 + 9 + 0 + 1) / 5),          # sqrt(3)
    "max_abs_x_all": 3.0,
    "iae_x_all": 0.5 * (0.5 * 1 + 2 + 3 + 0 + 0.5 * 1),       # trapezoid: 3.0
    "rmse_x_after": math.sqrt((9 + 0 + 1) / 3),
    "max_abs_x_after": 3.0,
    "iae_x_after": 0.5 * (0.5 * 3 + 0 + 0.5 * 1),              # 1.0
    "rmse_y_all": 0.0, "iae_y_all": 0.0, "max_abs_y_all": 0.0,
    "rmse_psi_all": 0.5, "iae_psi_all": 0.5 * 4 * 0.5, "iae_psi_after": 0.5 * 2 * 0.5,
    "effort_all": 0.5 * (1 + 4 + 9 + 25),                       # h sum ||U_k||^2 = 19.5
    "effort_after": 0.5 * (9 + 25),                             # U_2, U_3 (t_k >= 1.0)
    "tv_all": math.sqrt(5) + math.sqrt(13) + math.sqrt(34),     # sum ||U_k - U_(k-1)||
    "tv_after": math.sqrt(34),                                  # only U_3 - U_2 inside the window
}


@pytest.mark.parametrize("which", ["streamed", "numpy"])
def test_tiny_example_by_hand(which):
    t = np.arange(5) * H
    out = streamed(E, U, H, 1.0) if which == "streamed" else metrics_from_arrays(t, E, U, H, 1.0)
    assert BY_HAND["iae_x_all"] == 3.0 and BY_HAND["iae_x_after"] == 1.0 and BY_HAND["effort_all"] == 19.5
    for k, v in BY_HAND.items():
        assert out[k][0] == pytest.approx(v, abs=1e-14), k


def test_metric_names():
    out = streamed(E, U, H, 1.0)
    names = {f"{m}_{ax}_{w}" for m in ("rmse", "iae", "max_abs") for ax in AXES for w in ("all", "after")}
    names |= {f"{m}_{w}" for m in ("effort", "tv") for w in ("all", "after")}
    assert set(out) == names and set(metrics_from_arrays(np.arange(5) * H, E, U, H, 1.0)) == names


# --------------------------------------------------------------------------
# Streamed == numpy on random data, several windows
# --------------------------------------------------------------------------

@pytest.mark.parametrize("t_after", [0.0, 1.0, 1.01, 3.98, 4.0, 5.0])
def test_streamed_equals_numpy(t_after):
    rng = np.random.default_rng(0)
    T, B, h = 200, 5, 0.02
    e = rng.normal(size=(T + 1, B, 3))
    Uk = rng.normal(size=(T, B, 3))
    t = np.arange(T + 1) * h
    a = streamed(e, Uk, h, t_after)
    b = metrics_from_arrays(t, e, Uk, h, t_after)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-12, err_msg=k)
    if t_after == 4.0:            # one sample (k = T) in the window: its trapezoid integral is 0
        assert (a["iae_x_after"] == 0).all() and (a["tv_after"] == 0).all()
    if t_after == 5.0:            # beyond the run: no samples
        assert np.isnan(a["rmse_x_after"]).all() and np.isnan(b["iae_psi_after"]).all()


def test_diverged_ships_are_nan():
    rng = np.random.default_rng(1)
    e, Uk = rng.normal(size=(11, 3, 3)), rng.normal(size=(10, 3, 3))
    out = streamed(e, Uk, 0.1, 0.5, diverged=np.array([False, True, False]))
    for k, v in out.items():
        assert np.isnan(v[1]) and np.isfinite(v[[0, 2]]).all(), k


# --------------------------------------------------------------------------
# summarize: mean, std, 95% Student-t interval
# --------------------------------------------------------------------------

T975_3 = 3.182446305284263     # t_{0.975, 3}, the textbook table's 3.182


def test_summarize_by_hand():
    s = summarize([1.0, 2.0, 3.0, 4.0])
    std = math.sqrt(((1.5 ** 2) * 2 + (0.5 ** 2) * 2) / 3)       # ddof 1: sqrt(5 / 3) = 1.29099
    half = T975_3 * std / math.sqrt(4)                          # 2.05427
    assert s["n"] == 4 and s["mean"] == 2.5
    assert s["std"] == pytest.approx(1.2909944487358056, abs=1e-15) and std == pytest.approx(s["std"])
    assert s["ci_low"] == pytest.approx(2.5 - half, abs=1e-12) and s["ci_high"] == pytest.approx(2.5 + half)
    assert s["ci_low"] == pytest.approx(0.44573, abs=1e-5) and s["ci_high"] == pytest.approx(4.55427, abs=1e-5)


def test_summarize_drops_non_finite_and_edge_sizes():
    assert summarize([1.0, 2.0, float("nan"), 3.0, 4.0, float("inf")]) == summarize([1.0, 2.0, 3.0, 4.0])
    one = summarize([7.0])
    assert one["mean"] == 7.0 and one["n"] == 1 and math.isnan(one["std"]) and math.isnan(one["ci_low"])
    none = summarize([float("nan")])
    assert none["n"] == 0 and math.isnan(none["mean"])


def test_t_quantile_against_scipy(monkeypatch):
    """acship computes its own t quantiles (scipy is a test dependency only): scipy.stats.t.ppf
    is the independent reference, exact for dof <= 200, Cornish-Fisher (1e-9) beyond."""
    from scipy.stats import t as student_t

    for dof in (1, 2, 3, 4, 5, 9, 15, 30, 31, 63, 100, 199, 200):
        for p in (0.6, 0.9, 0.95, 0.975, 0.995, 0.9995):
            assert t_quantile(p, dof) == pytest.approx(float(student_t.ppf(p, dof)), rel=1e-12), (p, dof)
            assert t_quantile(1.0 - p, dof) == pytest.approx(float(student_t.ppf(1.0 - p, dof)), rel=1e-12)
    for dof in (201, 500, 1000, 10**5):
        for p in (0.9, 0.975, 0.995):
            assert t_quantile(p, dof) == pytest.approx(float(student_t.ppf(p, dof)), rel=1e-9), (p, dof)
    assert t_quantile(0.975, 3) == pytest.approx(T975_3, rel=1e-14)   # the tabulated value
    monkeypatch.setitem(sys.modules, "scipy.stats", None)    # and it never needs scipy
    t_quantile.cache_clear()
    assert t_quantile(0.975, 30) == pytest.approx(2.0422724563012373, rel=1e-12)
