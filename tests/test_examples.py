"""The examples/ plugins: each runs from the CLI with --plugin and from Python, and a
plugin's bad parameter gets the built-in kind of one-line config error."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import acship
from acship.cli import main
from acship.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
TDC = str(ROOT / "research/configs/case1_tdc.toml")
ACTDC = str(ROOT / "research/configs/case1_actdc.toml")

pytestmark = pytest.mark.usefixtures("registries_restored")  # plugins register globally: undone after each


def test_pid_plugin_from_the_cli_matches_its_equation(tmp_path):
    out = tmp_path / "pid"
    rc = main(["simulate", TDC, "--plugin", str(EX / "pid_controller.py"), "--set", "controller.kind=pid_ff",
               "--set", "sim.duration=0.1", "--out", str(out), "--no-progress"])
    assert rc == 0
    with np.load(out / "trajectory.npz") as z:
        U, e_int, eta_d = z["U"], z["e_int"], z["eta_d"]
    # step 0: eta = eta_d(0) (D11), no past sample: U_0 = Mff eta_d_ddot(0) + Kd eta_d_dot(0) (D4, by hand)
    w = math.pi / 15.0
    eta_d_dot0 = np.array([0.0, 5.0 * w, 0.01 * math.pi])
    eta_d_ddot0 = np.array([-5.0 * w * w, 0.0, 0.0])
    expect = np.array([25.8, 33.8, 2.76]) * eta_d_ddot0 + np.array([25.0, 25.0, 5.0]) * eta_d_dot0
    np.testing.assert_allclose(U[0, 0], expect, rtol=0, atol=1e-12)
    assert np.array_equal(e_int[0, 0], np.zeros(3))   # e(0) = 0 integrated over the first step
    assert json.loads((out / "metrics.json").read_text())["n_ships"] == 1
    assert eta_d.shape[-1] == 3


def test_pid_plugin_from_its_config_file_and_from_python():
    cfg = acship.load_config(str(EX / "pid.toml"), ["sim.duration=0.2"], batch=2)
    assert cfg.controller.kind == "pid_ff" and cfg.plugins == [str(EX / "pid_controller.py")]
    r = acship.simulate(cfg)
    assert r.arrays["U"].shape == (10, 2, 3) and np.isfinite(r.arrays["eta"]).all()


def test_a_plugin_parameter_error_is_a_one_line_config_error(tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"controller\.params\.kp: expected 3 values, got 2"):
        acship.load_config(str(EX / "pid.toml"), ["controller.params={kp = [1.0, 2.0]}"])
    with pytest.raises(ConfigError, match=r"unknown key 'controller\.params\.gain' for controller 'pid_ff'; "
                                          r"allowed keys: kp, ki, kd, mff"):
        acship.load_config(str(EX / "pid.toml"), ["controller.params={gain = 1.0}"])
    # a built-in gets the same kind of message for its own keys
    with pytest.raises(ConfigError, match=r"unknown key 'controller\.params\.kp' for controller 'tdc'"):
        acship.load_config(TDC, ["controller.params={kp = 1.0}"])
    rc = main(["simulate", str(EX / "pid.toml"), "--set", "controller.params={kp = [1.0, 2.0]}",
               "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "controller.params.kp" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "x").exists()


def test_unknown_controller_lists_the_plugin_once_loaded():
    with pytest.raises(ConfigError, match=r"controller\.kind: 'nope' is not allowed; allowed values: .*'pid_ff'"):
        acship.load_config(TDC, ["controller.kind=nope"], plugins=[str(EX / "pid_controller.py")])


def test_spiral_path_plugin_evaluates_its_closed_form():
    cfg = acship.load_config(TDC, ["path.kind=spiral", "path.params={r0 = 2.0, a = 0.5}", "sim.duration=0.1"],
                             plugins=[str(EX / "spiral_path.py")])
    from acship.plant.paths import build_path

    p = build_path(cfg.path)
    t = torch.tensor([0.0, 1.0, 2.5], dtype=torch.float64, requires_grad=True)
    eta_d, eta_d_dot, eta_d_ddot = p.evaluate(t)
    r, w = 2.0 + 0.5 * 2.5, math.pi / 15.0
    assert float(eta_d[2, 0].detach()) == pytest.approx(r * math.cos(w * 2.5), abs=1e-12)
    # the analytic derivatives against autograd (an independent method)
    for i in range(2):
        d1 = torch.autograd.grad(eta_d[:, i].sum(), t, create_graph=True, retain_graph=True)[0]
        d2 = torch.autograd.grad(d1.sum(), t, retain_graph=True)[0]
        np.testing.assert_allclose(d1.detach(), eta_d_dot[:, i].detach(), atol=1e-12)
        np.testing.assert_allclose(d2, eta_d_ddot[:, i].detach(), atol=1e-12)
    assert np.isfinite(acship.simulate(cfg).arrays["eta"]).all()


def test_clipped_step_rule_plugin_runs_on_the_optimizer_path(tmp_path):
    out = tmp_path / "c"
    rc = main(["simulate", ACTDC, "--plugin", str(EX / "clipped_step.py"), "--set",
               'controller.learner.actor_step="clipped"', "--set", "sim.duration=0.1", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    cfg = acship.load_config(ACTDC, ['controller.learner.actor_step="clipped"', "sim.duration=0.1"],
                             plugins=[str(EX / "clipped_step.py")])
    r = acship.simulate(cfg)
    assert r.extra["learner_implementation"] == "generic"   # the closed form does not know the rule
    step = acship.STEP_RULES.get("clipped")()
    g = [torch.tensor([[[3.0], [4.0]]], dtype=torch.float64), torch.zeros(1, 2, dtype=torch.float64)]
    assert float(step.scale(None, g)[0]) == pytest.approx(1 / 5)       # ||g|| = 5 > 1
    assert float(step.scale(None, [0.1 * x for x in g])[0]) == 1.0     # ||g|| = 0.5: no clip


@pytest.mark.slow
def test_run_from_python_script():
    p = subprocess.run([sys.executable, str(EX / "run_from_python.py")], capture_output=True, text=True,
                       timeout=300, cwd=str(ROOT.parent))
    assert p.returncode == 0, p.stderr
    assert "PID + feed-forward" in p.stdout and "generic path" in p.stdout


@pytest.mark.slow
def test_a_sweep_passes_its_plugins_to_every_worker(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'''name = "pid-gains"
base = "{(EX / 'pid.toml').as_posix()}"
ships = 2
set = {{ sim.duration = 0.2 }}
[grid]
"controller.params.kp" = [[10.0, 10.0, 5.0], [40.0, 40.0, 10.0]]
''')
    p = subprocess.run([sys.executable, "-m", "acship", "sweep", str(sweep), "--out", str(tmp_path / "o"),
                        "--jobs", "2"], capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert p.returncode == 0, p.stderr
    rows = (tmp_path / "o" / "results.csv").read_text().splitlines()
    assert len([r for r in rows if ",rmse_x_all," in r]) == 2
