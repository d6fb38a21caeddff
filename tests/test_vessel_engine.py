"""The Otter and the supply vessel stepped by the closed-loop engine (acship.engine.step.ClosedLoop).

The engine's runs are checked against the Python Vehicle Simulator's own numbers (tests/fixtures/pvs_vessels.npz,
written by tests/fixtures/make_pvs_fixtures.py from PVS at the commit in its ``meta``), through ``simulate``'s whole
path (config, parts, runner, recorder):

- the supply vessel: PVS's 1000-step run (its thrusters' state from the fixture, their force handed to the
  engine as the controller's demand, ideal actuators, PVS's 0.5 m/s current as ``[sea] kind = "current"``);
- the Otter: PVS's heading-autopilot closed loop (autopilot to 100 deg, 200 N surge force, 0.3 m/s current towards
  -30 deg) run by the engine with the guidance controller, the Otter's propellers as ``actuators.kind = "vessel"``;
- the Otter's LOS waypoint following equals the vessel-level loop (acship.plant.guidance.follow_path, whose
  cross-track error tests/test_guidance.py checks against hand-derived cases) to round-off;
- batch invariance, gradients against central differences, the model-based controllers on the supply vessel,
  the run folder of ``acship simulate`` on the new presets, and bad input (one line, exit 2, nothing written).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import assert_simulate_refuses

from acship.cli import main
from acship.config import load_config, preset_path
from acship.control.base import Controller
from acship.engine.build import build_parts
from acship.engine.runner import Simulation, simulate
from acship.engine.step import ClosedLoop, divergence_bounds
from acship.plant.gnc import body_to_inertial
from acship.plant.guidance import AUTOPILOTS, GUIDANCE, SPEED_CONTROLLERS, WaypointPath, follow_path
from acship.plant.vessels import build_vessel

FIX = np.load(Path(__file__).parent / "fixtures" / "pvs_vessels.npz")
TOL = 1e-12
PLANAR = [0, 1, 5]


def rel_err(a, b) -> float:
    """max |a - b| / max(1, |b|), elementwise."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def cfg_of(text: str, tmp_path, sets=()):
    p = tmp_path / "run.toml"
    p.write_text(text)
    return load_config(p, list(sets))


class Replay(Controller):
    """U_k = R(psi_k) tau_k for a given (T, 3) table of body forces (the demand the engine is handed)."""

    needs_full_actuation = False

    def __init__(self, tau):
        self.tau = tau

    def reset(self, batch, dtype, device, episode=0):
        pass

    def act(self, k, obs, ref):
        return body_to_inertial(obs.eta[:, 2], self.tau[k:k + 1].expand(obs.eta.shape[0], 3)), {}


SUPPLY_FIXTURE = """
name = "supply-pvs"
[vessel]
kind = "supply"
[sim]
dt = 0.1
duration = 100.0
[path]
kind = "line"
params = { speed = 0.0, psi_rate = 0.0 }
[sea]
kind = "current"
params = { speed = 0.5, direction_deg = 20.0 }
"""


def test_supply_engine_run_matches_pvs(tmp_path):
    data, h = FIX["supply_steps_data"], float(FIX["supply_steps_h"])
    V_c, beta_c = FIX["supply_steps_current"]
    assert (h, V_c, round(math.degrees(beta_c), 9)) == (0.1, 0.5, 20.0)
    cfg = cfg_of(SUPPLY_FIXTURE, tmp_path)
    act = build_vessel("supply").actuators
    tau = act.force(torch.as_tensor(data[:, 18:24]))          # the thrusters' force at each PVS step
    res = simulate(cfg, controller=Replay(tau))
    a = res.arrays
    assert a["eta"].shape == (1001, 1, 3)
    assert np.ptp(data[:, 0]) > 100.0                          # a ship that moves: not a still case
    assert rel_err(a["eta"][:, 0], data[:, PLANAR]) < TOL
    assert rel_err(a["nu"][:, 0], data[:, [6, 7, 11]]) < TOL


def otter_config(head: str, sim: str, params: str, tail: str = "") -> str:
    """An Otter run of the guidance controller (its vessel actuators): the run's own lines around the common ones."""
    return (f"{head}\n[vessel]\nkind = \"otter\"\n[sim]\n{sim}\n[path]\nkind = \"line\"\n"
            "params = { speed = 0.0, psi_rate = 0.0 }\n[controller]\nkind = \"guidance\"\nvelocity = \"measured\"\n"
            f"[controller.params]\n{params}\n[actuators]\nkind = \"vessel\"\n{tail}")


OTTER_AUTOPILOT = otter_config(
    'name = "otter-pvs"', "dt = 0.02\nduration = 20.0",
    'guidance = "fixed-heading"\nguidance_params = { heading_deg = 100.0 }\nautopilot_params = { wrap = false }\n'
    'speed_params = { u_d = 0.0, X_0 = 200.0, d_u = 0.0, kp = 0.0, ki = 0.0 }',
    '[sea]\nkind = "current"\nparams = { speed = 0.3, direction_deg = -30.0 }\n')


def test_otter_engine_closed_loop_matches_pvs_autopilot(tmp_path):
    """PVS main.py's Otter case (autopilot to 100 deg, tau_X = 200 N, current 0.3 m/s towards -30 deg, 1000 steps
    of 0.02 s) as an engine run: planar state, shaft-speed commands and the 6-DOF state the plant keeps."""
    data = FIX["otter_autopilot_data"]
    assert float(FIX["otter_autopilot_h"]) == 0.02
    sim = Simulation(cfg_of(OTTER_AUTOPILOT, tmp_path))
    a = sim.run().arrays
    assert rel_err(a["eta"][:, 0], data[:, PLANAR]) < TOL
    assert rel_err(a["nu"][:, 0], data[:, [6, 7, 11]]) < TOL
    assert rel_err(a["n_command"][:, 0], data[:-1, 12:14]) < TOL
    eta6, nu6 = sim.plant.full
    assert np.abs(data[-1, 2:5]).max() > 1e-3                  # heave, roll, pitch move: the 6-DOF state matters
    assert rel_err(torch.cat((eta6, nu6), -1)[0], data[-1, 0:12]) < TOL
    assert abs(data[-1, 5] - math.radians(100.0)) < 0.05


OTTER_LOS = otter_config(
    'name = "otter-los"\nbatch = 3', "dt = 0.05\nduration = 40.0",
    'guidance = "los"\nguidance_params = { lookahead = 8.0 }\nwaypoints = [[0.0, 0.0], [40.0, 0.0], [40.0, 40.0]]\n'
    'radius = 5.0')

STARTS = torch.tensor([[0.0, -6.0, 0.0], [-3.0, 4.0, 0.5], [2.0, 1.0, -0.3]], dtype=torch.float64)


def engine_loop(cfg, eta0, steps=None):
    """The runner's loop over build_parts' parts from the given planar initial states (B, 3): (T+1, B, 3) eta."""
    parts = build_parts(cfg)
    B, h, T = eta0.shape[0], cfg.sim.dt, steps or cfg.steps
    dt, dev = parts.dtype, parts.device
    dist = parts.disturbance(cfg.disturbance, T, h, B, cfg.seed, dt, dev, 0)
    eta, nu = eta0.clone(), torch.zeros_like(eta0)
    parts.controller.reset(B, dt, dev)
    parts.observer.reset(eta, nu)
    for part in (parts.actuator,):
        if part is not None:
            part.reset(B, dt, dev)
    if parts.sea is not None:
        parts.sea.reset(B, T, h, cfg.seed, 0, dt, dev)
    parts.plant.start(eta, nu)
    loop = ClosedLoop(parts.plant, parts.controller, parts.observer, dist, h, divergence_bounds(1e3, 1e3, dt, dev),
                      parts.actuator, parts.sea)
    t = torch.arange(T + 1, dtype=torch.float64) * h
    eta_d, eta_d_dot, eta_d_ddot = parts.path.evaluate(t)
    from acship.control.base import Reference

    alive = torch.ones(B, dtype=torch.bool)
    out = [eta]
    for k in range(T):
        obs, _ = loop.observe(k, eta, nu)
        o = loop.step(k, eta, nu, obs, Reference(eta_d[k:k + 1], eta_d_dot[k:k + 1], eta_d_ddot[k:k + 1]), alive)
        eta, nu, alive = o.eta, o.nu, o.alive
        out.append(eta)
    return torch.stack(out), parts


def test_otter_waypoint_following_equals_the_vessel_level_loop(tmp_path):
    cfg = cfg_of(OTTER_LOS, tmp_path)
    ours, _ = engine_loop(cfg, STARTS)
    v = build_vessel("otter")
    p = cfg.controller.params
    path = WaypointPath(p["waypoints"], 3, p["radius"])
    law = GUIDANCE.get("los")(p["guidance_params"])
    ap, sp = AUTOPILOTS.get("pid-pole-placement")(), SPEED_CONTROLLERS.get("surge-pi")()
    eta6 = torch.zeros(3, 6, dtype=torch.float64)
    eta6[:, PLANAR] = STARTS
    ref = follow_path(v, path, law, ap, sp, eta6, torch.zeros(3, 6, dtype=torch.float64),
                      torch.zeros(3, 2, dtype=torch.float64), cfg.steps, cfg.sim.dt)
    theirs = ref["eta"][:, :, PLANAR]
    assert int(path.index.min()) >= 1                           # every ship has turned at the first waypoint
    assert rel_err(ours, theirs) < 1e-10


def test_ship_i_of_a_batch_equals_ship_i_alone(tmp_path):
    cfg = cfg_of(OTTER_LOS, tmp_path, ["sim.duration=10.0"])
    batch, _ = engine_loop(cfg, STARTS)
    for i in range(3):
        alone, _ = engine_loop(cfg, STARTS[i:i + 1])
        assert torch.equal(alone[:, 0], batch[:, i])
    cfg = load_config(preset_path("supply_dp_limits"), ["sim.duration=20.0"])
    starts = torch.tensor([[10.0, 10.0, 0.17], [-5.0, 3.0, -0.1]], dtype=torch.float64)
    batch, _ = engine_loop(cfg, starts)
    for i in range(2):
        alone, _ = engine_loop(cfg, starts[i:i + 1])
        assert torch.equal(alone[:, 0], batch[:, i])


@pytest.mark.parametrize("preset, steps", [("supply_dp_limits", 30), ("otter_waypoints", 40)])
def test_the_loop_is_differentiable(preset, steps):
    """d x_T / d x_0 by autograd through the engine's steps against a central difference."""
    cfg = load_config(preset_path(preset), ["batch=1"])
    start = torch.tensor([[1.0, -2.0, 0.1]], dtype=torch.float64)

    def final(x0):
        e0 = start.clone()
        e0[0, 0] = x0
        out, _ = engine_loop(cfg, e0, steps)
        return out[-1, 0, 0] + out[-1, 0, 1]

    x0 = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
    e0 = torch.cat((x0.reshape(1, 1), start[:, 1:]), -1)
    out, _ = engine_loop(cfg, e0, steps)
    (g,) = torch.autograd.grad(out[-1, 0, 0] + out[-1, 0, 1], x0)
    d = 1e-5
    fd = (final(1.0 + d) - final(1.0 - d)) / (2 * d)
    assert torch.isfinite(g) and abs(float(g)) > 1e-3
    assert abs(float(g) - float(fd)) < 1e-5 * max(1.0, abs(float(fd)))


def test_supply_dp_holds_station_and_limits_cut_the_demand():
    for name in ("supply_dp", "supply_dp_limits"):
        res = simulate(load_config(preset_path(name), ["sim.duration=150.0"]))
        eta = res.arrays["eta"]
        assert np.abs(eta[0, 0, :2]).min() == 10.0
        assert np.abs(eta[-1, :, :2]).max() < 0.1 and np.abs(eta[-1, :, 2]).max() < 1e-3
    tau = res.arrays["tau_applied"]
    assert np.abs(tau[:, :, 1]).max() <= 8.0e5 * (1 + 1e-12)     # the sway bound of the thrusters
    assert res.arrays["saturated"][:10].all() and res.per_ship["saturation_all"][0] > 0


SCALED = {   # gains for the supply vessel's scale, w_n = 0.1 rad/s, zeta = 1 (docs/VESSELS.md)
    "pid": {"kp": [6.76e4, 1.13e5, 4.45e7], "ki": [676.0, 1130.0, 4.45e5], "kd": [1.352e6, 2.26e6, 8.9e8],
            "mff": [6.76e6, 1.13e7, 4.45e9]},
    "backstepping": {"lam": [0.1, 0.1, 0.1], "kp": [6.76e4, 1.13e5, 4.45e7], "kd": [6.76e5, 1.13e6, 4.45e8]},
    "adrc": {"w_c": [0.1, 0.1, 0.1], "w_o": [0.5, 0.5, 0.5]},
    "stsmc": {"lam": [0.1, 0.1, 0.1], "k1": [0.05, 0.05, 0.05], "k2": [1e-4, 1e-4, 1e-4]},
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(SCALED))
def test_model_based_controllers_hold_the_supply_vessel(kind):
    """Each controller with its model from the vessel (acship.plant.vessels.plant.nominal_params) and gains at the
    vessel's scale brings the ship from 10 m, 10 m, 10 deg off to within 1 m and 2 deg of the set point in 150 s,
    against the current of the preset."""
    sets = ["batch=1", "sim.duration=150.0", f'controller.kind="{kind}"',
            "controller.params=" + repr(SCALED[kind]).replace("'", "").replace(":", " =")]
    res = simulate(load_config(preset_path("supply_dp"), sets))
    eta = res.arrays["eta"]
    assert np.isfinite(eta).all()
    assert np.abs(eta[-1, 0, :2]).max() < 1.0 and abs(eta[-1, 0, 2]) < math.radians(2.0)


def test_nominal_model_is_the_supply_vessels():
    from acship.plant.vessels.plant import nominal_params

    v = build_vessel("supply")
    p = nominal_params(v)
    assert torch.equal(p.M, v.mass_matrix)
    nu = torch.tensor([[0.3, -0.2, 0.01]], dtype=torch.float64)
    from acship.plant.cybership2 import damping_times

    assert torch.allclose(damping_times(p.damping, nu), nu @ v.D.T, rtol=1e-14, atol=0)


@pytest.mark.parametrize("preset", ["supply_dp", "supply_dp_limits", "otter_waypoints"])
def test_simulate_writes_the_run_folder(tmp_path, preset):
    out = tmp_path / "run"
    assert main(["simulate", str(preset_path(preset)), "--out", str(out), "--set", "sim.duration=1.0",
                 "--no-progress"]) == 0
    for f in ("config.toml", "metrics.json", "trajectory.npz"):
        assert (out / f).is_file(), f
    z = np.load(out / "trajectory.npz")
    assert z["eta"].shape[-1] == 3 and np.isfinite(z["eta"]).all()


BAD = [
    ("otter_waypoints", ['controller.kind="tdc"', "controller.params={}"], r"vessel\.kind: 'otter' is underactuated"),
    ("otter_waypoints", ['controller.kind="actdc"', "controller.params={}"], r"controller 'actdc' needs a fully"),
    ("supply_dp", ['actuators.kind="cybership2"'], r"^actuators\.kind: 'cybership2' is CyberShip II's"),
    ("supply_dp", ['engine="fused"'], r"^engine: 'fused' is not possible here \(vessel\.kind = 'supply'"),
    ("supply_dp", ['sea.kind="waves"', "sea.params={Hs=1.0, Tp=8.0}"],
     r"^sea\.params\.gain: all zero with Hs = 1\.0 > 0 on vessel\.kind = 'supply'"),
    ("supply_dp", ["disturbance.deterministic_windows=[[0.0, 5.0]]"], r"^disturbance\.deterministic_windows: "),
    ("supply_dp", ['estimator.kind="ekf"', "sensors.enabled=true"], r"^estimator\.kind: 'ekf' models CyberShip II"),
    ("supply_dp", ["vessel.params={mass = -1.0}"], r"^vessel\.params\.mass: "),
    ("supply_dp", ["vessel.params={hull = 1.0}"], r"vessel\.params\.hull"),
    ("case1_tdc", ['actuators.kind="vessel"'], r"^actuators\.kind: 'vessel' drives a vessel's own"),
    ("otter_waypoints", ['controller.params.guidance="pid"'], r"^controller\.params\.guidance: 'pid' is not"),
    ("otter_waypoints", ["controller.params.waypoints=[[0.0, 0.0]]"], r"^controller\.params\.waypoints: expected"),
    ("otter_waypoints", ["controller.params.guidance_params={lookahead = 0.0}"],
     r"^controller\.params\.guidance_params\.lookahead: "),
]


@pytest.mark.parametrize("preset, sets, pattern", BAD, ids=[b[2][:40] for b in BAD])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, preset, sets, pattern):
    assert_simulate_refuses(preset, sets, pattern, tmp_path, capsys)


@pytest.mark.slow
def test_otter_preset_follows_the_waypoints():
    """otter_waypoints: both ships pass the last waypoint; the controller's cross-track metrics equal those
    recomputed from the recorded y_e; on the last leg, 20 s after reaching it, |y_e| stays below 1 m (ILOS
    removes the current's offset, tests/test_guidance.py)."""
    cfg = load_config(preset_path("otter_waypoints"))
    res = simulate(cfg)
    a, m = res.arrays, res.per_ship
    assert (m["waypoints_done"] == 1.0).all()
    y = a["y_e"][:cfg.steps]                                                     # the control steps' samples
    assert np.isfinite(y).all()
    assert np.allclose(m["cross_track_rms"], np.sqrt(np.mean(y ** 2, axis=0)), rtol=1e-12)
    assert np.allclose(m["cross_track_max"], np.abs(y).max(0), rtol=0, atol=0)
    last = y.shape[0] - np.argmax(a["leg"][:y.shape[0]] == 3, axis=0)          # steps on the last leg
    for b in range(y.shape[1]):
        on_last = y[-(last[b] - 400):, b]                                        # 400 steps = 20 s at h = 0.05
        assert np.abs(on_last).max() < 1.0


def test_a_diverged_otter_is_frozen_whole():
    """A ship beyond sim.velocity_bound (here u > 1 m/s) is frozen at its last state: the planar state the runner
    keeps and the 6-DOF state of the plant stay at the step before it crossed."""
    cfg = load_config(preset_path("otter_waypoints"), ["sim.duration=8.0", "sim.velocity_bound=1.0", "batch=1"])
    sim = Simulation(cfg)
    res = sim.run()
    k = int(res.arrays["diverged_step"][0])
    assert 0 < k < cfg.steps
    eta6, nu6 = sim.plant.full
    assert np.array_equal(eta6[0, PLANAR].numpy(), res.arrays["eta"][k - 1, 0])
    assert abs(float(nu6[0, 0])) <= 1.0 and np.isfinite(eta6.numpy()).all()
