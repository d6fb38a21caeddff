"""ST-SMC's adaptive-gain super-twisting (acship/control/stsmc.py, ``gains = "adaptive"``) against Fossen's
Marine Systems Simulator: MSS's heading autopilot ``mssExamples/exSTA.m`` (Shtessel, Taleb and Plestan,
Automatica 48 (2012) 759-769, as MSS writes it) on the Norrbin yaw model of the Zeefakkel, run in GNU
Octave at MSS commit 736a3d1 (``tests/fixtures/mss_sta_exSTA.json``, written by
``tests/fixtures/mss_sta_make.py``; this test never runs Octave).

The plant, the reference model, the set-point schedule and the explicit-Euler loop are written here from
their equations (MSS's case, its parameters restated below); the controller is acship's own: the
tracking error of :func:`acship.control.tdc.tracking_errors`, the sliding variable of
:meth:`STSMCController.act` and :meth:`STSMCController.twist` (the step ``act`` takes).  MSS's autopilot is
the super-twisting term alone, ``delta_c = (T/K) w``: acship's ``Mbar v`` with Mbar = T/K, without the TDE
and the feed-forward (they are not in MSS's law).  Signs: MSS's sigma uses ``psi - psi_d`` and acship's s
uses ``e = psi_d - psi`` (D15), so s = -sigma and the super-twisting term v equals MSS's w.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import acship
from acship.config import ConfigError
from acship.control.base import Observation, Reference
from acship.control.stsmc import STSMCController
from acship.control.tdc import tracking_errors

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "mss_sta_exSTA.json"
CFG = Path(__file__).resolve().parents[1] / "research/configs"

# MSS exSTA.m's case (commit 736a3d1): step, samples, the autopilot's model and gains
H, N = 0.01, 40000
T_HAT, K_HAT = 30.0, 0.3                   # the controller's Nomoto time constant and gain
LAMBDA = 0.05                              # sigma = r - r_d + lambda ssa(psi - psi_d)
RATE, BETA0, BETA1, MU = 0.01, 0.00001, 0.0001, 0.001
WN = 0.1                                   # the third-order reference model's poles, all at -wn
U_SHIP = 4.0                               # cruise speed (m/s)

# The Zeefakkel's Norrbin model (CRAFT/SHIP/models/zeefakkel.m; J. van Amerongen, PhD thesis, Delft
# 1982; Fossen 2021 Sec. 7.2): T r_dot + n3 r^3 + n1 r = K delta + d_r, with K and T interpolated in
# speed from the table below (U = 4 m/s is one of its rows), rudder rate and angle limits.
VAN_AMERONGEN = {2.0: (0.15, 33.0), 2.6: (0.19, 33.0), 3.6: (0.29, 33.0), 4.0: (0.37, 33.0), 5.0: (0.50, 31.0),
                 6.2: (0.83, 43.0)}
N1, N3 = 1.0, 0.4


def deg2rad(x):
    """Octave's deg2rad, x (pi / 180), to the last bit."""
    return x * (math.pi / 180)


def sat(x, x_max):
    """Symmetric saturation, min(max(x, -x_max), x_max)."""
    return min(max(x, -x_max), x_max)


def norrbin(r, delta, delta_c, d_r):
    """(psi_dot, r_dot, delta_dot) of the Zeefakkel at U = 4 m/s: the rudder command saturated at 30 deg,
    the rudder rate delta_c - delta saturated at 10 deg/s; r_dot = (K delta + d_r - n3 r^3 - n1 r) / T."""
    K, T = VAN_AMERONGEN[U_SHIP]
    delta_dot = sat(sat(delta_c, deg2rad(30)) - delta, deg2rad(10))
    return r, (1 / T) * (K * delta + d_r - N3 * r ** 3 - N1 * r), delta_dot


def reference_model(xd, psi_ref):
    """xd_dot of the third-order reference model (three poles at -wn; Fossen 2021 Ch. 12):
    psi_d''' = wn^3 (psi_ref - psi_d) - 3 wn^2 r_d - 3 wn a_d, summed in the order of A xd + B psi_ref."""
    psi_d, r_d, a_d = xd
    a_dot = ((-WN ** 3) * psi_d + (-3 * WN ** 2) * r_d) + (-3 * WN) * a_d
    return [r_d, a_d, a_dot + WN ** 3 * psi_ref]


def run_mss_case():
    """MSS's loop with acship's law on the yaw axis (surge and sway idle at zero error): the (N / 100 + 1)
    recorded rows, each [t, psi, r, delta, delta_c, psi_d, r_d, a_d, alpha, beta, v, sigma, w]."""
    params = STSMCController.Params(lam=[LAMBDA] * 3, gains="adaptive",
                                    adaptive={"rate": RATE, "mu": MU, "beta0": BETA0, "beta1": BETA1})
    ctl = STSMCController(params, h=H, mbar=[T_HAT / K_HAT] * 3)
    ctl.reset(1, torch.float64, "cpu")
    psi = r = delta = 0.0
    xd = [0.0, 0.0, 0.0]
    psi_ref, d_r = deg2rad(10), K_HAT * deg2rad(1)       # a 1 degree rudder bias unknown to the autopilot
    rows = []
    zero = torch.zeros(1, 3, dtype=torch.float64)
    for k in range(N + 1):
        t = k * H
        if t > 100:
            psi_ref, d_r = -10 * math.pi / 180, 2 * K_HAT * deg2rad(1)
        if t > 200:
            psi_ref, d_r = 10 * math.pi / 180, -2 * K_HAT * deg2rad(1)
        if t > 300:
            psi_ref, d_r = -10 * math.pi / 180, 0.0
        xd_dot = reference_model(xd, psi_ref)
        # acship's law: e = eta_d - eta (D15), s = e_dot + Lambda e (act), v = twist(s), U = Mbar v
        eta, eta_dot = (torch.tensor([[0.0, 0.0, x]], dtype=torch.float64) for x in (psi, r))
        ref = Reference(*(torch.tensor([[0.0, 0.0, x]], dtype=torch.float64) for x in xd[:2]), zero)
        e, e_dot = tracking_errors(eta, eta_dot, ref)
        s = e_dot + ctl.lam * e
        v, out = ctl.twist(s)
        delta_c = float((ctl.tde.mbar * v)[0, 2])
        psi_dot, r_dot, delta_dot = norrbin(r, delta, delta_c, d_r)
        if k % 100 == 0:
            rows.append([t, psi, r, delta, delta_c, *xd, float(out["k1_st"][0, 2]), float(out["k2_st"][0, 2]),
                         float(out["z_st"][0, 2]), -float(s[0, 2]), float(v[0, 2])])
        xd = [x + H * xdot for x, xdot in zip(xd, xd_dot)]
        psi, r, delta = psi + H * psi_dot, r + H * r_dot, delta + H * delta_dot
    return np.array(rows)


def correctly_rounded_sqrt(x):
    """sqrt rounded to nearest (numpy's, the IEEE operation that Octave's sqrt also is)."""
    return torch.from_numpy(np.sqrt(x.numpy()))


def gaps(rows, mss):
    """Per column: the largest |acship - MSS| over the recorded samples over the column's largest |MSS|."""
    ref = np.array(mss["rows"])
    assert rows.shape == ref.shape
    scale = np.abs(ref).max(axis=0)
    assert scale.min() > 0
    return dict(zip(mss["columns"], np.abs(rows - ref).max(axis=0) / scale))


@pytest.fixture(scope="module")
def mss():
    return json.loads(FIXTURE.read_text())


def test_the_fixture_names_its_source_and_shows_mss_case(mss):
    """The source, and the case as MSS shows it: alpha grows until the sliding variable is in the band
    and then holds, the heading follows each of the four set-points, the rudder stays off its limit."""
    assert mss["commit"] == "736a3d128ccd5ecb3736eba231bbf046de7bdafa"
    assert "mssExamples/exSTA.m" in mss["source"] and mss["run_with"].startswith("GNU Octave 7.3")
    assert (mss["h"], mss["N"], mss["stride"]) == (H, N, 100) and len(mss["rows"]) == N // 100 + 1
    ref = np.array(mss["rows"])
    alpha = ref[:, 8]
    assert alpha[0] == 0 and np.all(np.diff(alpha) >= 0) and alpha[-1] > 0.05
    t, psi, psi_d = ref[:, 0], ref[:, 1], ref[:, 5]
    for t_end, target in ((100, 10), (200, -10), (300, 10), (400, -10)):
        i = int(np.searchsorted(t, t_end))
        assert psi[i] == pytest.approx(math.radians(target), abs=math.radians(0.5))
        assert abs(psi[i] - psi_d[i]) < math.radians(0.2)
    assert np.abs(ref[:, 3]).max() < math.radians(30)


def test_adaptive_super_twisting_matches_mss_exsta_to_the_last_bit(mss):
    """With the square root rounded to nearest (as Octave's is), acship's law reproduces MSS's 400 s run:
    every recorded channel within 1e-12 of its largest magnitude (0, bit for bit, on the machine that
    wrote the fixture)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(torch.Tensor, "sqrt", correctly_rounded_sqrt)
        g = gaps(run_mss_case(), mss)
    assert max(g.values()) <= 1e-12, g


@pytest.mark.slow                                     # the 40000-step loop again (about 5 s)
def test_adaptive_super_twisting_matches_mss_exsta_with_torchs_sqrt(mss):
    """As acship runs it: torch's CPU sqrt is not always rounded to nearest (one ulp off at some
    arguments), and the loop's |sigma|^(1/2) near sigma = 0 carries that into the plant.  The sign
    decisions (alpha, beta, v) and the reference model stay exact; every channel within 1e-8 of its
    largest magnitude (6.2e-10 measured; 7.5e-10 the largest of eight runs with the correctly rounded
    sqrt nudged one ulp at random)."""
    g = gaps(run_mss_case(), mss)
    assert max(g.values()) <= 1e-8, g
    assert g["alpha"] == g["beta"] == g["v"] == g["psi_d"] == 0.0, g


def test_shtessel_decay_and_freeze_against_the_law_by_hand():
    """rate_down > 0 (Shtessel et al.'s decrease inside the band) down to alpha_min, and a diverged ship's
    alpha frozen: three twist steps against the law written out by hand, two ships."""
    a = {"rate": [0.5, 0.5, 0.5], "mu": [0.1, 0.1, 0.1], "beta0": [0.2, 0.2, 0.2], "beta1": [2.0, 2.0, 2.0],
         "alpha_init": [1.0, 0.3, 0.05], "rate_down": [0.4, 0.4, 0.4], "alpha_min": [0.0, 0.0, 0.1]}
    h = 0.1
    c = STSMCController(STSMCController.Params(gains="adaptive", adaptive=a), h=h)
    c.reset(2, torch.float64, "cpu")
    s = torch.tensor([[0.5, -0.04, 0.0], [-0.2, 0.05, -0.3]], dtype=torch.float64)
    alpha, z = np.array([[1.0, 0.3, 0.05]] * 2), np.zeros((2, 3))
    for step in range(3):
        if step == 2:
            c.set_alive(torch.tensor([True, False]))
        beta = 2.0 * alpha + 0.2
        v_hand = alpha * np.sqrt(np.abs(s.numpy())) * np.sign(s.numpy()) + z
        v, out = c.twist(s)
        np.testing.assert_allclose(v.numpy(), v_hand, rtol=1e-15, atol=1e-16)
        np.testing.assert_allclose(out["k1_st"].numpy(), alpha, rtol=1e-15)
        np.testing.assert_allclose(out["k2_st"].numpy(), beta, rtol=1e-15)
        np.testing.assert_allclose(out["z_st"].numpy(), z, rtol=1e-15, atol=1e-16)
        # by hand: |s| >= 0.1 grows at 0.5; inside, alpha > alpha_min decays at 0.4, else holds
        dot = np.where(np.abs(s.numpy()) >= 0.1, 0.5, np.where(alpha > np.array([0.0, 0.0, 0.1]), -0.4, 0.0))
        new = alpha + h * dot
        alpha = np.where([[True], [step < 2]], new, alpha)
        z = z + h * beta * np.sign(s.numpy())
    assert alpha[0, 0] == pytest.approx(1.15) and alpha[0, 1] == pytest.approx(0.18)
    assert alpha[0, 2] == 0.05                         # at its floor 0.1 from the start: held
    np.testing.assert_allclose(c.alpha.numpy(), alpha, rtol=1e-15)


def test_adaptive_gains_close_the_loop_on_cybership2():
    """Case 1 without disturbances from a 0.3 m / 0.1 rad offset, adaptive gains from alpha = 0: the
    error converges, the gains are recorded, alpha never decreases (MSS's law) and stops growing."""
    cfg = acship.load_config(CFG / "case1_tdc.toml", [
        "controller.kind=stsmc", "disturbance.stochastic_windows=[]", "disturbance.stochastic_delta=[]",
        "disturbance.deterministic_windows=[]", "initial.offset=[0.3, -0.2, 0.1]", 'controller.params.gains="adaptive"',
        "controller.params.adaptive={rate = 0.5, mu = 0.01, beta0 = 0.001, beta1 = 0.01}"], batch=2)
    a = acship.simulate(cfg).arrays
    e = np.abs(a["eta_d"] - a["eta"])
    assert e[-250:].max() < 5e-3
    k1, k2 = a["k1_st"], a["k2_st"]
    assert k1.shape == a["s"].shape and k1[0].max() == 0 and np.all(np.diff(k1, axis=0) >= 0)
    np.testing.assert_allclose(k2, 0.01 * k1 + 0.001, rtol=1e-12)
    assert np.all(k1[-1] == k1[-250])                   # inside the band for the last 5 s: alpha holds


@pytest.mark.parametrize("params, message", [
    ('{gains = "fixed"}', r"controller\.params\.gains: 'fixed'; allowed: 'constant', 'adaptive'"),
    ("{adaptive = {rate = 0.1}}", r"controller\.params\.adaptive: set with gains = 'constant'"),
    ('{gains = "adaptive", k1 = [1.0, 1.0, 1.0]}', r"controller\.params\.k1: not used with gains = 'adaptive'"),
    ('{gains = "adaptive", adaptive = {rate = 0.0}}',
     r"controller\.params\.adaptive\.rate: \[0\.0, 0\.0, 0\.0\] is out of range; allowed: every value > 0"),
    ('{gains = "adaptive", adaptive = {beta0 = -1.0}}', r"controller\.params\.adaptive\.beta0: .* >= 0"),
    ('{gains = "adaptive", adaptive = {alpha = 1.0}}',
     r"unknown key 'controller\.params\.adaptive\.alpha' for controller 'stsmc'; allowed keys: rate, mu"),
    ('{gains = "adaptive", adaptive = 3}', r"controller\.params\.adaptive: expected a table, got 3"),
])
def test_bad_adaptive_parameters_are_one_line_errors(params, message):
    with pytest.raises(ConfigError, match=message):
        acship.load_config(CFG / "case1_tdc.toml", ["controller.kind=stsmc", f"controller.params={params}"])


def test_constant_gains_record_no_adaptive_fields():
    c = STSMCController()
    assert set(c.record_fields) == {"s", "z_st"} and c.ad is None
    c.reset(1, torch.float64, "cpu")
    obs = Observation(torch.zeros(1, 3, dtype=torch.float64))
    z = torch.zeros(1, 3, dtype=torch.float64)
    _, info = c.act(0, obs, Reference(z, z, z))
    assert set(info) == {"s", "z_st"}
