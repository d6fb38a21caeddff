"""Vessels against the Python Vehicle Simulator's own numbers, to round-off (float64).

The fixture tests/fixtures/pvs_vessels.npz was written by tests/fixtures/make_pvs_fixtures.py running
PVS (https://github.com/cybergalactic/PythonVehicleSimulator, commit in the fixture's ``meta``): the
derivative its ``dynamics`` computes at 20 random states and inputs, and 1000-step runs of its
``mainLoop.simulate`` under its own integrator.  All ships of a sample set go through one batched call.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from acship.errors import ConfigError
from acship.plant import cybership2 as cs2
from acship.plant.gnc import body_to_inertial
from acship.plant.vessels import VESSELS, build_vessel, current_in_body, require_full_actuation, step_actuated

FIX = np.load(Path(__file__).parent / "fixtures" / "pvs_vessels.npz")
TOL = 1e-12


def t(x):
    return torch.as_tensor(np.asarray(x), dtype=torch.float64)


def rel_err(a, b) -> float:
    """max |a - b| / max(1, |b|), elementwise."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def test_fixture_names_its_source():
    meta = json.loads(str(FIX["meta"]))
    assert meta["source"] == "https://github.com/cybergalactic/PythonVehicleSimulator"
    assert len(meta["commit"]) == 40 and meta["commit"].startswith("c717e073")


def _derivative_inputs(name, vessel):
    d = {k[len(name) + 7:]: FIX[k] for k in FIX.files if k.startswith(f"{name}_deriv_")}
    eta, nu = t(d["eta"]), t(d["nu"])
    nu_c = current_in_body(eta[:, 5], t(d["V_c"]), t(d["beta_c_deg"]) * (math.pi / 180))
    if vessel.dof == 3:
        eta, nu = eta[:, (0, 1, 5)], nu[:, (0, 1, 5)]
    return d, eta, nu, nu_c


def test_otter_derivative_matches_pvs():
    v = build_vessel("otter")
    d, eta, nu, nu_c = _derivative_inputs("otter", v)
    act = v.actuators
    u = t(d["u_actual"])
    assert (u.abs() > act.n_max).any() and (u < act.n_min).any()  # the samples reach both shaft-speed limits
    _, nu_dot = v.derivative(eta, nu, act.force(u), nu_c)
    assert rel_err(nu_dot, d["nu_dot"]) < TOL
    assert rel_err(act.rate(u, t(d["u_control"])), d["n_dot"]) < TOL
    # one PVS step: dynamics (Euler on nu and the shaft speeds)
    h = float(d["h"][0])
    _, nu1, u1 = step_actuated(v, eta, nu, u, t(d["u_control"]), h, nu_c)
    assert rel_err(nu1, d["nu_next"]) < TOL and rel_err(u1, d["u_actual_next"]) < TOL


def test_supply_derivative_matches_pvs():
    v = build_vessel("supply")
    d, eta, nu, nu_c = _derivative_inputs("supply", v)
    act = v.actuators
    u = t(d["u_actual"])
    assert (u.abs() > act.n_max).any()
    _, nu_dot = v.derivative(eta, nu, act.force(u), nu_c)
    assert np.all(d["nu_dot"][:, 2:5] == 0)       # PVS's supply model is 3-DOF: heave, roll, pitch stay still
    assert rel_err(nu_dot, d["nu_dot"][:, (0, 1, 5)]) < TOL
    assert rel_err(act.rate(u, t(d["u_control"])), d["n_dot"]) < TOL


def _replay(name, kind):
    """Run the vessel over the fixture's 1000 steps with PVS's commands; return (ours, PVS's) tables."""
    data, h = FIX[f"{name}_data"], float(FIX[f"{name}_h"])
    V_c, beta_c = FIX[f"{name}_current"]
    v = build_vessel(kind)
    m = len(v.actuators.names)
    eta, nu = t(data[:1, 0:6]), t(data[:1, 6:12])
    if v.dof == 3:
        eta, nu = eta[:, (0, 1, 5)], nu[:, (0, 1, 5)]
    u = t(data[:1, 12 + m:12 + 2 * m])
    rows = []
    for k in range(data.shape[0]):
        rows.append(torch.cat(v.horizontal(eta, nu) + (u,), -1)[0].numpy().copy())
        nu_c = current_in_body(eta[:, -1], t([V_c]), t([beta_c]))
        eta, nu, u = step_actuated(v, eta, nu, u, t(data[k:k + 1, 12:12 + m]), h, nu_c)
    ours = np.array(rows)
    cols = [0, 1, 5, 6, 7, 11] + list(range(12 + m, 12 + 2 * m))
    return ours, data[:, cols], data


def test_otter_1000_steps_match_pvs():
    ours, theirs, data = _replay("otter_steps", "otter")
    assert data.shape == (1001, 16)
    assert np.ptp(data[:, 5]) > 0.5 and np.ptp(data[:, 6]) > 1.0   # it turns and speeds up: not a still ship
    assert rel_err(ours, theirs) < TOL


def test_otter_each_step_of_the_autopilot_run_matches_pvs():
    """PVS's heading-autopilot run, one step from each of its 1000 states with its commands.  Replayed open loop,
    a closed loop's commands let round-off grow (measured: 1e-15 at step 760 to 6e-13 at step 1000, the Otter at
    2.5 m/s amplifying it with no feedback); the closed loop with acship's own autopilot, which damps it, is
    checked over the 1000 steps in tests/test_guidance.py."""
    data, h = FIX["otter_autopilot_data"], float(FIX["otter_autopilot_h"])
    V_c, beta_c = FIX["otter_autopilot_current"]
    v = build_vessel("otter")
    eta, nu, u_cmd, u = (t(data[:-1, a:b]) for a, b in ((0, 6), (6, 12), (12, 14), (14, 16)))
    nu_c = current_in_body(eta[:, 5], t(V_c).expand(1000), t(beta_c).expand(1000))
    eta1, nu1, u1 = step_actuated(v, eta, nu, u, u_cmd, h, nu_c)         # 1000 ships, one batched step
    assert rel_err(torch.cat((eta1, nu1, u1), -1), data[1:, [*range(12), 14, 15]]) < TOL


def test_otter_keeps_heave_roll_pitch_as_pvs():
    """The full 6-DOF state, not only its horizontal view, follows PVS over the 1000 steps."""
    data, h = FIX["otter_steps_data"], float(FIX["otter_steps_h"])
    V_c, beta_c = FIX["otter_steps_current"]
    v = build_vessel("otter")
    eta, nu, u = t(data[:1, 0:6]), t(data[:1, 6:12]), t(data[:1, 14:16])
    for k in range(data.shape[0] - 1):
        nu_c = current_in_body(eta[:, 5], t([V_c]), t([beta_c]))
        eta, nu, u = step_actuated(v, eta, nu, u, t(data[k:k + 1, 12:14]), h, nu_c)
    assert np.abs(data[-1, 2:5]).max() > 1e-3
    assert rel_err(torch.cat((eta, nu), -1)[0], data[-1, 0:12]) < TOL


def test_supply_1000_steps_match_pvs():
    ours, theirs, data = _replay("supply_steps", "supply")
    assert np.ptp(data[:, 0]) > 100.0
    assert rel_err(ours, theirs) < TOL


def test_batch_of_ships_equals_one_by_one():
    v = build_vessel("otter")
    g = torch.Generator().manual_seed(3)
    eta = torch.randn(5, 6, generator=g, dtype=torch.float64) * 0.1
    nu = torch.randn(5, 6, generator=g, dtype=torch.float64) * 0.3
    tau = torch.randn(5, 6, generator=g, dtype=torch.float64) * 50
    nu_c = torch.randn(5, 3, generator=g, dtype=torch.float64) * 0.2
    _, batched = v.derivative(eta, nu, tau, nu_c)
    single = torch.cat([v.derivative(eta[i:i + 1], nu[i:i + 1], tau[i:i + 1], nu_c[i:i + 1])[1] for i in range(5)])
    assert torch.allclose(batched, single, rtol=0, atol=1e-13)


def test_derivative_is_differentiable():
    v = build_vessel("otter")
    nu = torch.tensor([[1.0, 0.1, 0.0, 0.0, 0.0, 0.05]], dtype=torch.float64, requires_grad=True)
    eta = torch.zeros(1, 6, dtype=torch.float64)
    tau = torch.tensor([[60.0, 0, 0, 0, 0, 5.0]], dtype=torch.float64, requires_grad=True)
    f = lambda tau_: v.derivative(eta, nu.detach(), tau_)[1]  # noqa: E731
    J = torch.autograd.functional.jacobian(f, tau)[0, :, 0, :]
    assert torch.allclose(J, v.Minv, atol=1e-14)              # d nu_dot / d tau = M^-1 by the model's form


def test_cybership2_vessel_is_eq1_without_disturbance():
    g = torch.Generator().manual_seed(5)
    eta = torch.randn(6, 3, generator=g, dtype=torch.float64)
    nu = torch.randn(6, 3, generator=g, dtype=torch.float64) * 0.3
    tau = torch.randn(6, 3, generator=g, dtype=torch.float64) * 5
    for preset in ("paper", "skjetne2004"):
        v = build_vessel("cybership2", {"inertia": preset, "damping": preset})
        params = cs2.ShipParams.build(preset, preset)
        U = body_to_inertial(eta[:, 2], tau)                  # D4: the plant's input is R(psi) tau
        ref = cs2.derivative_reference(params, "paper-eq1", eta, nu, U, torch.zeros_like(U))
        ours = v.derivative(eta, nu, tau)
        assert rel_err(ours[0], ref[0]) < TOL and rel_err(ours[1], ref[1]) < TOL
        # its integrator is the runner's RK4 (D6): the same numbers when no force acts
        e1, n1 = v.step(eta, nu, torch.zeros_like(tau), 0.05)
        e2, n2 = cs2.rk4_step(params, "paper-eq1", eta, nu, torch.zeros_like(tau), torch.zeros_like(tau), 0.05)
        assert rel_err(e1, e2) < 1e-13 and rel_err(n1, n2) < 1e-13


def test_current_enters_through_relative_velocity():
    """A ship drifting with a current constant in NED feels no damping: nu = nu_c, tau = 0, r = 0 -> nu_dot = 0."""
    for kind in ("cybership2", "supply"):
        v = build_vessel(kind)
        nu_c = torch.tensor([[0.3, -0.2, 0.0]], dtype=torch.float64)
        _, nu_dot = v.derivative(torch.zeros(1, 3, dtype=torch.float64), nu_c.clone(), torch.zeros(1, 3,
                                 dtype=torch.float64), nu_c)
        assert nu_dot.abs().max() < 1e-15


def test_actuation_declared_and_checked():
    assert set(VESSELS.names()) >= {"cybership2", "otter", "supply"}
    assert build_vessel("otter").actuation.fully_actuated is False
    assert build_vessel("supply").actuation.fully_actuated and build_vessel("cybership2").actuation.fully_actuated
    require_full_actuation("supply", "tdc")                   # no error
    with pytest.raises(ConfigError) as e:
        require_full_actuation(build_vessel("otter"), "actdc")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("vessel.kind: 'otter' is underactuated")
    assert "'actdc'" in msg and "'cybership2'" in msg and "'supply'" in msg and "'otter', " not in msg


@pytest.mark.parametrize("kind, params, expect", [
    ("boat", None, "vessel.kind: 'boat' is not allowed; allowed values: "),
    ("otter", {"mass": -1.0}, "vessel.params.mass: -1.0 is out of range; allowed (0.0, inf]"),
    ("otter", {"masss": 1.0}, "unknown key 'vessel.params.masss' for vessel 'otter'; allowed keys: mass,"),
    ("otter", {"payload_position": [0.0, 1.0]}, "vessel.params.payload_position: expected a list of 3 numbers"),
    ("supply", {"n_max": [1, 1, 1, 1, 1, 0]}, "vessel.params.n_max[5]: 0 is out of range; allowed (0.0, inf]"),
    ("cybership2", {"inertia": "heavy"}, "vessel.params.inertia: 'heavy' is not allowed; allowed values: 'paper'"),
])
def test_bad_vessel_input_is_one_line(kind, params, expect):
    with pytest.raises(ConfigError) as e:
        build_vessel(kind, params)
    assert str(e.value).startswith(expect) and "\n" not in str(e.value)


def test_float32_run_is_the_float64_run_to_single_precision():
    """One dtype per run: the model built in float32 keeps every constant and state in float32."""
    data, h = FIX["otter_steps_data"], float(FIX["otter_steps_h"])
    out = {}
    for dt in (torch.float32, torch.float64):
        v = build_vessel("otter", dtype=dt)
        eta, nu = torch.zeros(1, 6, dtype=dt), torch.zeros(1, 6, dtype=dt)
        u = torch.zeros(1, 2, dtype=dt)
        for k in range(250):
            eta, nu, u = step_actuated(v, eta, nu, u, torch.as_tensor(data[k:k + 1, 12:14], dtype=dt), h)
        assert eta.dtype == nu.dtype == u.dtype == dt
        out[dt] = torch.cat((eta, nu), -1).double()
    assert torch.allclose(out[torch.float32], out[torch.float64], rtol=1e-4, atol=1e-4)
    assert float(out[torch.float64][0, 0]) > 1.0                # it moved


def test_zero_current_is_no_current():
    g = torch.Generator().manual_seed(9)
    for kind in ("otter", "supply", "cybership2"):
        v = build_vessel(kind)
        eta = torch.randn(4, v.dof, generator=g, dtype=torch.float64) * 0.1
        nu = torch.randn(4, v.dof, generator=g, dtype=torch.float64)
        tau = torch.randn(4, v.dof, generator=g, dtype=torch.float64) * 10
        a = v.derivative(eta, nu, tau)
        b = v.derivative(eta, nu, tau, torch.zeros(4, 3, dtype=torch.float64))
        assert torch.equal(a[0], b[0]) and torch.allclose(a[1], b[1], rtol=0, atol=1e-15)
