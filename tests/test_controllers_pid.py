"""The built-in PID + feed-forward (acship/control/pid.py): one step by hand, the example plugin's law
bit for bit, the Python Vehicle Simulator's PIDpolePlacement on a shared case, bad parameters."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import acship
from acship.cli import main
from acship.config import ConfigError
from acship.control.base import Observation, Reference
from acship.control.pid import PIDController

ROOT = Path(__file__).resolve().parents[1]
TDC1 = str(ROOT / "research/configs/case1_tdc.toml")
FIX = ROOT / "tests/fixtures/pvs_pid_pole_placement.json"


def t(x):
    return torch.tensor(x, dtype=torch.float64)


def test_two_steps_by_hand():
    p = PIDController.Params(kp=[2.0, 3.0, 4.0], ki=[0.5, 0.25, 1.0], kd=[1.0, 2.0, 0.5], mff=[10.0, 20.0, 1.0])
    c = PIDController(p, h=0.1)
    c.reset(1, torch.float64, "cpu")
    ref = Reference(t([[1.0, 2.0, 0.5]]), t([[0.1, -0.2, 0.05]]), t([[0.3, 0.0, -0.1]]))
    # step 0: no past sample, eta_dot = 0 (D14); e = [0.5, 1.0, 0.2]; integral still 0
    U0, info0 = c.act(0, Observation(t([[0.5, 1.0, 0.3]])), ref)
    # 10*0.3 + 2*0.5 + 1*0.1 = 4.1; 20*0 + 3*1 + 2*(-0.2) = 2.6; 1*(-0.1) + 4*0.2 + 0.5*0.05 = 0.725
    np.testing.assert_allclose(U0.numpy(), [[4.1, 2.6, 0.725]], rtol=0, atol=1e-14)
    np.testing.assert_allclose(info0["e_int"].numpy(), [[0.05, 0.1, 0.02]], atol=1e-15)
    # step 1: eta = [0.6, 1.1, 0.35] -> eta_dot = [1, 1, 0.5]; e = [0.4, 0.9, 0.15]; e_dot = [-0.9, -1.2, -0.45]
    U1, _ = c.act(1, Observation(t([[0.6, 1.1, 0.35]])), ref)
    want = [10 * 0.3 + 2 * 0.4 + 0.5 * 0.05 + 1.0 * -0.9,
            0.0 + 3 * 0.9 + 0.25 * 0.1 + 2.0 * -1.2,
            1.0 * -0.1 + 4 * 0.15 + 1.0 * 0.02 + 0.5 * -0.45]
    np.testing.assert_allclose(U1.numpy(), [want], rtol=0, atol=1e-13)


def test_yaw_error_is_wrapped():
    c = PIDController(PIDController.Params(kp=[0.0, 0.0, 1.0], ki=[0.0] * 3, kd=[0.0] * 3, mff=[0.0] * 3))
    c.reset(1, torch.float64, "cpu")
    U, _ = c.act(0, Observation(t([[0.0, 0.0, 3.0]])), Reference(t([[0.0, 0.0, -3.0]]), t([[0.0] * 3]),
                                                                    t([[0.0] * 3])))
    assert float(U[0, 2]) == pytest.approx(2 * math.pi - 6.0, abs=1e-14)   # ssa(-6) = 2 pi - 6 (D15)


@pytest.mark.usefixtures("registries_restored")
def test_the_same_law_as_the_example_plugin_bit_for_bit():
    sets = ["sim.duration=8", "disturbance.stochastic_windows=[[0.0, 8.0]]",
            "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"]
    ex = acship.load_config(TDC1, ["controller.kind=pid_ff", *sets], plugins=[str(ROOT / "examples/pid_controller.py")],
                            batch=3)
    bi = acship.load_config(TDC1, ["controller.kind=pid", *sets], batch=3)
    a, b = acship.simulate(ex).arrays, acship.simulate(bi).arrays
    assert np.abs(a["gamma_tilde"]).max() > 0
    for key in ("U", "eta", "nu", "e_int"):
        assert np.array_equal(a[key], b[key]), key


def test_matches_the_python_vehicle_simulator_pid_pole_placement():
    """PVS (commit in the fixture) on two axes: u = -Kp e_x - Kd e_v - Ki int e_x with Fossen's pole-placement
    gains Kp = m wn^2 - k, Kd = 2 zeta wn m - d, Ki = wn / 10 Kp; here e = -e_x, e_dot = -e_v, Mff = 0."""
    fx = json.loads(FIX.read_text())
    assert fx["source"].startswith("cybergalactic/PythonVehicleSimulator") and len(fx["commit"]) == 40
    ax = fx["axes"]
    kp = [a["m"] * a["wn"] ** 2 - a["k"] for a in ax]
    kd = [2 * a["zeta"] * a["wn"] * a["m"] - a["d"] for a in ax]
    ki = [a["wn"] / 10 * g for a, g in zip(ax, kp)]
    c = PIDController(PIDController.Params(kp=kp + [0.0], ki=ki + [0.0], kd=kd + [0.0], mff=[0.0] * 3),
                      h=fx["sampleTime"], velocity="measured")
    c.reset(1, torch.float64, "cpu")
    zero = t([[0.0, 0.0, 0.0]])
    for k, (ex, ev, u) in enumerate(zip(fx["e_x"], fx["e_v"], fx["u"])):
        obs = Observation(t([[ex[0], ex[1], 0.0]]), nu=t([[ev[0], ev[1], 0.0]]))   # psi = 0: eta_dot = nu
        U, _ = c.act(k, obs, Reference(zero, zero, zero))
        np.testing.assert_allclose(U[0, :2].numpy(), u, rtol=1e-13, atol=1e-12)


def test_closed_loop_converges_on_the_nominal_plant():
    """No disturbance, a 0.3 m / 0.1 rad start offset, a straight line at constant speed and heading: the
    force that holds the ship on it is constant, so the integral action takes e to 0.  (On the curved case
    paths the required force turns with the path and a PID keeps a residual: no claim of zero there.)"""
    cfg = acship.load_config(TDC1, ["controller.kind=pid", "disturbance.stochastic_windows=[]",
                                    "disturbance.stochastic_delta=[]", "initial.offset=[0.3, -0.2, 0.1]",
                                    "path.kind=line", "path.params={speed = 0.5, course = 0.5}", "sim.duration=40"])
    a = acship.simulate(cfg).arrays
    e = np.abs(a["eta_d"][:, 0] - a["eta"][:, 0])
    assert e[0].max() == pytest.approx(0.3)
    assert e[-250:].max() < 1e-3          # the last 5 s


@pytest.mark.parametrize("params, message", [
    ("{kp = [-1.0, 1.0, 1.0]}", r"controller\.params\.kp: \[-1\.0, 1\.0, 1\.0\] is out of range; allowed: every "
                                r"value >= 0"),
    ("{gain = 1.0}", r"unknown key 'controller\.params\.gain' for controller 'pid'; allowed keys: kp, ki, kd, mff"),
    ("{kd = [1.0, 2.0]}", r"controller\.params\.kd: expected 3 values, got 2"),
])
def test_bad_parameters_are_one_line_errors(params, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(TDC1, ["controller.kind=pid", f"controller.params={params}"])


def test_bad_parameter_from_the_cli_exits_2_and_writes_nothing(tmp_path, capsys):
    rc = main(["simulate", TDC1, "--set", "controller.kind=pid", "--set", "controller.params={ki = [1.0, -2.0, 0.0]}",
               "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "controller.params.ki" in err[0] and ">= 0" in err[0]
    assert not (tmp_path / "x").exists()
