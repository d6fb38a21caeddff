"""NMPC's zero-order hold over ``hold`` control steps (acship/control/mpc.py): solves at steps 0, n, 2n, ...
only, U_0 held between, against a hand-built sequence and against the closed loop of hold = 1.

CasADi is the extra CI installs (scripts/install.sh), so these tests do not skip without it."""

from __future__ import annotations

from pathlib import Path

import casadi  # noqa: F401  (the extra under test: an ImportError here is a failure, not a skip)
import numpy as np
import pytest

import acship
from acship.config import ConfigError
from acship.control.mpc import MPCProblem

ROOT = Path(__file__).resolve().parents[1]
TDC1 = str(ROOT / "research/configs/case1_tdc.toml")
NOMINAL = ["disturbance.stochastic_windows=[]", "disturbance.stochastic_delta=[]", "initial.offset=[0.3, -0.2, 0.1]"]


def test_hold_solves_every_nth_step_and_holds_u0_between(monkeypatch):
    """A stand-in solver whose U_0 is the number of its call (1, 2, 3 on every axis): with hold = 3 over
    7 steps the solves fall on steps 0, 3, 6, so U is 1, 1, 1, 2, 2, 2, 3 (per ship), and the step's solver
    outputs are NaN (no solve) on steps 1, 2, 4, 5."""
    calls = []

    def fake(self, param, warm):
        calls.append(param.copy())
        n = float(len(calls) + 1) // 2          # two ships a solve step: calls 1-2 -> 1, 3-4 -> 2, 5-6 -> 3
        return np.full(3, n), warm, True, "Solve_Succeeded", 4, 1e-3

    monkeypatch.setattr(MPCProblem, "solve", fake)
    cfg = acship.load_config(TDC1, ["controller.kind=mpc", "sim.duration=0.14", *NOMINAL,
                                    "controller.params={hold = 3}"], batch=2)
    a = acship.simulate(cfg).arrays
    assert len(calls) == 6                       # 3 solve steps x 2 ships
    want = np.array([1, 1, 1, 2, 2, 2, 3], float)
    np.testing.assert_array_equal(a["U"][:, 0, 0], want)
    np.testing.assert_array_equal(a["U"][:, 1, 2], want)
    solved = np.isfinite(a["solver_iterations"][:, 0])
    assert solved.tolist() == [True, False, False, True, False, False, True]
    assert np.isnan(a["solve_time"][~solved]).all() and (a["solver_failed"] == 0).all()
    # the NLP's x0 at a solve step is the ship's pose then (step 3: eta(3 h)), not the pose of the last solve
    np.testing.assert_allclose(calls[2][0:3], a["eta"][3, 0], rtol=0, atol=1e-12)


def test_hold_one_is_the_controller_without_a_hold_and_hold_five_is_piecewise_constant():
    """hold = 1 gives the inputs of the default, bit for bit; hold = 5 (dt_mpc = 0.1 s = 5 h): U constant on
    each block of 5 steps, one solve per block, and the ship still tracks the nominal path."""
    sets = ["controller.kind=mpc", "metrics.t_after=0", *NOMINAL]
    base = acship.simulate(acship.load_config(TDC1, [*sets, "sim.duration=0.3"], batch=2)).arrays
    one = acship.simulate(acship.load_config(TDC1, [*sets, "sim.duration=0.3", "controller.params={hold = 1}"],
                                             batch=2)).arrays
    np.testing.assert_array_equal(base["U"], one["U"])
    r = acship.simulate(acship.load_config(TDC1, [*sets, "sim.duration=3", "controller.params={hold = 5}"], batch=1))
    U = r.arrays["U"][:, 0]
    blocks = U.reshape(-1, 5, 3)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 5, axis=1))
    assert np.isfinite(r.arrays["solver_iterations"][::5]).all()
    assert np.isnan(np.delete(r.arrays["solver_iterations"][:, 0], np.s_[::5])).all()
    assert not r.diverged
    err = np.hypot(*(r.arrays["eta_d"][:, 0, :2] - r.arrays["eta"][:, 0, :2]).T)
    # the error (0.36 m at the start, rising while the input saturates) falls to below half its peak by 3 s
    assert err[0] == pytest.approx(np.hypot(0.3, 0.2)) and err[-1] < 0.5 * err.max()


@pytest.mark.parametrize("value, message", [
    ("0", r"controller\.params\.hold: 0 is out of range; allowed: every value > 0"),
    ("2.5", r"controller\.params\.hold: expected a whole number, got 2\.5"),
])
def test_bad_hold_is_a_one_line_error(value, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(TDC1, ["controller.kind=mpc", f"controller.params={{hold = {value}}}"])
