"""The sea on the supply vessel and the Otter: Blendermann's wind coefficients against MSS, per-vessel wind
geometry, wind forces by hand, the sea force through a 6-DOF vessel, a supply-vessel run in a composite sea
(its recorded sea fields recomputed by hand), batch invariance, the ``supply_sea`` preset and bad input.

The MSS values (tests/fixtures/mss_blendermann94.json, mss_isherwood72.json) were written by
tests/fixtures/make_mss_blendermann94.m and make_mss_isherwood72.m, running MSS's
``LIBRARY/environment/blendermann94.m`` and ``isherwood72.m`` (commit in the fixture) in GNU Octave."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import assert_simulate_refuses

from acship.cli import main
from acship.config import ConfigError, load_config, preset_path
from acship.engine.build import build_parts
from acship.engine.runner import simulate
from acship.plant.sea import build_sea
from acship.plant.sea.wind import (
    BLENDERMANN,
    VESSEL_WIND,
    blendermann_coefficients,
    blendermann_force,
    isherwood_coefficients,
    isherwood_force,
)
from acship.plant.vessels import build_vessel
from acship.plant.vessels.plant import VesselPlant

D = torch.float64
MSS = json.loads((Path(__file__).parent / "fixtures" / "mss_blendermann94.json").read_text())
ISH = json.loads((Path(__file__).parent / "fixtures" / "mss_isherwood72.json").read_text())
#: MSS's vessel_no (1-17) -> the type names of acship.plant.sea.wind.BLENDERMANN, in MSS's order
TYPES = list(BLENDERMANN)
NAMED = {"research_vessel_exWindForce": "research_vessel", "offshore_supply_vessel": "offshore_supply_vessel",
         "car_carrier": "car_carrier", "drilling_vessel": "drilling_vessel", "tanker_in_ballast": "tanker_in_ballast",
         "speed_boat": "speed_boat"}


def _relative(gamma: torch.Tensor, V: float):
    """nu with u = V cos g, v = -V sin g and no wind: u_rw = u, v_rw = v, gamma_rw = -atan2(v, u) = g."""
    nu = torch.stack((V * torch.cos(gamma), -V * torch.sin(gamma), torch.zeros_like(gamma)), -1)
    z = torch.zeros_like(gamma)
    return nu, z, z, z


def _err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def test_fixture_names_mss_and_every_vessel_type():
    assert MSS["source"].startswith("cybergalactic/MSS") and MSS["commit"].startswith("736a3d1")
    assert len(TYPES) == 17 and TYPES[10] == "offshore_supply_vessel" and TYPES[13] == "speed_boat"
    assert {c["vessel_no"] for c in MSS["cases"]} == set(range(1, 18))
    for c in MSS["cases"]:
        if c["name"] in NAMED:
            assert TYPES[c["vessel_no"] - 1] == NAMED[c["name"]]


@pytest.mark.parametrize("case", MSS["cases"], ids=[c["name"] for c in MSS["cases"]])
def test_blendermann_matches_mss(case):
    """C_X, C_Y, C_K, C_N and (X, Y, N) at 25 angles in [0, pi] and two speeds equal MSS's to round-off (rho_a =
    1.224, MSS's); the force through the relative wind of a moving ship in calm air."""
    g = torch.tensor(MSS["gamma_r"], dtype=D)
    vt = TYPES[case["vessel_no"] - 1]
    geo = dict(A_Fw=case["AFw"], A_Lw=case["ALw"], s_H=case["sH"], s_L=case["sL"], L_oa=case["Loa"])
    CX, CY, CK, CN = blendermann_coefficients(g, vt, **geo)
    for run in case["runs"]:
        for name, ours in (("CX", CX), ("CY", CY), ("CK", CK), ("CN", CN)):
            assert _err(ours, run[name]) < 1e-14, name
        tau = blendermann_force(*_relative(g, run["V_r"]), rho_a=MSS["rho_a"], vessel_type=vt, **geo)
        for i, name in enumerate("XYN"):
            assert np.max(np.abs(tau[:, i].numpy() - run[name])) <= 1e-13 * max(1.0, np.max(np.abs(run[name]))), name


def test_blendermann_negative_angles_are_the_mirror():
    """At -gamma: C_X even, C_Y and C_K odd (MSS's formula is already so), C_N odd: -C_N(gamma) of MSS (the yaw
    lever arm in |gamma|; the symmetric ship's)."""
    g = torch.tensor(MSS["gamma_r"], dtype=D)
    for case in MSS["cases"][:6]:
        vt = TYPES[case["vessel_no"] - 1]
        run = case["runs"][1]
        CX, CY, CK, CN = blendermann_coefficients(-g, vt, case["AFw"], case["ALw"], case["sH"], case["sL"],
                                                  case["Loa"])
        assert _err(CX, run["CX"]) < 1e-14 and _err(CY, -np.array(run["CY"])) < 1e-14
        assert _err(CK, -np.array(run["CK"])) < 1e-14 and _err(CN, -np.array(run["CN"])) < 1e-14


@pytest.mark.parametrize("case", ISH["cases"], ids=[c["name"] for c in ISH["cases"]])
def test_isherwood_matches_mss(case):
    """C_X, C_Y, C_N and (X, Y, N) at 25 angles on MSS's 7.5 deg grid, 3 angles between Isherwood's 10 deg table
    points and 23 negative angles, two speeds, against MSS (which returns C_Y, C_N for |gamma| and puts
    sign(gamma) into Y and N)."""
    assert ISH["source"].startswith("cybergalactic/MSS") and ISH["commit"].startswith("736a3d1")
    g = torch.tensor(ISH["gamma_r"], dtype=D)
    sgn = np.sign(ISH["gamma_r"])
    geo = dict(A_Fw=case["AFw"], A_Lw=case["ALw"], L_oa=case["Loa"], beam=case["B"], A_SS=case["A_SS"],
               perimeter=case["S"], centroid_bow=case["C"], masts=case["M"])
    CX, CY, CN = isherwood_coefficients(g, **geo)
    for run in case["runs"]:
        assert _err(CX, run["CX"]) < 1e-14
        assert _err(CY, np.array(run["CY"]) * sgn) < 1e-14 and _err(CN, np.array(run["CN"]) * sgn) < 1e-14
        tau = isherwood_force(*_relative(g, run["V_r"]), rho_a=ISH["rho_a"], **geo)
        for i, name in enumerate("XYN"):
            assert np.max(np.abs(tau[:, i].numpy() - run[name])) <= 1e-13 * max(1.0, np.max(np.abs(run[name]))), name


def test_default_geometry_per_vessel():
    """CyberShip II's areas are today's (0.029, 0.1255, 1.255) with Fossen's coefficients; the supply vessel and
    the Otter take theirs from VESSEL_WIND; a value given in sea.params wins."""
    cs2 = build_sea("wind", {"speed": 1.0}).params
    assert (cs2.A_Fw, cs2.A_Lw, cs2.L_oa, cs2.coefficients) == (0.029, 0.1255, 1.255, "fossen")
    for vessel in ("supply", "otter"):
        p = build_sea("wind", {"speed": 1.0}, vessel=vessel).params
        g = VESSEL_WIND[vessel]
        assert (p.A_Fw, p.A_Lw, p.L_oa, p.s_H, p.s_L, p.vessel_type) == (g.A_Fw, g.A_Lw, g.L_oa, g.s_H, g.s_L,
                                                                         g.vessel_type)
        assert (p.beam, p.A_SS, p.perimeter, p.centroid_bow, p.masts) == (g.beam, g.A_SS, g.perimeter,
                                                                          g.centroid_bow, g.masts)
    assert VESSEL_WIND["supply"].vessel_type == "offshore_supply_vessel"
    p = build_sea("wind", {"A_Fw": 100.0, "vessel_type": "tender"}, vessel="supply").params
    assert (p.A_Fw, p.A_Lw, p.vessel_type) == (100.0, 342.9, "tender")
    # a composite's wind part on the supply vessel, and its one-ship copy (the Gymnasium batch's), too
    comp = build_sea("composite", {"parts": [{"kind": "wind", "params": {"speed": 1.0}}]}, vessel="supply")
    assert comp.models[0].params.A_Lw == 342.9 and comp.fresh().models[0].params.A_Lw == 342.9


def _wind_cfg(vessel_preset: str, tmp_path, coefficients: str, V: float, direction: float):
    sets = ['sea.kind="wind"', f'sea.params={{speed={V}, direction_deg={direction}, gusts=false, '
                               f'coefficients="{coefficients}"}}', "batch=1"]
    return load_config(preset_path(vessel_preset), sets)


def _force(cfg, psi=0.0):
    parts = build_parts(cfg)
    parts.sea.reset(1, 3, cfg.sim.dt, cfg.seed, 0, D, "cpu")
    eta = torch.tensor([[0.0, 0.0, psi]], dtype=D)
    return parts.sea.force(1, eta, torch.zeros(1, 3, dtype=D))[0].tolist()


def test_wind_on_the_supply_vessel_by_hand(tmp_path):
    """V = 10 m/s, rho_a = 1.226 (the model's default): q = 0.5 * 1.226 * 100 = 61.3 Pa; A_Fw = 212.0 m^2,
    A_Lw = 342.9 m^2, L_oa = 76.2 m, s_L = 15.875 m (VESSEL_WIND), the ship at rest heading north.

    Fossen (c_x 0.70, c_y 0.825, c_n 0.125):
      head (towards 180 deg, gamma = 0):        X = -0.7 q A_Fw = -9097.12 N, Y = N = 0;
      beam (towards 90 deg, gamma = pi/2):      Y = 0.825 q A_Lw = 17341.5... N, X = 0, N = 0 (sin pi);
      quartering (towards 135 deg, gamma = pi/4): X = -0.7 q cos(pi/4) A_Fw, Y = 0.825 q sin(pi/4) A_Lw,
                                                N = 0.125 q A_Lw L_oa.
    Blendermann, offshore supply vessel (C_Dt 0.90, C_Dl,AF 0.55 bow / 0.80 stern, delta 0.55):
      head: den = 1, X = -0.55 q A_Fw;  beam: den = 1, Y = 0.90 q A_Lw, N = (s_L / L_oa) 0.90 q A_Lw L_oa;
      from astern quartering (towards 45 deg, gamma = 3 pi / 4): C_Dl = 0.80 A_Fw / A_Lw,
      den = 1 - 0.275 (1 - C_Dl / 0.90), X = 0.80 cos(pi/4) / den q A_Fw, Y = 0.90 sin(pi/4) / den q A_Lw,
      N = (s_L / L_oa - 0.18 pi / 4) C_Y q A_Lw L_oa."""
    q, AF, AL, L, sL = 61.3, 212.0, 342.9, 76.2, 15.875
    r = math.sqrt(0.5)
    fossen = {180.0: [-0.7 * q * AF, 0.0, 0.0], 90.0: [0.0, 0.825 * q * AL, 0.0],
              135.0: [-0.7 * q * r * AF, 0.825 * q * r * AL, 0.125 * q * AL * L]}
    CDl = 0.80 * AF / AL
    den = 1.0 - 0.275 * (1.0 - CDl / 0.90)
    CY = 0.90 * r / den
    blend = {180.0: [-0.55 * q * AF, 0.0, 0.0], 90.0: [0.0, 0.90 * q * AL, sL / L * 0.90 * q * AL * L],
             45.0: [0.80 * r / den * q * AF, CY * q * AL, (sL / L - 0.18 * math.pi / 4) * CY * q * AL * L]}
    # Isherwood, beam wind (gamma = pi/2, his 90 deg row): B = 17.67 m, S = 100.2 m, C = 22.225 m, M = 1
    #   C_X = -(0.355 - 0.247 S / L + 0.018 M), C_Y = 0.889 + 0.138 (2 A_Fw / B^2) - 0.66 C / L,
    #   C_N = 0.2627 - 0.508 C / L
    B, S, C = 17.67, 100.2, 22.225
    ish = {90.0: [-(0.355 - 0.247 * S / L + 0.018) * q * AF, (0.889 + 0.138 * 2 * AF / B ** 2 - 0.66 * C / L) * q * AL,
                  (0.2627 - 0.508 * C / L) * q * AL * L]}
    for coef, table in (("fossen", fossen), ("blendermann", blend), ("isherwood", ish)):
        for direction, want in table.items():
            got = _force(_wind_cfg("supply_dp", tmp_path, coef, 10.0, direction))
            assert np.max(np.abs(np.array(got) - want)) <= 1e-11 * np.max(np.abs(want)), (coef, direction, got, want)


def test_wind_on_the_otter_by_hand(tmp_path):
    """V = 5 m/s: q = 0.5 * 1.226 * 25 = 15.325 Pa; the Otter's estimate A_Fw = 0.324 m^2, A_Lw = 0.60 m^2,
    L_oa = 2.0 m.  Fossen: head X = -0.7 q A_Fw = -3.475710 N; beam Y = 0.825 q A_Lw = 7.585875 N; quartering
    (towards 135 deg) N = 0.125 q A_Lw L_oa = 2.29875 N m.  The ship heading east (psi = pi/2) with the wind
    towards 270 deg is a head wind again."""
    q, AF, AL, L = 15.325, 0.324, 0.60, 2.0
    r = math.sqrt(0.5)
    cases = {180.0: [-0.7 * q * AF, 0.0, 0.0], 90.0: [0.0, 0.825 * q * AL, 0.0],
             135.0: [-0.7 * q * r * AF, 0.825 * q * r * AL, 0.125 * q * AL * L]}
    for direction, want in cases.items():
        got = _force(_wind_cfg("otter_waypoints", tmp_path, "fossen", 5.0, direction))
        assert np.max(np.abs(np.array(got) - want)) <= 1e-12, (direction, got, want)
    got = _force(_wind_cfg("otter_waypoints", tmp_path, "fossen", 5.0, 270.0), psi=math.pi / 2)
    assert np.max(np.abs(np.array(got) - cases[180.0])) <= 1e-12


def test_the_otter_takes_the_planar_sea_force_in_surge_sway_yaw():
    """VesselPlant hands the 6-DOF Otter the sea's (X, Y, N) as (X, Y, 0, 0, 0, N) (embed_force): one step with
    tau_body equals the vessel's own step with the 6-vector."""
    v = build_vessel("otter")
    plant = VesselPlant(v)
    g = torch.Generator().manual_seed(3)
    eta, nu = torch.randn(2, 3, generator=g, dtype=D), 0.3 * torch.randn(2, 3, generator=g, dtype=D)
    tau3 = 20.0 * torch.randn(2, 3, generator=g, dtype=D)
    plant.start(eta, nu)
    e1, n1 = plant.step(eta, nu, torch.zeros(2, 3, dtype=D), None, 0.05, tau_body=tau3)
    tau6 = torch.zeros(2, 6, dtype=D)
    tau6[:, 0], tau6[:, 1], tau6[:, 5] = tau3[:, 0], tau3[:, 1], tau3[:, 2]
    eta6, nu6 = torch.zeros(2, 6, dtype=D), torch.zeros(2, 6, dtype=D)
    eta6[:, (0, 1, 5)], nu6[:, (0, 1, 5)] = eta, nu
    f6 = v.step(eta6, nu6, tau6, 0.05)
    assert torch.equal(e1, f6[0][:, (0, 1, 5)]) and torch.equal(n1, f6[1][:, (0, 1, 5)])


SEA = ['sea.kind="composite"',
       'sea.params={parts=[{kind="current", params={speed=0.5, direction_deg=200.0}}, '
       '{kind="wind", params={speed=12.0, direction_deg=200.0, coefficients="blendermann"}}, '
       '{kind="waves", params={Hs=2.5, Tp=8.0, gain=[1.2e5, 4.0e4, 2.0e5], drift_mean=[-2.0e4, 5.0e3, 0.0], '
       'drift_sigma=[800.0, 300.0, 0.0], drift_time=200.0}}]}']


def _hand_wind(nu, psi, V, beta, vt="offshore_supply_vessel", rho=1.226):
    """Blendermann's force in numpy, written out again from Fossen 2021 Sec. 10.1 (docs/SEA.md)."""
    CDt, bow, stern, delta, _ = BLENDERMANN[vt]
    g = VESSEL_WIND["supply"]
    u_rw, v_rw = nu[..., 0] - V * np.cos(beta - psi), nu[..., 1] - V * np.sin(beta - psi)
    gam = -np.arctan2(v_rw, u_rw)
    q = 0.5 * rho * (u_rw ** 2 + v_rw ** 2)
    CDlAF = np.where(np.abs(gam) <= np.pi / 2, bow, stern)
    den = 1 - 0.5 * delta * (1 - CDlAF * g.A_Fw / g.A_Lw / CDt) * np.sin(2 * gam) ** 2
    CY = CDt * np.sin(gam) / den
    return np.stack((-q * CDlAF * np.cos(gam) / den * g.A_Fw, q * CY * g.A_Lw,
                     q * (g.s_L / g.L_oa - 0.18 * (np.abs(gam) - np.pi / 2)) * CY * g.A_Lw * g.L_oa), -1)


def test_supply_vessel_in_a_composite_sea_records_its_sea():
    """supply_dp_limits with current, wind (Blendermann, gusts) and waves from 200 deg, 30 s, 3 ships: the
    recorded tau_env equals the hand-written wind force at the recorded (nu, psi, wind speed) plus gain times the
    recorded wave elevation plus the recorded drift; the current is 0.5 m/s towards 200 deg, in BODY
    R(psi)^T V_c^n; the ships hold station (finite, within 15 m); and ship i of the batch of 3 equals ship i of
    the batch of i + 1 (every sea number drawn per ship)."""
    cfg = load_config(preset_path("supply_dp_limits"), SEA + ["sim.duration=30.0", "batch=3"])
    a = simulate(cfg).arrays
    T = a["tau_env"].shape[0]
    eta, nu, V = a["eta"][:T], a["nu"][:T], a["wind_speed"]
    beta = math.radians(200.0)
    wind = _hand_wind(nu, eta[..., 2], V, beta)
    want = wind + a["wave_elevation"] * np.array([1.2e5, 4.0e4, 2.0e5]) + a["wave_drift"]
    assert np.max(np.abs(a["tau_env"] - want)) <= 1e-9 * np.max(np.abs(want))
    assert np.all(a["current_speed"] == 0.5) and np.allclose(a["current_direction"], beta, rtol=0, atol=0)
    psi = eta[..., 2]
    body = np.stack((0.5 * np.cos(beta - psi), 0.5 * np.sin(beta - psi)), -1)
    assert np.max(np.abs(a["current_body"][..., :2] - body)) <= 1e-15 and np.all(a["current_body"][..., 2] == 0)
    assert np.std(V) > 0.1 and abs(np.mean(V) - 12.0) < 1.5                     # gusts on a 12 m/s mean
    assert np.isfinite(a["eta"]).all() and np.abs(a["eta"][..., :2]).max() < 15.0
    assert not np.array_equal(a["wave_elevation"][:, 0], a["wave_elevation"][:, 1])
    for b in (1, 2):
        small = simulate(load_config(preset_path("supply_dp_limits"), SEA + ["sim.duration=30.0", f"batch={b}"]))
        for k in ("eta", "nu", "tau_env", "wave_elevation", "wind_speed"):
            assert np.array_equal(small.arrays[k], a[k][:, :b]), k


def test_otter_in_a_composite_sea_runs(tmp_path):
    """otter_waypoints with wind, waves (the Otter's gains given) and current: the run is finite and the recorded
    wind part is Fossen's force at the Otter's geometry."""
    sets = ['sea.kind="composite"',
            'sea.params={parts=[{kind="current", params={speed=0.2, direction_deg=90.0}}, '
            '{kind="wind", params={speed=6.0, direction_deg=90.0, gusts=false}}, '
            '{kind="waves", params={Hs=0.3, Tp=3.0, gain=[20.0, 20.0, 5.0]}}]}', "sim.duration=5.0", "batch=2"]
    a = simulate(load_config(preset_path("otter_waypoints"), sets)).arrays
    T = a["tau_env"].shape[0]
    nu, psi = a["nu"][:T], a["eta"][:T, :, 2]
    g = VESSEL_WIND["otter"]
    u_rw, v_rw = nu[..., 0] - 6.0 * np.cos(np.pi / 2 - psi), nu[..., 1] - 6.0 * np.sin(np.pi / 2 - psi)
    gam, q = -np.arctan2(v_rw, u_rw), 0.5 * 1.226 * (u_rw ** 2 + v_rw ** 2)
    wind = np.stack((-0.7 * q * np.cos(gam) * g.A_Fw, 0.825 * q * np.sin(gam) * g.A_Lw,
                     0.125 * q * np.sin(2 * gam) * g.A_Lw * g.L_oa), -1)
    want = wind + a["wave_elevation"] * np.array([20.0, 20.0, 5.0]) + a["wave_drift"]
    assert np.max(np.abs(a["tau_env"] - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))
    assert np.isfinite(a["eta"]).all() and np.abs(a["wave_elevation"]).max() > 0


def test_supply_sea_preset_simulates(tmp_path):
    """acship simulate on supply_sea (60 s): the run folder is written and the vessel holds its set point within
    the 10 m it starts off by."""
    out = tmp_path / "run"
    assert main(["simulate", str(preset_path("supply_sea")), "--out", str(out), "--set", "sim.duration=60.0",
                 "--no-progress"]) == 0
    z = np.load(out / "trajectory.npz")
    assert {"tau_env", "wind_speed", "wave_elevation", "current_speed"} <= set(z.files)
    assert np.isfinite(z["eta"]).all() and np.abs(z["eta"][-1, :, :2]).max() < 10.0
    cfg = load_config(preset_path("supply_sea"))
    assert cfg.vessel.kind == "supply" and cfg.sea.kind == "composite"


BAD = [
    (['sea.kind="wind"', 'sea.params={coefficients="ittc"}'],
     r"^sea\.params\.coefficients: 'ittc' is not allowed; allowed values: 'fossen', 'blendermann', 'isherwood'$"),
    (['sea.kind="wind"', "sea.params={A_Fw=-1.0}"],
     r"^sea\.params\.A_Fw: -1\.0 is out of range; allowed \[0\.0, inf\]"),
    (['sea.kind="wind"', 'sea.params={coefficients="blendermann", vessel_type="yacht"}'],
     r"^sea\.params\.vessel_type: 'yacht' is not allowed; allowed values: 'car_carrier', .*'tender'$"),
    (['sea.kind="composite"', 'sea.params={parts=[{kind="wind", params={A_Lw=-2.0}}]}'],
     r"^sea\.params\.parts\[0\]\.params\.A_Lw: -2\.0 is out of range"),
    (['sea.kind="wind"', 'sea.params={coefficients="blendermann", A_Lw=0.0}'],
     r"^sea\.params\.A_Lw: 0\.0 is out of range for coefficients = 'blendermann'"),
    (['sea.kind="wind"', 'sea.params={coefficients="isherwood", beam=0.0}'],
     r"^sea\.params\.beam: 0\.0 is out of range; allowed \(0\.0, inf\]"),
    (['sea.kind="composite"', 'sea.params={parts=[{kind="waves", params={Hs=2.0, Tp=8.0}}]}'],
     r"^sea\.params\.parts\[0\]\.params\.gain: all zero with Hs = 2\.0 > 0 on vessel\.kind = 'supply'"),
]


@pytest.mark.parametrize("sets, pattern", BAD, ids=[b[1][:40] for b in BAD])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, sets, pattern):
    assert_simulate_refuses("supply_dp", sets, pattern, tmp_path, capsys)


def test_waves_without_gains_stay_allowed_on_cybership2():
    """On CyberShip II a wave model with zero gains is today's (no force, the elevation recorded)."""
    cfg = load_config(preset_path("case1_tdc"), ['sea.kind="waves"', "sea.params={Hs=0.04, Tp=1.0}"])
    assert cfg.sea.kind == "waves"


def test_per_ship_sea_keeps_the_vessel_geometry():
    """PerShipSea (the Gymnasium batch) rebuilds each ship's sea as a one-ship model (``fresh``): on the supply
    vessel its wind keeps the supply vessel's areas, and ship i's force equals a one-ship model's with ship i's
    seed and episode."""
    from acship.plant.sea.base import PerShipSea

    params = {"parts": [{"kind": "wind", "params": {"speed": 12.0, "coefficients": "blendermann"}},
                        {"kind": "waves", "params": {"Hs": 2.0, "Tp": 8.0, "gain": [1e5, 1e4, 1e5]}}]}
    batch = PerShipSea(build_sea("composite", params, vessel="supply"), 3, 40, 0.1, D, "cpu")
    for i in range(3):
        batch.reset_ship(i, 5 + i, 2)
    g = torch.Generator().manual_seed(1)
    eta, nu = torch.randn(3, 3, generator=g, dtype=D), torch.randn(3, 3, generator=g, dtype=D)
    k = torch.tensor([0, 7, 39])
    tau = batch.force(k, eta, nu)
    for i in range(3):
        one = build_sea("composite", params, vessel="supply")
        one.reset(1, 40, 0.1, 5 + i, 2, D, "cpu")
        assert torch.equal(tau[i], one.force(int(k[i]), eta[i:i + 1], nu[i:i + 1])[0])
    cs2 = build_sea("composite", params)
    cs2.reset(1, 40, 0.1, 5, 2, D, "cpu")
    assert not torch.equal(tau[0], cs2.force(0, eta[:1], nu[:1])[0])       # CyberShip II's areas differ


def test_gymnasium_batch_on_the_supply_vessel_in_supply_sea_equals_simulate():
    """Residual mode, a = 0: ship i of a 2-ship vector env on supply_sea (seed 4 + i) follows the runner's TDC
    run of the same config with seed 4 + i (docs/RL.md's check, here with wind, waves and current)."""
    gym = pytest.importorskip("gymnasium")
    from acship.engine.runner import Simulation
    from acship.rl import ENV_ID

    n = 60
    sets = [f"sim.duration={n * 0.1}", "batch=1", "metrics.t_after=0.0"]
    cfg = load_config(preset_path("supply_sea"), sets, seed=4)
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", config=cfg, mode="residual",
                        tde_recursion=cfg.controller.tde_recursion, scale_force=1.0e6, gain="mbar",
                        action_scale=0.005, action_scale_direct=5.0e5)
    _, info = venv.reset(seed=4)
    etas = [info["eta"]]
    for _ in range(n):
        *_, info = venv.step(np.zeros((2, 3), np.float32))
        etas.append(info["eta"])
    etas = np.array(etas)
    for i in range(2):
        want = Simulation(load_config(preset_path("supply_sea"), sets, seed=4 + i)).run().arrays["eta"][:, 0]
        np.testing.assert_allclose(etas[:, i], want, rtol=0, atol=1e-9)
    assert np.abs(etas[:, 1] - etas[:, 0]).max() > 1e-6                 # the ships' seas differ


def test_froude_scale_for_a_vessel():
    """lam = L_full / L_oa: 76.2 / 1.255 = 60.71713147 for CyberShip II; 1 for the supply vessel at its own 76.2 m;
    2 / 2 for the Otter."""
    from acship.plant.sea.wind import froude_scale

    assert froude_scale(76.2, "cybership2").lam == pytest.approx(60.71713147410359, rel=1e-14)
    assert froude_scale(76.2, "supply").lam == 1.0 and froude_scale(2.0, "otter").lam == 1.0
    with pytest.raises(ConfigError, match=r"^vessel\.kind: vessel\.kind = 'raft' declares no wind geometry"):
        froude_scale(10.0, "raft")
