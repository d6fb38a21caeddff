"""Golden vectors of the kernel's actuators: each piece (csrc/fused.cpp), called alone through its
exported ``fused_golden_*`` function at seeded random inputs, against the Python model it mirrors
(acship/plant/actuators/limits.py, cybership2.py) to 1e-13 in float64.

- the actuator step of the control step (LOOP step 2): tau_dem = R(psi)^T U, the model's apply with
  its state carried over several steps, U_app = R(psi) tau_app, the saturated flag and the recorded
  commands, against ``Limits.apply`` / ``CyberShip2Actuators.apply`` with the rotation of
  acship/plant/gnc.py;
- CyberShip II's allocation alone (the box of the current state and the clipped weighted
  pseudo-inverse) against ``CyberShip2Actuators.box`` and ``pseudo_inverse``;
- the plant derivative and one RK4 step with the force held in the body frame, against the Python
  derivative with that force rotated into U = R(psi) tau at each RK4 stage (the same equations,
  computed another way).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_fused_golden import FRAMES, N, arrays, call, close, plant_arrays, ship, states

from acship.fused.actuation import RECORD_FIELDS, actuator_values, kernel_actuator
from acship.plant.actuators import build_actuator
from acship.plant.actuators.cybership2 import max_forces
from acship.plant.cybership2 import derivative
from acship.plant.gnc import body_to_inertial, inertial_to_body

T64 = torch.float64

#: the models and parameters the golden vectors run: every limit active somewhere, and none
LIMITS_PARAMS = [
    {"max": [30.0, 20.0, 5.0], "rate_max": [400.0, 300.0, 60.0], "time_constant": [0.1, 0.0, 0.35]},
    {"max": [12.0, 8.0, 3.0]},
    {"rate_max": [50.0, 80.0, 10.0], "time_constant": [0.02, 0.5, 1.0]},
]
CS2_PARAMS = [
    {},
    {"n_rate_max": 12.0, "delta_rate_deg": 40.0, "weights": [1.0, 1.0, 4.0, 0.5, 0.5]},
    {"delta_max_deg": 20.0, "n_max": 25.0, "n3_max": 30.0, "rtol": 1e-3, "atol": 1e-3},
]


def act_arrays(kind: str, params: dict):
    """(model, ip, dp): the Python model and the kernel's parameter arrays for it (acship.fused.actuation)."""
    model = build_actuator(kind, params)
    ints, floats = actuator_values(kind, model.params)
    ip, dp = arrays(**ints, **floats, h=0.02)
    return model, ip, dp


def demands(rng, kind: str, n=N):
    """(U, eta, nu): inertial demands of the size the model saturates at now and then, headings over
    several turns, surge speeds of either sign."""
    scale = 4.0 if kind == "cybership2" else 25.0
    U = rng.normal(0, scale, (n, 3)) * [1, 1, 0.3]
    eta = rng.uniform(-3, 3, (n, 3)) * [1, 1, 4]
    nu = rng.uniform(-0.6, 1.2, (n, 3)) * [1, 0.3, 0.5]
    return U, eta, nu


CASES = [("limits", p) for p in LIMITS_PARAMS] + [("cybership2", p) for p in CS2_PARAMS]


@pytest.mark.parametrize("kind,params", CASES, ids=lambda x: x if isinstance(x, str) else "+".join(x) or "defaults")
def test_actuator_step(lib, kind, params):
    """Twelve steps of the actuator with its state carried (rate limits and lag at work), every value."""
    rng = np.random.default_rng(811 + len(params) + len(kind))
    model, ip, dp = act_arrays(kind, params)
    h = 0.02
    model.reset(N, T64, "cpu")
    state = np.zeros((N, 6))
    n_rec = sum(s for _, s in RECORD_FIELDS[kind])
    sat_seen = []
    for k in range(12):
        U, eta, nu = demands(rng, kind)
        if k % 4 == 3:
            U *= 0.05                                      # small demands: within the bounds
        tau_d_py = inertial_to_body(torch.from_numpy(eta[:, 2]), torch.from_numpy(U))
        tau_a_py, info = model.apply(k, tau_d_py, torch.from_numpy(nu), h)
        U_a_py = body_to_inertial(torch.from_numpy(eta[:, 2]), tau_a_py)
        td, ta, ua = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
        sat, rec = np.empty(N), np.empty((N, 10))
        assert call(lib, "fused_golden_actuator", ip, dp, N, U, eta, nu, state, td, ta, ua, sat, rec) == 0
        close(td, tau_d_py.numpy())
        close(ta, tau_a_py.numpy())
        close(ua, U_a_py.numpy())
        np.testing.assert_array_equal(sat == 1, info["saturated"].numpy())
        off = 0
        for name, size in RECORD_FIELDS[kind]:
            close(rec[:, off:off + size], info[name].numpy())
            off += size
        assert off == n_rec
        sat_seen.append(info["saturated"].numpy())
    seen = np.array(sat_seen)
    assert seen.any()
    if "n_rate_max" not in params:                         # fresh random demands each step: always behind
        assert not seen.all()                              # both sides of the flag taken
    if kind == "limits":
        close(state[:, :3], model.r.numpy())
        close(state[:, 3:], model.x.numpy())
    else:
        close(state[:, :3], model.n.numpy())
        close(state[:, 3:5], model.delta.numpy())


@pytest.mark.parametrize("params", CS2_PARAMS, ids=lambda p: "+".join(p) or "defaults")
def test_cybership2_allocation(lib, params):
    """The box at surge speed u and shaft speeds n, and f = clip(B_w^+ tau, lo, hi): the forces the
    model allocates before its rate limits."""
    rng = np.random.default_rng(909 + len(params))
    model, ip, dp = act_arrays("cybership2", params)
    model.reset(N, T64, "cpu")
    p = model.params
    tau = rng.normal(0, 3, (N, 3)) * [1, 1, 0.3]
    u = rng.uniform(-0.6, 1.5, N)
    u[:3] = 0.0
    nstate = rng.uniform(-1, 1, (N, 3)) * [p.n_max, p.n_max, p.n3_max]
    model.n = torch.from_numpy(nstate.copy())
    lo_py, hi_py = model.box(torch.from_numpy(u))
    f_py = torch.minimum(torch.maximum(torch.from_numpy(tau) @ model.pinv_T, lo_py), hi_py)
    f, lo, hi = np.empty((N, 5)), np.empty((N, 5)), np.empty((N, 5))
    call(lib, "fused_golden_allocation", ip, dp, N, tau, u, nstate, f, lo, hi)
    close(lo, lo_py.numpy())
    close(hi, hi_py.numpy())
    close(f, f_py.numpy())
    clipped = (f_py == lo_py) | (f_py == hi_py)
    assert clipped.any() and not clipped.all()
    # unclipped ships: B_c f = tau exactly (the weighted pseudo-inverse meets the demand; Sec. 11.2.2)
    free = ~clipped.numpy().any(-1)
    Bc = np.asarray(dp[_slice("cs2_Bc")]).reshape(3, 5)
    close((f @ Bc.T)[free], tau[free], 1e-12)


def _slice(name):
    from acship.fused import abi

    off = abi.float_offset(name)
    return slice(off, off + dict(abi.FLOAT_PARAMS)[name])


def test_cybership2_box_against_hand_values(lib):
    """At rest (u = 0, shafts at rest) the box is the thrust at +-n_max, the bow thruster at n3_max and
    no rudder lift (no slipstream), each from the formulas of Skjetne et al. (2004) by hand; the
    largest surge force is max_forces' (2 T_nn+ n_max^2)."""
    model, ip, dp = act_arrays("cybership2", {})
    p = model.params
    f, lo, hi = np.empty((1, 5)), np.empty((1, 5)), np.empty((1, 5))
    call(lib, "fused_golden_allocation", ip, dp, 1, np.array([[100.0, 0.0, 0.0]]), np.zeros(1), np.zeros((1, 3)), f,
         lo, hi)
    Tp, Tm, T3 = p.T_nn_p * p.n_max ** 2, -p.T_nn_m * p.n_max ** 2, p.T_n3n3 * p.n3_max ** 2
    close(hi, [[Tp, Tp, T3, 0.0, 0.0]])
    close(lo, [[Tm, Tm, -T3, 0.0, 0.0]])
    assert f[0, 0] == hi[0, 0] and f[0, 1] == hi[0, 1]
    close(2 * Tp, max_forces(p)["surge"])


@pytest.mark.parametrize("frame", FRAMES)
def test_derivative_and_rk4_with_the_force_held_in_the_body_frame(lib, frame):
    """The body-frame input: the derivative equals the Python derivative with U = R(psi) tau (the
    same force); one RK4 step equals an RK4 written here over the Python derivative with
    U = R(psi_stage) tau at each stage (the force turns with the hull)."""
    rng = np.random.default_rng(1001 + FRAMES.index(frame))
    params = ship("paper", 1.0)
    h, substeps = 0.05, 2
    ip, dp = plant_arrays(params, frame, h=h, substeps=substeps)
    eta, nu, tb, G = states(rng)
    ke, kn = np.empty((N, 3)), np.empty((N, 3))
    call(lib, "fused_golden_derivative_body", ip, dp, N, eta, nu, tb, G, ke, kn)
    te, tn, tt, tg = (torch.from_numpy(x) for x in (eta, nu, tb, G))

    def f(e, v):
        return derivative(params, frame, e, v, body_to_inertial(e[:, 2], tt), tg)

    we, wn = f(te, tn)
    close(ke, we.numpy())
    close(kn, wn.numpy())
    eo, no = np.empty((N, 3)), np.empty((N, 3))
    call(lib, "fused_golden_rk4_body", ip, dp, N, eta, nu, tb, G, eo, no)
    dt = h / substeps
    e, v = te, tn
    for _ in range(substeps):                              # classical RK4 (D6)
        k1 = f(e, v)
        k2 = f(e + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1])
        k3 = f(e + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1])
        k4 = f(e + dt * k3[0], v + dt * k3[1])
        e = e + dt / 6 * (k1[0] + 2 * (k2[0] + k3[0]) + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * (k2[1] + k3[1]) + k4[1])
    close(eo, e.numpy())
    close(no, v.numpy())


def test_ideal_kind_has_no_actuator_step(lib):
    """The ideal kind is no actuator in the kernel (the control step's unchanged path)."""
    ints, floats = actuator_values("ideal", None)
    ip, dp = arrays(**ints, **floats)
    z = np.zeros((1, 3))
    assert call(lib, "fused_golden_actuator", ip, dp, 1, z, z, z, np.zeros((1, 6)), z.copy(), z.copy(), z.copy(),
                np.zeros(1), np.zeros((1, 10))) == -1


def test_kernel_actuator_predicate():
    """The kernel runs ideal, limits and cybership2 with 'pinv'; the 'qp' allocation and other kinds not."""
    assert kernel_actuator("limits", build_actuator("limits", {}).params) == (True, "")
    assert kernel_actuator("cybership2", build_actuator("cybership2", {}).params) == (True, "")
    ok, why = kernel_actuator("cybership2", build_actuator("cybership2", {}).Params(allocation="qp"))
    assert not ok and "actuators.params.allocation" in why
    ok, why = kernel_actuator("thrusters9", None)
    assert not ok and "actuators.kind" in why
    assert math.isinf(build_actuator("limits", {}).params.max[0])


# --------------------------------------------------------------------------- whole episodes
EPISODE_ACTUATORS = {
    "limits": ['actuators.kind="limits"',
               "actuators.params={max=[30.0, 25.0, 6.0], rate_max=[300.0, 250.0, 60.0], "
               "time_constant=[0.1, 0.0, 0.2]}"],
    "cybership2": ['actuators.kind="cybership2"', "actuators.params={n_rate_max=20.0, delta_rate_deg=30.0}"],
}
EPISODE_TOL = 1e-10
#: CyberShip II's inputs and commands: the rudder angle inverts the lift on its monotone branch, whose root has an
#: infinite slope at the lift peak where a saturated rudder sits; rudder_angle (and the kernel) take the peak angle
#: itself there (docs/ACTUATORS.md), so a last-bit difference upstream does not become sqrt(eps) in delta
CS2_INPUT_TOL = 1e-10


def _episode(case: str, sets: list, engine: str):
    from acship.config import load_config
    from acship.engine.runner import simulate

    return simulate(load_config(f"research/configs/{case}.toml", sets + [f'engine="{engine}"'], batch=3, seed=4))


@pytest.mark.parametrize("tde", ["own", "applied"])
@pytest.mark.parametrize("case", ["case1_tdc", "case2_actdc"])
@pytest.mark.parametrize("actuator", list(EPISODE_ACTUATORS))
def test_kernel_episode_with_actuators_equals_eager(lib, actuator, case, tde):
    """An 8 s episode (400 steps; the noise from 6 s on) of 3 ships with the actuator on, TDC and AC-TDC,
    each D16 recursion: the states and every per-ship metric (D31, the saturation share, the applied
    input's TV) to 1e-10; the inputs and commands (U, tau_demand, tau_applied, U_applied, saturated, the
    actuator's record fields) to 1e-10 for limits, CS2_INPUT_TOL for CyberShip II's."""
    sets = EPISODE_ACTUATORS[actuator] + ["sim.duration=8.0", f"controller.tde_recursion='{tde}'"]
    eager = _episode(case, sets, "eager")
    fused = _episode(case, sets, "fused")
    assert fused.extra.get("learner_implementation", "fused") == "fused"
    names = ["eta", "nu", "U", "u_tdc", "tau_demand", "tau_applied", "U_applied", "saturated"]
    names += [n for n, _ in RECORD_FIELDS[actuator]]
    for name in names:
        got, want = np.asarray(fused.arrays[name], dtype=np.float64), np.asarray(eager.arrays[name], dtype=np.float64)
        tol = EPISODE_TOL if name in ("eta", "nu") or actuator == "limits" else CS2_INPUT_TOL
        close(got, want, tol)
    for key, want in eager.per_ship.items():
        if key in fused.per_ship:
            close(fused.per_ship[key], want, EPISODE_TOL)
    for key in ("saturation_all", "saturation_after", "tv_applied_all", "tv_applied_after"):
        assert key in fused.per_ship
    sat = eager.per_ship["saturation_all"]
    assert (sat > 0).all()                                 # the actuator cut the demand
    if actuator == "limits":
        assert (sat < 1).all()                             # ... not always (CyberShip II's: the paper's
                                                           # demand is beyond its thrusters, always cut)
