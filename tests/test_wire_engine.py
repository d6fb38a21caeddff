"""The actuators and the sea inside the closed loop (acship.engine.step, docs/ENGINE.md's step table).

Checked against hand values and independent computations: the defaults are eq. 1's path bit for bit;
an unlimited actuator and a still sea equal them to round-off (the rotation R^T then R, the relative-
velocity form with nu_c = 0); a limits actuator saturating a known demand gives the hand-worked tau_app,
U_app and TDC's next u(t - h) (D16 `applied`); a ship at rest in a current matches scipy's solve_ivp of
the relative-velocity equation written out here (Fossen 2021 Sec. 10.3); the saturation share and the
applied input's total variation match a numpy recomputation from the recorded arrays.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from acship.config import load_config, preset_path
from acship.engine.runner import Simulation, simulate

SHORT = ["batch=2", "sim.duration=1.0", "disturbance.stochastic_windows=[[0.0, 1.0]]",
         "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]", "metrics.t_after=0.5"]
LIMITS = ['actuators.kind="limits"', "actuators.params={max=[8.0, 8.0, 2.0], rate_max=[40.0, 40.0, 10.0], "
          "time_constant=[0.1, 0.1, 0.05]}"]
CURRENT = ['sea.kind="current"', "sea.params={speed=0.05, direction_deg=60.0}"]


def run(case: str, sets: list[str]):
    return simulate(load_config(preset_path(case), SHORT + ['engine="eager"'] + sets))


def test_explicit_defaults_are_the_default_path_bit_for_bit():
    a = run("case1_tdc", [])
    b = run("case1_tdc", ['actuators.kind="ideal"', 'sea.kind="paper"', 'vessel.kind="cybership2"'])
    assert set(a.arrays) == set(b.arrays) and set(a.per_ship) == set(b.per_ship)
    for k in ("eta", "nu", "U", "gamma"):
        np.testing.assert_array_equal(a.arrays[k], b.arrays[k])
    for k in a.per_ship:
        np.testing.assert_array_equal(a.per_ship[k], b.per_ship[k])
    assert "tau_applied" not in a.arrays and "saturation_all" not in a.per_ship


@pytest.mark.parametrize("case", ["case1_tdc", "case2_actdc"])
def test_unlimited_actuator_and_still_current_against_ideal(case):
    ideal = run(case, [])
    # a still current: nu_r = nu - 0, nu_c_dot = 0: eq. 1 again, through the relative-velocity form (round-off)
    still = run(case, ['sea.kind="current"', "sea.params={speed=0.0}"])
    for k in ("eta", "nu", "U"):
        np.testing.assert_allclose(still.arrays[k], ideal.arrays[k], rtol=0, atol=1e-11)
    # no bound, no rate limit, no lag: tau_app = tau_dem (round-off: r + (c - r)) and U_app = R R^T U
    # (round-off); the plant holds it in BODY over the step (it turns with the hull) where ideal holds U
    # in NED, so the two runs differ by O(h r |U|) per step, not by round-off
    free = run(case, ['actuators.kind="limits"'])
    np.testing.assert_allclose(free.arrays["tau_applied"], free.arrays["tau_demand"], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(free.arrays["U_applied"], free.arrays["U"], rtol=0, atol=1e-12)
    assert not free.arrays["saturated"].any()
    np.testing.assert_array_equal(free.per_ship["saturation_all"], 0.0)
    np.testing.assert_allclose(free.arrays["eta"], ideal.arrays["eta"], rtol=0, atol=1e-3)


def test_auto_falls_back_with_one_warning_and_fused_refuses():
    from acship.engine.backend import choose_backend, kernel_supports
    from acship.errors import ConfigError

    cfg = load_config(preset_path("case1_tdc"), SHORT + LIMITS)
    assert kernel_supports(cfg)[0] is False
    assert kernel_supports(load_config(preset_path("case1_tdc"), SHORT))[0] is True
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert choose_backend(cfg).name == "eager"
    assert len(caught) == 1 and "actuators.kind = 'limits'" in str(caught[0].message)
    with pytest.raises(ConfigError, match=r"^engine: 'fused' is not possible here \(actuators.kind"):
        load_config(preset_path("case1_tdc"), SHORT + LIMITS + ['engine="fused"'])
    with pytest.raises(ConfigError, match=r"^engine: 'fused' is not possible here \(sea.kind"):
        load_config(preset_path("case1_tdc"), SHORT + CURRENT + ['engine="fused"'])


# --------------------------------------------------------------------------- a hand-worked step
class _NoDisturbance:
    def __call__(self, k, nu):
        z = torch.zeros_like(nu)
        return z, z


def _rk4_body_force(params, eta, nu, tau_body, h):
    """One RK4 step of eq. 1 with a body-frame force held, through the reference derivative (explicit
    matrices, the 'body-force' reading of D5 with Gamma = tau_body and U = 0)."""
    from acship.plant.cybership2 import derivative_reference

    U0 = torch.zeros_like(nu)

    def f(e, n):
        return derivative_reference(params, "body-force", e, n, U0, tau_body)

    k1 = f(eta, nu)
    k2 = f(eta + 0.5 * h * k1[0], nu + 0.5 * h * k1[1])
    k3 = f(eta + 0.5 * h * k2[0], nu + 0.5 * h * k2[1])
    k4 = f(eta + h * k3[0], nu + h * k3[1])
    return (eta + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            nu + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


@pytest.mark.parametrize("recursion", ["applied", "own"])
def test_limits_saturating_a_known_demand_hand_values(recursion):
    """Ship at rest at eta = (0, 0, pi/2), eta_d = (1, 0, pi/2) held: TDC's first input (D14: eta(-h) =
    eta(-2h) = eta(0), u(-h) = 0) is U = Mbar Kp e = (2, 0, 0) (Mbar = I, Kp = 2 I).  In the body frame
    (psi = pi/2) that is tau_dem = R^T U = (0, -2, 0); the limits actuator, |tau| <= (1, 0.5, 1), delivers
    tau_app = (0, -0.5, 0), saturated; U_app = R tau_app = (0.5, 0, 0); with D16 `applied` the next
    u(t - h) is (0.5, 0, 0), with `own` it stays (2, 0, 0)."""
    from acship.control.base import Observation, Reference
    from acship.control.tdc import TDCController
    from acship.engine.step import ClosedLoop, divergence_bounds
    from acship.estimation.base import TruthObserver
    from acship.plant import CyberShip2, ShipParams
    from acship.plant.actuators import build_actuator

    h, dt = 0.02, torch.float64
    params = ShipParams.build()
    tdc = TDCController(h, [1.0] * 3, [2.0] * 3, [2.0] * 3, "difference", recursion)
    tdc.reset(1, dt, "cpu")
    act = build_actuator("limits", {"max": [1.0, 0.5, 1.0]})
    act.reset(1, dt, "cpu")
    loop = ClosedLoop(CyberShip2(params), tdc, TruthObserver(), _NoDisturbance(), h,
                      divergence_bounds(1e3, 1e3, dt, "cpu"), act, None)
    eta = torch.tensor([[0.0, 0.0, math.pi / 2]], dtype=dt)
    nu = torch.zeros(1, 3, dtype=dt)
    z = torch.zeros(1, 3, dtype=dt)
    ref = Reference(torch.tensor([[1.0, 0.0, math.pi / 2]], dtype=dt), z, z)
    out = loop.step(0, eta, nu, Observation(eta=eta, nu=nu), ref, torch.ones(1, dtype=torch.bool))
    tol = dict(rtol=0, atol=1e-15)
    torch.testing.assert_close(out.U, torch.tensor([[2.0, 0.0, 0.0]], dtype=dt), **tol)
    torch.testing.assert_close(out.extra["tau_demand"], torch.tensor([[0.0, -2.0, 0.0]], dtype=dt), **tol)
    torch.testing.assert_close(out.extra["tau_applied"], torch.tensor([[0.0, -0.5, 0.0]], dtype=dt), **tol)
    torch.testing.assert_close(out.U_applied, torch.tensor([[0.5, 0.0, 0.0]], dtype=dt), **tol)
    assert bool(out.extra["saturated"][0])
    want_prev = [0.5, 0.0, 0.0] if recursion == "applied" else [2.0, 0.0, 0.0]
    torch.testing.assert_close(tdc.u_prev, torch.tensor([want_prev], dtype=dt), **tol)
    # the plant moved under the applied body force, held in BODY over the step
    e_ref, n_ref = _rk4_body_force(params, eta, nu, torch.tensor([[0.0, -0.5, 0.0]], dtype=dt), h)
    torch.testing.assert_close(out.eta, e_ref, rtol=0, atol=1e-15)
    torch.testing.assert_close(out.nu, n_ref, rtol=0, atol=1e-15)


# --------------------------------------------------------------------------- current, relative velocity
def _written_out(t, x, M, coef, Vc):
    """Fossen 2021 Sec. 10.3 (Property 10.1) for CyberShip II, written out independently in numpy:
    nu_c = R(psi)^T V_c, nu_r = nu - nu_c, M nu_r_dot = -C(nu_r) nu_r - D(nu_r) nu_r,
    nu_dot = nu_r_dot + (r v_c, -r u_c, 0), eta_dot = R(psi) nu."""
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = math.cos(psi), math.sin(psi)
    uc, vc = c * Vc[0] + s * Vc[1], -s * Vc[0] + c * Vc[1]
    ur, vr, rr = u - uc, v - vc, r
    a = M[1, 1] * vr + M[1, 2] * rr
    b = M[0, 0] * ur
    C = np.array([[0, 0, -a], [0, 0, b], [a, -b, 0]])
    d11 = coef[0][0] + coef[0][1] * abs(ur) + coef[0][2] * ur * ur
    d22, d23, d32, d33 = (coef[i][0] + coef[i][1] * abs(vr) + coef[i][2] * abs(rr) for i in range(1, 5))
    D = np.array([[d11, 0, 0], [0, d22, d23], [0, d32, d33]])
    nur = np.array([ur, vr, rr])
    nur_dot = np.linalg.solve(M, -(C @ nur) - D @ nur)
    nu_dot = nur_dot + np.array([r * vc, -r * uc, 0.0])
    return [c * u - s * v, s * u + c * v, r, *nu_dot]


@pytest.mark.parametrize("r0", [0.0, 0.3])
def test_ship_in_a_current_one_rk4_step_matches_solve_ivp(r0):
    from scipy.integrate import solve_ivp

    from acship.plant import CyberShip2, ShipParams
    from acship.plant.cybership2 import DAMPING_PRESETS, INERTIA_PRESETS

    h = 0.02
    Vc = np.array([0.12, -0.07])                        # NED current (m/s)
    x0 = np.array([0.5, -0.2, 0.7, 0.0, 0.0, r0])        # at rest in the water's frame of the earth
    M = np.array(INERTIA_PRESETS["paper"])
    coef = [DAMPING_PRESETS["paper"][k] for k in ("d11", "d22", "d23", "d32", "d33")]
    sol = solve_ivp(_written_out, (0.0, h), x0, args=(M, coef, Vc), method="DOP853", rtol=1e-13, atol=1e-15)
    plant = CyberShip2(ShipParams.build())
    t = lambda a: torch.from_numpy(np.array([a], dtype=np.float64))  # noqa: E731
    z = torch.zeros(1, 3, dtype=torch.float64)
    eta, nu = plant.step(t(x0[:3]), t(x0[3:]), z, z, h, tau_body=z, current=t(Vc))
    got = torch.cat([eta, nu], -1)[0].numpy()
    np.testing.assert_allclose(got, sol.y[:, -1], rtol=0, atol=1e-10)
    # at t = 0 with r = 0: nu_r = -nu_c, the water pushes the ship by D(nu_r) nu_r: M nu_dot = -(C + D)(-nu_c)
    if r0 == 0.0:
        f0 = np.array(_written_out(0.0, x0, M, coef, Vc))
        c, s = math.cos(0.7), math.sin(0.7)
        nuc = np.array([c * Vc[0] + s * Vc[1], -s * Vc[0] + c * Vc[1], 0.0])
        ur, vr = -nuc[0], -nuc[1]
        d11 = coef[0][0] + coef[0][1] * abs(ur) + coef[0][2] * ur * ur
        Dn = np.array([d11 * ur, (coef[1][0] + coef[1][1] * abs(vr)) * vr, (coef[3][0] + coef[3][1] * abs(vr)) * vr])
        Cn = np.array([0.0, 0.0, (M[1, 1] * vr) * ur - (M[0, 0] * ur) * vr])
        np.testing.assert_allclose(f0[3:], np.linalg.solve(M, -(Cn + Dn)), rtol=1e-14, atol=1e-16)
        assert f0[3] > 0 if nuc[0] > 0 else f0[3] <= 0         # dragged along with the water


# --------------------------------------------------------------------------- metrics
def test_saturation_share_and_applied_tv_from_the_recorded_arrays():
    res = run("case2_tdc", LIMITS)
    a, h = res.arrays, res.config.sim.dt
    sat, Ua = a["saturated"], a["U_applied"]              # (T, B), (T, B, 3)
    t = a["input_step_index"] * h
    after = t >= res.config.metrics.t_after - 1e-9 * h
    np.testing.assert_allclose(res.per_ship["saturation_all"], sat.mean(0), rtol=1e-14)
    np.testing.assert_allclose(res.per_ship["saturation_after"], sat[after].mean(0), rtol=1e-14)
    tv = np.linalg.norm(np.diff(Ua, axis=0), axis=-1).sum(0)
    np.testing.assert_allclose(res.per_ship["tv_applied_all"], tv, rtol=1e-12)
    tva = np.linalg.norm(np.diff(Ua[after], axis=0), axis=-1).sum(0)
    np.testing.assert_allclose(res.per_ship["tv_applied_after"], tva, rtol=1e-12)
    assert 0 < res.per_ship["saturation_all"].min() <= 1
    # the applied force respects the bounds in the body frame
    assert (np.abs(a["tau_applied"]) <= np.array([8.0, 8.0, 2.0]) + 1e-12).all()


# --------------------------------------------------------------------------- every entry point
WORLD = LIMITS + CURRENT


def test_simulate_with_cybership2_actuators_and_a_composite_sea():
    sea = ('sea.kind="composite"', 'sea.params={parts=[{kind="current", params={speed=0.05}}, '
           '{kind="wind", params={speed=2.0}}, {kind="waves", params={Hs=0.02, Tp=1.2, gain=[5.0, 5.0, 0.5]}}]}')
    res = run("case1_tdc", ['actuators.kind="cybership2"', *sea])
    a = res.arrays
    for k in ("n", "delta", "f", "tau_env", "wave_elevation", "wind_speed", "current_speed"):
        assert k in a and np.isfinite(a[k]).all(), k
    # the delivered force is the actuators' forward map (B_c f)
    from acship.plant.actuators.cybership2 import CyberShip2ActuatorParams, configuration_matrix

    Bc = configuration_matrix(CyberShip2ActuatorParams()).numpy()
    np.testing.assert_allclose(a["tau_applied"], a["f"] @ Bc.T, rtol=0, atol=1e-12)
    assert res.per_ship["saturation_all"].min() > 0.5     # the paper's demand is far beyond 4 N per propeller


def test_train_with_actuators_and_sea(tmp_path):
    from acship.cli import main

    out = tmp_path / "train"
    sets = [x for s in ["sim.duration=0.3", *WORLD] for x in ("--set", s)]
    assert main(["train", "research/configs/case1_actdc.toml", "--episodes", "2", "--out", str(out),
                 "--batch", "2", "--no-progress", *sets]) == 0
    assert (out / "checkpoints" / "final.pt").exists()


def test_sweep_with_actuators_and_sea(tmp_path):
    from acship.sweeps import sweep as sw

    base = preset_path("case1_tdc")
    text = (f'name = "w"\nbase = "{base}"\nships = 2\nseed = 1\nmetrics = ["rmse_x_all", "saturation_all"]\n'
            '[set]\n"sim.duration" = 0.5\n"actuators.kind" = "limits"\n'
            '"actuators.params" = {max = [8.0, 8.0, 2.0]}\n"sea.kind" = "current"\n"sea.params" = {speed = 0.05}\n'
            '[grid]\n"controller.kp" = [1.0, 3.0]\n')
    p = tmp_path / "sweep.toml"
    p.write_text(text)
    res = sw.run_sweep(sw.load_sweep(p), tmp_path / "out")
    assert res["ran"] == 2 and res["failed"] == 0


def test_gym_vector_env_with_actuators_and_sea_equals_the_runner():
    """Ship i of the vector env with zero residual actions is TDC (D16 `applied`, the env's default) under
    the same actuators and sea as a one-ship run of the runner with seed s + i."""
    gym = pytest.importorskip("gymnasium")
    from acship.rl import ENV_ID

    extra = {"actuators": {"kind": "limits", "params": {"max": [8.0, 8.0, 2.0], "rate_max": [40.0, 40.0, 10.0]}},
             "sea": {"kind": "current", "params": {"speed": 0.05, "direction_deg": 60.0, "speed_sigma": 0.01,
                                                   "speed_mu": 0.1}}}
    cfg = {"sim": {"duration": 0.4}, **extra}
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", case="case2", config=cfg,
                        mode="residual")
    venv.reset(seed=5)
    etas = []
    for _ in range(20):
        _, _, term, trunc, info = venv.step(np.zeros((2, 3), dtype=np.float32))
        etas.append(np.asarray(info["eta"]))
        if term.any() or trunc.any():
            break
    venv.close()
    for i in range(2):
        sets = ["batch=1", f"seed={5 + i}", "sim.duration=0.4", 'controller.tde_recursion="applied"',
                'engine="eager"', 'actuators.kind="limits"', "actuators.params={max=[8.0, 8.0, 2.0], "
                "rate_max=[40.0, 40.0, 10.0]}", 'sea.kind="current"', "sea.params={speed=0.05, direction_deg=60.0, "
                "speed_sigma=0.01, speed_mu=0.1}"]
        res = Simulation(load_config("research/configs/case2_tdc.toml", sets)).run()
        want = res.arrays["eta"][1:len(etas) + 1, 0]
        got = np.array([e[i] for e in etas])
        np.testing.assert_allclose(got[:len(want) - 1], want[:len(want) - 1], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- scenarios
def test_seastate_preset_is_the_froude_scaled_full_scale_sea():
    """lam = 76 m / 1.255 m; Hs / lam, Tp / sqrt(lam), wind and current / sqrt(lam), Harris L / lam
    (Froude scaling, docs/SEA.md), each as the preset states it (rounded, within 0.1 %)."""
    lam = 76.0 / 1.255
    cfg = load_config(preset_path("seastate_cs2act"))
    parts = {p["kind"]: p["params"] for p in cfg.sea.params["parts"]}
    want = {("waves", "Hs"): 2.5 / lam, ("waves", "Tp"): 8.0 / math.sqrt(lam),
            ("wind", "speed"): 10.0 / math.sqrt(lam), ("current", "speed"): 0.5 / math.sqrt(lam),
            ("wind", "length_scale"): 1800.0 / lam}
    for (kind, key), v in want.items():
        assert parts[kind][key] == pytest.approx(v, rel=1e-3), (kind, key, v)
    assert cfg.actuators.kind == "cybership2" and not cfg.disturbance.stochastic_windows


def test_scenario_study_pairs_the_controllers(tmp_path):
    from acship.studies.reproduce.scenario import run_scenario

    facts = run_scenario("case1-cs2act", tmp_path / "sc", ships=2, seed=3, duration=0.4, command="test",
                         overrides=["metrics.t_after=0.2"])
    rows = {(r["controller"], r["world"]): r for r in facts["rows"]}
    assert len(rows) == 8
    # D16: with ideal actuation TDC's own u_TDC is the applied U, so `applied` is the same run: difference 0
    d = rows[("tdc_applied", "ideal")]["d_rmse_pos_after"]
    assert d["mean"] == 0.0 and d["ci_low"] == 0.0 and d["ci_high"] == 0.0
    # under CyberShip II's actuators the paper's demand saturates at every step; ideal never does
    for c in ("tdc", "actdc", "tuned_tdc", "tdc_applied"):
        assert rows[(c, "actuators")]["saturation_after"]["mean"] == 1.0
        assert rows[(c, "ideal")]["saturation_after"]["n"] == 0
    text = (tmp_path / "sc" / "scenario.md").read_text()
    assert "| grid-tuned TDC | CyberShip II's |" in text and "Command: `test`" in text


def test_actuator_reset_ships_rests_only_the_masked_ships():
    from acship.plant.actuators import build_actuator

    act = build_actuator("limits", {"rate_max": [1.0, 1.0, 1.0], "time_constant": [0.2, 0.2, 0.2]})
    act.reset(3, torch.float64, "cpu")
    nu = torch.zeros(3, 3, dtype=torch.float64)
    for k in range(3):
        act.apply(k, torch.full((3, 3), 5.0, dtype=torch.float64), nu, 0.1)
    r_before, x_before = act.r.clone(), act.x.clone()
    act.reset_ships(torch.tensor([True, False, True]), 3, torch.float64, "cpu")
    assert (act.r[[0, 2]] == 0).all() and (act.x[[0, 2]] == 0).all()
    assert torch.equal(act.r[1], r_before[1]) and torch.equal(act.x[1], x_before[1])
    torch.testing.assert_close(r_before[1], torch.full((3,), 0.3, dtype=torch.float64), rtol=0, atol=1e-15)  # 3 h rate


def test_per_ship_sea_is_each_ships_own_one_ship_sea_at_its_own_step():
    from acship.plant.sea import build_sea
    from acship.plant.sea.base import PerShipSea

    params = {"parts": [{"kind": "current", "params": {"speed": 0.05, "speed_sigma": 0.02, "speed_mu": 0.2}},
                        {"kind": "waves", "params": {"Hs": 0.04, "Tp": 1.0, "gain": [30.0, 3.0, 1.0],
                                                     "drift_sigma": [0.01, 0.01, 0.0]}},
                        {"kind": "wind", "params": {"speed": 1.0}}]}
    T, h, dt = 40, 0.02, torch.float64
    seeds, episodes, k = [4, 9, 2], [0, 3, 1], torch.tensor([0, 17, 40])
    batch = PerShipSea(build_sea("composite", params), 3, T, h, dt, "cpu")
    for i in range(3):
        batch.reset_ship(i, seeds[i], episodes[i])
    g = torch.Generator().manual_seed(0)
    eta, nu = torch.randn(3, 3, generator=g, dtype=dt), torch.randn(3, 3, generator=g, dtype=dt)
    f, c = batch.force(k, eta, nu), batch.current(k, eta)
    for i in range(3):
        one = build_sea("composite", params)
        one.reset(1, T, h, seeds[i], episodes[i], dt, "cpu")
        assert torch.equal(f[i], one.force(int(k[i]), eta[i:i + 1], nu[i:i + 1])[0])
        assert torch.equal(c[i], one.current(int(k[i]), eta[i:i + 1])[0])
