"""Actuator models: ideal (identity), limits (formulas by hand), CyberShip II (TUD_RL's own values)."""

import json
import math
from pathlib import Path

import pytest
import torch

from acship.errors import ConfigError
from acship.plant.actuators import ACTUATORS, build_actuator
from acship.plant.actuators.cybership2 import (
    CyberShip2ActuatorParams,
    bow_speed,
    bow_thrust,
    configuration_matrix,
    max_forces,
    propeller_speed,
    propeller_thrust,
    rudder_angle,
    rudder_inflow,
    rudder_lift,
)

FIXTURE = Path(__file__).parent / "fixtures" / "tud_rl_cybership2_actuators.json"
P = CyberShip2ActuatorParams()
D = torch.float64


def t(x):
    return torch.as_tensor(x, dtype=D)


def test_registry_names_and_bad_kind():
    assert {"ideal", "limits", "cybership2"} <= set(ACTUATORS.names())
    with pytest.raises(ConfigError, match=r"actuators.kind: 'nope' is not allowed; allowed values: .*'limits'"):
        build_actuator("nope")


def test_ideal_is_the_same_tensor():
    a = build_actuator("ideal")
    a.reset(3, D, "cpu")
    tau = torch.randn(3, 3, dtype=D)
    out, info = a.apply(0, tau, torch.zeros(3, 3, dtype=D), 0.02)
    assert out is tau and not info["saturated"].any()


def test_limits_by_hand():
    """max 2, rate 10 /s, T = 0.1 s, h = 0.02 s on surge; sway/yaw unlimited (identity)."""
    a = build_actuator("limits", {"max": [2.0, 1e9, 1e9], "rate_max": [10.0, 1e9, 1e9],
                                  "time_constant": [0.1, 0.0, 0.0]})
    a.reset(1, D, "cpu")
    h, T = 0.02, 0.1
    al = math.exp(-h / T)
    x, r, out = 0.0, 0.0, []
    for k in range(30):
        c = min(5.0, 2.0)
        r = r + max(-10 * h, min(10 * h, c - r))
        applied = r + (x - r) * (T / h) * (1 - al)
        x = r + (x - r) * al
        got, info = a.apply(k, t([[5.0, -0.3, 0.7]]), torch.zeros(1, 3, dtype=D), h)
        assert got[0, 0].item() == pytest.approx(applied, rel=0, abs=1e-14)
        assert got[0, 1:].tolist() == pytest.approx([-0.3, 0.7], abs=1e-15)
        assert bool(info["saturated"][0])            # 5 N asked, at most 2 N delivered
        out.append(applied)
    # first step by hand: r = 0.2, applied = 0.2 (1 - (T/h)(1 - e^-0.2)) = 0.2 (1 - 5 * 0.18126924692)
    assert out[0] == pytest.approx(0.2 * (1 - 5 * (1 - math.exp(-0.2))), abs=1e-15)
    assert out[0] == pytest.approx(0.018730753077981, abs=1e-14)


def test_limits_lag_impulse_is_exact():
    """The held applied force carries the exact impulse of the lag: sum h applied = int x dt (closed form)."""
    a = build_actuator("limits", {"time_constant": [0.5, 0.5, 0.5]})
    a.reset(1, D, "cpu")
    h, n = 0.02, 100
    total = sum(a.apply(k, t([[1.0, 1.0, 1.0]]), torch.zeros(1, 3, dtype=D), h)[0][0, 0].item() * h
                for k in range(n))
    Tn = n * h
    exact = Tn - 0.5 * (1 - math.exp(-Tn / 0.5))       # int_0^Tn (1 - e^{-t/T}) dt
    assert total == pytest.approx(exact, abs=1e-13)
    # the lag alone is not saturation; a rate limit that cuts the demand is (2 N/s * 0.02 s = 0.04 N < 1 N)
    assert not a.apply(n, t([[1.0, 1.0, 1.0]]), torch.zeros(1, 3, dtype=D), h)[1]["saturated"].any()
    r = build_actuator("limits", {"rate_max": [2.0, 1e9, 1e9]})
    r.reset(1, D, "cpu")
    assert r.apply(0, t([[1.0, 0.0, 0.0]]), torch.zeros(1, 3, dtype=D), h)[1]["saturated"].tolist() == [True]
    assert r.apply(1, t([[0.05, 0.0, 0.0]]), torch.zeros(1, 3, dtype=D), h)[1]["saturated"].tolist() == [False]


@pytest.mark.parametrize("params,msg", [
    ({"max": [-1.0, 1.0, 1.0]}, r"actuators.params.max\[0\]: -1.0 is out of range; allowed \(0.0, inf\]"),
    ({"rate_max": 0.0}, r"actuators.params.rate_max\[0\]: 0.0 is out of range"),
    ({"time_constant": [0.1, -0.1, 0.0]}, r"actuators.params.time_constant\[1\]: -0.1 is out of range"),
    ({"maxx": 1.0}, r"unknown key 'actuators.params.maxx' for actuator 'limits'; allowed keys: max, "),
    ({"max": [1.0, 2.0]}, r"actuators.params.max: expected 3 values, got 2"),
])
def test_limits_bad_input(params, msg):
    with pytest.raises(ConfigError, match=msg):
        build_actuator("limits", params)


def test_cybership2_bad_input():
    with pytest.raises(ConfigError, match=r"actuators.params.n_max: -1.0 is out of range"):
        build_actuator("cybership2", {"n_max": -1.0})
    with pytest.raises(ConfigError, match=r"actuators.params.allocation: 'lp' is not allowed; allowed values: "
                                          r"'pinv', 'qp'"):
        build_actuator("cybership2", {"allocation": "lp"})
    with pytest.raises(ConfigError, match=r"actuators.params.delta_max_deg: 120.0 is out of range"):
        build_actuator("cybership2", {"delta_max_deg": 120.0})


# ------------------------------------------------------------------ TUD_RL's values (public code)
def _fixture():
    data = json.loads(FIXTURE.read_text())
    assert data["meta"]["commit"] == "9000de085f5ea60316b75b3ea5ef74de53ac7d51"
    s = data["samples"]
    col = {k: t([r[k] for r in s]) for k in ("u", "n", "n3", "delta", "tau", "tau_float32_B", "T12_L12_T3")}
    return data["meta"], col


def test_force_maps_match_tud_rl_to_roundoff():
    meta, c = _fixture()
    assert c["u"].shape[0] == 400
    T12 = propeller_thrust(P, c["n"], c["u"])
    T3 = bow_thrust(P, c["n3"])
    L12 = rudder_lift(P, c["delta"], rudder_inflow(P, T12, c["u"]))
    want = c["T12_L12_T3"]
    assert (T12 - want[:, 0]).abs().max() <= 1e-12
    assert (L12 - want[:, 1]).abs().max() <= 1e-12
    assert (T3 - want[:, 2]).abs().max() <= 1e-12
    f = torch.stack([T12, T12, T3, L12, L12], -1)
    Bc = configuration_matrix(P)
    assert torch.equal(Bc, t(meta["B_float64"]))
    assert (f @ Bc.T - c["tau"]).abs().max() <= 1e-12
    # the public code stores B in float32: its lever arms differ from 0.078 m etc. by < 3e-8 m
    assert (f @ Bc.T - c["tau_float32_B"]).abs().max() <= 1e-6
    # the dead zone and the edge cases are in the fixture
    assert want[0, 0].item() == 0.0 and want[1, 0].item() == 0.0


def test_inverse_maps_by_round_trip():
    g = torch.Generator().manual_seed(3)
    u = torch.rand(200, generator=g, dtype=D) * 2.5 - 1.0
    T = torch.rand(200, generator=g, dtype=D) * 10 - 5
    n = propeller_speed(P, T, u)
    assert (propeller_thrust(P, n, u) - T).abs().max() <= 1e-12
    T3 = torch.rand(200, generator=g, dtype=D) - 0.5
    assert (bow_thrust(P, bow_speed(P, T3)) - T3).abs().max() <= 1e-15
    ur = torch.rand(200, generator=g, dtype=D) * 2 - 0.5
    dmax = math.radians(35.0)
    L = (torch.rand(200, generator=g, dtype=D) * 2 - 1) * 1.0 * ur * ur
    d = rudder_angle(P, L, ur, dmax)
    assert (d.abs() <= 0.5513 + 1e-12).all()
    assert (rudder_lift(P, d, ur) - L).abs().max() <= 1e-12


def test_max_forces_stated():
    """At rest: 2 T_nn+ n_max^2 = 2 * 3.65034e-3 * (2000/60)^2 = 8.11187 N surge, ~4.06 N per propeller."""
    m = max_forces(P, 0.0)
    assert m["thrust_per_propeller"] == pytest.approx(3.65034e-3 * (2000 / 60) ** 2, rel=1e-14)
    assert m["surge"] == pytest.approx(8.111866666666668, rel=1e-12)
    assert m["bow_thrust"] == pytest.approx(1.56822e-4 * (2000 / 60) ** 2, rel=1e-14)
    # rudder lift peak at delta* = L_d / (2 L_dd) = 0.55116 rad (< 35 deg): L_d^2 / (4 L_dd) u_rud^2
    ur = 0.5 * math.sqrt(8 * m["thrust_per_propeller"] / (math.pi * 1014 * 0.06 ** 2))
    assert m["rudder_inflow"] == pytest.approx(ur, rel=1e-14)
    assert m["rudder_lift"] == pytest.approx(6.43306 ** 2 / (4 * 5.83594) * ur * ur, rel=1e-12)
    assert m["sway"] < 3.0 and m["yaw"] < 2.5     # vs 55-75 N and 15-18 N m asked by the paper's TDC


def test_cybership2_delivers_a_feasible_demand_and_flags_an_infeasible_one():
    for alloc in ("pinv", "qp"):
        a = build_actuator("cybership2", {"allocation": alloc, "delta_rate_deg": 1000.0})
        a.reset(2, D, "cpu")
        nu = t([[0.3, 0.0, 0.0], [0.3, 0.0, 0.0]])
        tau = t([[2.0, 0.05, 0.0], [60.0, 60.0, 15.0]])
        for k in range(50):
            out, info = a.apply(k, tau, nu, 0.02)
        assert (out[0] - tau[0]).abs().max() <= 1e-7, alloc      # qp: slack 1/Q = 1e-8 of the demand
        assert info["saturated"].tolist() == [False, True]
        assert info["n"].shape == (2, 3) and info["delta"].shape == (2, 2)
        # the applied force is the forward map of the commands reached
        n, d = info["n"], info["delta"]
        T = propeller_thrust(P, n[:, :2], nu[:, :1])
        f = torch.cat([T, bow_thrust(P, n[:, 2:]), rudder_lift(P, d, rudder_inflow(P, T, nu[:, :1]))], -1)
        assert torch.allclose(f @ configuration_matrix(P).T, out, rtol=0, atol=1e-14)
        assert (n.abs() <= P.n_max + 1e-12).all() and (d.abs() <= math.radians(35) + 1e-12).all()


def test_cybership2_rates():
    a = build_actuator("cybership2", {"n_rate_max": 10.0})
    a.reset(1, D, "cpu")
    out, info = a.apply(0, t([[5.0, 0.5, 0.1]]), t([[0.5, 0.0, 0.0]]), 0.02)
    assert info["n"].abs().max().item() == pytest.approx(0.2, abs=1e-15)           # 10 rev/s^2 * 0.02 s
    assert info["delta"].abs().max().item() <= math.radians(5.0) * 0.02 + 1e-15


def test_cybership2_ship_i_of_b():
    a = build_actuator("cybership2")
    g = torch.Generator().manual_seed(0)
    tau = torch.randn(5, 3, generator=g, dtype=D) * 2
    nu = torch.rand(5, 3, generator=g, dtype=D) * 0.5
    a.reset(5, D, "cpu")
    outs = [a.apply(k, tau, nu, 0.02)[0] for k in range(3)]
    b = build_actuator("cybership2")
    b.reset(1, D, "cpu")
    outs1 = [b.apply(k, tau[2:3], nu[2:3], 0.02)[0] for k in range(3)]
    assert all(torch.equal(x[2:3], y) for x, y in zip(outs, outs1))


def test_replay_open_loop():
    """A recorded demand replayed: ideal never saturates; limits with max 1 N on surge saturates exactly where
    |tau_x| = |cos psi U_x + sin psi U_y| > 1 (psi = 0 here: where |U_x| > 1)."""
    from acship.plant.actuators.offline import replay
    T, B = 6, 2
    U = torch.zeros(T, B, 3, dtype=D)
    U[:, 0, 0] = t([0.5, 1.5, -2.0, 0.9, 1.0, 3.0])
    eta, nu = torch.zeros(T + 1, B, 3, dtype=D), torch.zeros(T + 1, B, 3, dtype=D)
    assert not replay(build_actuator("ideal"), U, eta, nu, 0.02)["saturated"].any()
    out = replay(build_actuator("limits", {"max": [1.0, 1e9, 1e9]}), U, eta, nu, 0.02)
    assert out["saturated"][:, 0].tolist() == [False, True, True, False, False, True]
    assert not out["saturated"][:, 1].any()
    # with psi = 90 deg the inertial x input is body sway: tau = R^T U = [0, -U_x, 0]
    eta[:, 0, 2] = math.pi / 2
    out = replay(build_actuator("ideal"), U, eta, nu, 0.02)
    assert torch.allclose(out["tau_applied"][:, 0, 1], -U[:, 0, 0], atol=1e-15, rtol=0)


def test_gradients_are_finite():
    """The batched path is differentiable: d tau_applied / d tau_demand finite (no 0 * inf from a branch
    not taken, e.g. sqrt at a zero thrust), for the limits and the cybership2 (pinv) models."""
    for kind, params in (("limits", {"max": [1.0, 1.0, 1.0], "time_constant": [0.2, 0.0, 0.1]}),
                         ("cybership2", {"delta_rate_deg": 1000.0})):
        a = build_actuator(kind, params)
        a.reset(3, D, "cpu")
        tau = t([[0.0, 0.0, 0.0], [2.0, 0.3, -0.1], [-1.0, -0.2, 0.05]]).requires_grad_(True)
        nu = t([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [-0.2, 0.1, 0.0]])
        out = a.apply(0, tau, nu, 0.02)[0]
        out = out + a.apply(1, tau, nu, 0.02)[0]
        out.sum().backward()
        assert torch.isfinite(tau.grad).all(), kind
        assert tau.grad.abs().sum() > 0, kind
