"""CyberShip II plant (paper eq. 1, D1-D6): matrices at hand-computed states, frame maps,
the fast derivative against the explicit-matrix one, RK4 against scipy."""

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from acship.plant.cybership2 import (
    CyberShip2,
    ShipParams,
    coriolis,
    coriolis_times,
    damping_matrix,
    damping_times,
    derivative,
    derivative_reference,
    rk4_step,
)
from acship.plant.gnc import body_to_inertial, inertial_to_body, rotation

F64 = torch.float64
FRAMES = ("paper-eq1", "inertial-force", "body-force")


def t64(*rows):
    return torch.tensor(rows, dtype=F64)


# --------------------------------------------------------------------------
# D1: inertia presets
# --------------------------------------------------------------------------

def test_inertia_paper_preset_entries():
    M = ShipParams.build("paper").M
    # paper Sect. 3, printed matrix
    expected = [[25.8, 0, 0], [0, 33.8, 1.0115], [0, 1.0115, 2.76]]
    assert M.numpy() == pytest.approx(np.array(expected), abs=0)


def test_inertia_skjetne2004_preset_from_table_1():
    M = ShipParams.build("skjetne2004").M
    # D1: m = 23.8, Iz = 1.76, xg = 0.046, Xudot = -2, Yvdot = -10, Yrdot = 0, Nrdot = -1
    assert M[0, 0].item() == pytest.approx(23.8 + 2.0, abs=1e-12)        # m - Xudot = 25.8
    assert M[1, 1].item() == pytest.approx(23.8 + 10.0, abs=1e-12)       # m - Yvdot = 33.8
    assert M[1, 2].item() == pytest.approx(1.0948, abs=1e-12)            # m xg - Yrdot
    assert M[2, 1].item() == pytest.approx(1.0948, abs=1e-12)
    assert M[2, 2].item() == pytest.approx(1.76 + 1.0, abs=1e-12)        # Iz - Nrdot = 2.76
    assert M[0, 1].item() == M[0, 2].item() == 0.0


def test_user_inertia_scale_and_matrix():
    # a loaded ship: every inertia entry 1.5 times the paper's (D1, user-given parameters)
    M = ShipParams.build("paper", inertia_scale=1.5).M
    assert M[0, 0].item() == pytest.approx(38.7) and M[1, 2].item() == pytest.approx(1.51725)
    user = [[30.0, 0, 0], [0, 40.0, 0.5], [0, 0.5, 3.0]]
    p = ShipParams.build("paper", inertia_matrix=user)
    assert p.M.tolist() == user
    assert (p.M @ p.Minv).numpy() == pytest.approx(np.eye(3), abs=1e-14)


@pytest.mark.parametrize("bad, word", [
    ([[30.0, 0, 0], [0, 40.0, 0.5], [0, 0.7, 3.0]], "symmetric"),
    ([[30.0, 1.0, 0], [1.0, 40.0, 0.5], [0, 0.5, 3.0]], "m12"),
    ([[30.0, 0, 0], [0, -40.0, 0.5], [0, 0.5, 3.0]], "positive definite"),
])
def test_user_inertia_rejected(bad, word):
    with pytest.raises(ValueError, match=word):
        ShipParams.build("paper", inertia_matrix=bad)


# --------------------------------------------------------------------------
# D2: Coriolis
# --------------------------------------------------------------------------

def test_coriolis_entries_by_hand():
    M = ShipParams.build("paper").M
    nu = t64([0.5, -0.2, 0.1])
    C = coriolis(M, nu)[0]
    a = 33.8 * -0.2 + 1.0115 * 0.1       # m22 v + m23 r = -6.65885
    b = 25.8 * 0.5                       # m11 u = 12.9
    expected = [[0, 0, -a], [0, 0, b], [a, -b, 0]]
    assert C.numpy() == pytest.approx(np.array(expected), abs=1e-12)
    assert -a == pytest.approx(6.65885, abs=1e-12)


@pytest.mark.parametrize("preset", ["paper", "skjetne2004"])
def test_coriolis_is_skew_and_does_no_work(preset):
    M = ShipParams.build(preset).M
    g = torch.Generator().manual_seed(1)
    nu = 2.0 * torch.randn(1000, 3, generator=g, dtype=F64)
    C = coriolis(M, nu)
    assert torch.allclose(C, -C.transpose(-1, -2), atol=0)
    power = torch.einsum("bi,bij,bj->b", nu, C, nu)           # nu^T C(nu) nu
    assert power.abs().max().item() < 1e-12
    assert torch.allclose(coriolis_times(M, nu), (C @ nu[..., None])[..., 0], atol=1e-12)


# --------------------------------------------------------------------------
# D3: damping entries at a hand-computed state
# --------------------------------------------------------------------------

# nu = (u, v, r) = (0.5, -0.2, 0.1): |u| = 0.5, u^2 = 0.25, |v| = 0.2, |r| = 0.1
DAMPING_BY_HAND = {
    # eq. 52 as printed
    "paper": dict(
        d11=0.72 + 1.33 * 0.5 + 5.87 * 0.25,          # 2.8525
        d22=0.8896 + 36.5 * 0.2 + 0.805 * 0.1,        # 8.2701
        d23=7.25 + 0.8451 * 0.2 + 3.45 * 0.1,         # 7.76402
        d32=0.0313 + 3.96 * 0.2 + 0.13 * 0.1,         # 0.8363
        d33=1.9 - 0.08 * 0.2 + 0.75 * 0.1,            # 1.959
    ),
    # D3 skjetne2004 (d32 negative)
    "skjetne2004": dict(
        d11=0.72253 + 1.32742 * 0.5 + 5.86643 * 0.25,     # 2.8528475
        d22=0.88965 + 36.47287 * 0.2 + 0.805 * 0.1,       # 8.264724
        d23=7.250 + 0.845 * 0.2 + 3.450 * 0.1,            # 7.764
        d32=-0.0313 - 3.95645 * 0.2 - 0.130 * 0.1,        # -0.83559
        d33=1.900 - 0.080 * 0.2 + 0.750 * 0.1,            # 1.959
    ),
}
DAMPING_DECIMALS = {"paper": dict(d11=2.8525, d22=8.2701, d23=7.76402, d32=0.8363, d33=1.959),
                    "skjetne2004": dict(d11=2.8528475, d22=8.264724, d23=7.764, d32=-0.83559, d33=1.959)}


@pytest.mark.parametrize("preset", ["paper", "skjetne2004"])
def test_damping_entries_by_hand(preset):
    coef = ShipParams.build("paper", preset).damping
    nu = t64([0.5, -0.2, 0.1])
    D = damping_matrix(coef, nu)[0]
    d = DAMPING_BY_HAND[preset]
    for k, v in d.items():
        assert v == pytest.approx(DAMPING_DECIMALS[preset][k], abs=1e-12)
    expected = [[d["d11"], 0, 0], [0, d["d22"], d["d23"]], [0, d["d32"], d["d33"]]]
    assert D.numpy() == pytest.approx(np.array(expected), abs=1e-12)
    # D(nu) nu, expanded by hand
    Dn = damping_times(coef, nu)[0].tolist()
    assert Dn == pytest.approx([d["d11"] * 0.5, d["d22"] * -0.2 + d["d23"] * 0.1,
                                d["d32"] * -0.2 + d["d33"] * 0.1], abs=1e-12)


def test_damping_user_override():
    coef = ShipParams.build("paper", "paper", damping_coefficients={"d11": [1.0, 2.0, 3.0]}).damping
    D = damping_matrix(coef, t64([-0.5, 0.0, 0.0]))[0]
    assert D[0, 0].item() == pytest.approx(1.0 + 2.0 * 0.5 + 3.0 * 0.25)
    assert D[1, 1].item() == pytest.approx(0.8896)   # other entries keep the preset


def test_damping_matches_batched_matrix_product():
    coef = ShipParams.build().damping
    nu = torch.randn(200, 3, generator=torch.Generator().manual_seed(2), dtype=F64)
    assert torch.allclose(damping_times(coef, nu), (damping_matrix(coef, nu) @ nu[..., None])[..., 0],
                          atol=1e-12)


# --------------------------------------------------------------------------
# Frames: eta_dot = R(psi) nu, D4, D5
# --------------------------------------------------------------------------

def test_rotation_and_eta_dot_by_hand():
    psi = torch.tensor([math.pi / 6], dtype=F64)
    nu = t64([1.0, 2.0, 0.3])
    # cos 30 = 0.8660254, sin 30 = 0.5
    expected = [0.8660254037844386 * 1 - 0.5 * 2, 0.5 * 1 + 0.8660254037844386 * 2, 0.3]
    assert body_to_inertial(psi, nu)[0].tolist() == pytest.approx(expected, abs=1e-14)
    assert (rotation(psi) @ nu[..., None])[0, :, 0].tolist() == pytest.approx(expected, abs=1e-14)
    assert inertial_to_body(psi, body_to_inertial(psi, nu))[0].tolist() == pytest.approx(nu[0].tolist(),
                                                                                         abs=1e-14)
    params = ShipParams.build()
    eta = t64([1.0, -2.0, math.pi / 6])
    eta_dot, _ = derivative(params, "paper-eq1", eta, nu, torch.zeros(1, 3, dtype=F64),
                            torch.zeros(1, 3, dtype=F64))
    assert eta_dot[0].tolist() == pytest.approx(expected, abs=1e-14)


def test_rotation_orthogonal_batch():
    psi = torch.linspace(-7, 7, 50, dtype=F64)
    R = rotation(psi)
    eye = torch.eye(3, dtype=F64).expand(50, 3, 3)
    assert torch.allclose(R @ R.transpose(-1, -2), eye, atol=1e-14)


@pytest.mark.parametrize("frame", FRAMES)
def test_frames_at_rest_by_hand(frame):
    """At nu = 0, U = 0: nu_dot = M^-1 tau_env with tau_env of D5."""
    params = ShipParams.build()
    psi = 0.7
    c, s = math.cos(psi), math.sin(psi)
    gamma = [0.3, -0.2, 0.1]
    RT_gamma = np.array([c * 0.3 + s * -0.2, -s * 0.3 + c * -0.2, 0.1])       # R(psi)^T Gamma
    M = np.array(params.M.tolist())
    tau_env = {"paper-eq1": M @ RT_gamma, "inertial-force": RT_gamma, "body-force": np.array(gamma)}[frame]
    eta = t64([0.0, 0.0, psi])
    _, nu_dot = derivative(params, frame, eta, torch.zeros(1, 3, dtype=F64), torch.zeros(1, 3, dtype=F64),
                           t64(gamma))
    assert nu_dot[0].numpy() == pytest.approx(np.linalg.solve(M, tau_env), abs=1e-14)
    if frame == "paper-eq1":  # Gamma is an inertial acceleration: nu_dot = R^T Gamma
        assert nu_dot[0].numpy() == pytest.approx(RT_gamma, abs=1e-14)


def test_input_is_inertial_frame():
    """D4: tau = R(psi)^T U; at rest with psi = pi/2, U = (1, 0, 0) pushes the ship sideways (-v)."""
    params = ShipParams.build(inertia_matrix=[[2.0, 0, 0], [0, 4.0, 0], [0, 0, 1.0]])
    eta = t64([0.0, 0.0, math.pi / 2])
    _, nu_dot = derivative(params, "paper-eq1", eta, torch.zeros(1, 3, dtype=F64), t64([1.0, 0.0, 0.0]),
                           torch.zeros(1, 3, dtype=F64))
    assert nu_dot[0].tolist() == pytest.approx([0.0, -1.0 / 4.0, 0.0], abs=1e-15)


@pytest.mark.parametrize("preset", ["paper", "skjetne2004"])
@pytest.mark.parametrize("frame", FRAMES)
def test_fast_derivative_equals_explicit_matrices(frame, preset):
    params = ShipParams.build(preset, preset)
    g = torch.Generator().manual_seed(3)
    B = 64
    eta = torch.randn(B, 3, generator=g, dtype=F64) * torch.tensor([5.0, 5.0, 4.0], dtype=F64)
    nu = torch.randn(B, 3, generator=g, dtype=F64)
    U = 10 * torch.randn(B, 3, generator=g, dtype=F64)
    gamma = torch.randn(B, 3, generator=g, dtype=F64)
    e1, n1 = derivative(params, frame, eta, nu, U, gamma)
    e2, n2 = derivative_reference(params, frame, eta, nu, U, gamma)
    assert torch.allclose(e1, e2, rtol=0, atol=1e-13)
    assert torch.allclose(n1, n2, rtol=0, atol=1e-12)


def test_float32_selectable():
    p64 = ShipParams.build()
    p32 = ShipParams.build(dtype=torch.float32)
    assert p32.M.dtype == torch.float32
    g = torch.Generator().manual_seed(4)
    eta, nu, U, gam = (torch.randn(8, 3, generator=g, dtype=F64) for _ in range(4))
    e64, n64 = rk4_step(p64, "paper-eq1", eta, nu, U, gam, 0.02)
    e32, n32 = rk4_step(p32, "paper-eq1", eta.float(), nu.float(), U.float(), gam.float(), 0.02)
    assert e32.dtype == n32.dtype == torch.float32
    assert torch.allclose(e32.double(), e64, atol=1e-5) and torch.allclose(n32.double(), n64, atol=1e-5)


def test_bad_frame_and_substeps():
    params = ShipParams.build()
    with pytest.raises(ValueError, match="disturbance.frame"):
        CyberShip2(params, "sideways")
    with pytest.raises(ValueError, match="sim.substeps"):
        CyberShip2(params, "paper-eq1", substeps=0)


# --------------------------------------------------------------------------
# D6: RK4 against scipy
# --------------------------------------------------------------------------

# An independent numpy right-hand side of eq. 1 (D1-D5 written out as matrices).
M_PAPER = np.array([[25.8, 0, 0], [0, 33.8, 1.0115], [0, 1.0115, 2.76]])


def rhs_numpy(t, x, U, gamma):
    psi = x[2]
    u, v, r = x[3:]
    c, s = math.cos(psi), math.sin(psi)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    m11, m22, m23 = M_PAPER[0, 0], M_PAPER[1, 1], M_PAPER[1, 2]
    C = np.array([[0, 0, -m22 * v - m23 * r], [0, 0, m11 * u], [m22 * v + m23 * r, -m11 * u, 0]])
    au, av, ar = abs(u), abs(v), abs(r)
    D = np.array([[0.72 + 1.33 * au + 5.87 * u * u, 0, 0],
                  [0, 0.8896 + 36.5 * av + 0.805 * ar, 7.25 + 0.8451 * av + 3.45 * ar],
                  [0, 0.0313 + 3.96 * av + 0.13 * ar, 1.9 - 0.08 * av + 0.75 * ar]])
    nu = x[3:]
    tau = R.T @ U + M_PAPER @ (R.T @ gamma)                 # D4, D5 paper-eq1
    return np.concatenate([R @ nu, np.linalg.solve(M_PAPER, tau - C @ nu - D @ nu)])


# u, v, r stay > 0 over [0, 1] s with this held input (checked below), so RK4 is 4th order (D6)
ETA0, NU0 = [0.0, 0.0, 0.3], [0.4, 0.1, 0.05]
U_HELD, GAMMA_HELD = [8.0, 4.0, 0.6], [0.1, 0.05, 0.02]


def rk4_run(h, n, substeps=1):
    params = ShipParams.build()
    eta, nu = t64(ETA0), t64(NU0)
    U, gam = t64(U_HELD), t64(GAMMA_HELD)
    nu_min = nu.clone()
    for _ in range(n):
        eta, nu = rk4_step(params, "paper-eq1", eta, nu, U, gam, h, substeps)
        nu_min = torch.minimum(nu_min, nu)
    return np.concatenate([eta[0].numpy(), nu[0].numpy()]), nu_min[0].numpy()


@pytest.fixture(scope="module")
def scipy_reference():
    sol = solve_ivp(rhs_numpy, (0.0, 1.0), ETA0 + NU0, method="DOP853", rtol=1e-12, atol=1e-14,
                    args=(np.array(U_HELD), np.array(GAMMA_HELD)), dense_output=True)
    assert sol.success
    ts = np.linspace(0, 1, 201)
    assert (sol.sol(ts)[3:] > 0).all()   # no sign change of u, v, r: no |.| kink (D6)
    return sol.y[:, -1]


def test_rk4_matches_solve_ivp(scipy_reference):
    x, nu_min = rk4_run(0.02, 50)           # 50 control steps of h = 0.02: 1 s
    assert (nu_min > 0).all()
    # reference loose rtol 1e-10 as the issue asks, and the tight one
    sol = solve_ivp(rhs_numpy, (0.0, 1.0), ETA0 + NU0, method="DOP853", rtol=1e-10, atol=1e-13,
                    args=(np.array(U_HELD), np.array(GAMMA_HELD)))
    # RK4's global error at h = 0.02 over 1 s is about 2.5e-10 here (O(h^4)); the reference's is < 1e-12
    assert np.abs(x - sol.y[:, -1]).max() < 2e-9
    assert np.abs(x - scipy_reference).max() < 2e-9


def test_rk4_fourth_order(scipy_reference):
    err_h = np.abs(rk4_run(0.02, 50)[0] - scipy_reference).max()
    err_h2 = np.abs(rk4_run(0.01, 100)[0] - scipy_reference).max()
    ratio = err_h / err_h2
    assert err_h2 > 1e-12            # well above the reference's own error (about 2e-14)
    assert 14.0 < ratio < 18.0, ratio   # 2^4 = 16


def test_substeps_equal_half_steps():
    params = ShipParams.build()
    g = torch.Generator().manual_seed(5)
    eta, nu, U, gam = (torch.randn(6, 3, generator=g, dtype=F64) for _ in range(4))
    e2, n2 = rk4_step(params, "inertial-force", eta, nu, U, gam, 0.02, substeps=2)
    e, n = rk4_step(params, "inertial-force", eta, nu, U, gam, 0.01)
    e, n = rk4_step(params, "inertial-force", e, n, U, gam, 0.01)
    assert torch.equal(e2, e) and torch.equal(n2, n)
    plant = CyberShip2(params, "inertial-force", substeps=2)
    e3, n3 = plant.step(eta, nu, U, gam, 0.02)
    assert torch.equal(e3, e) and torch.equal(n3, n)


def test_psi_continuous_not_wrapped():
    params = ShipParams.build(inertia_matrix=[[25.8, 0, 0], [0, 33.8, 0], [0, 0, 2.76]])
    eta = t64([0.0, 0.0, math.pi - 0.01])
    nu = t64([0.0, 0.0, 1.0])
    eta, nu = rk4_step(params, "paper-eq1", eta, nu, torch.zeros(1, 3, dtype=F64),
                       torch.zeros(1, 3, dtype=F64), 0.02)
    assert eta[0, 2].item() > math.pi     # passes pi without wrapping (D6)
