"""Domain randomisation (acship.plant.randomise): the per-ship plant against eq. 1 as written, the
draws' seeding and ranges, every training path taking it, the evaluation configs, and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from acship.cli import main
from acship.config import load_config
from acship.engine.build import build_parts
from acship.engine.runner import Simulation
from acship.plant.cybership2 import CyberShip2, ShipParams, derivative_reference, rk4_step
from acship.plant.randomise import (
    DRAW_COLUMNS,
    RandomisedCyberShip2,
    ShipFactors,
    UniformRandomisation,
    draw_uniforms,
    randomised_plant,
    shifted_config,
    split_inertia,
    unrandomised_config,
)

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "research" / "configs" / "case1_tdc.toml"
CASE1_ACTDC = ROOT / "research" / "configs" / "case1_actdc.toml"
UNIFORM = ['randomise.kind="uniform"']


def cfg_of(extra=(), path=CASE1, **kw):
    return load_config(path, ['engine="eager"', "sim.duration=1.0", *extra], **kw)


def random_state(B, gen):
    eta = torch.randn(B, 3, generator=gen, dtype=torch.float64)
    nu = 0.5 * torch.randn(B, 3, generator=gen, dtype=torch.float64)
    U = 3.0 * torch.randn(B, 3, generator=gen, dtype=torch.float64)
    gamma = torch.randn(B, 3, generator=gen, dtype=torch.float64)
    return eta, nu, U, gamma


# ------------------------------------------------------------------ the plant
@pytest.mark.parametrize("frame", ["paper-eq1", "inertial-force", "body-force"])
def test_derivative_equals_eq1_as_written_ship_by_ship(frame):
    """Each ship's (eta_dot, nu_dot) = cybership2.derivative_reference with that ship's M_b, D_b
    (explicit C(nu), D(nu) matrices and a linear solve), for every D5 frame."""
    cfg = cfg_of([*UNIFORM, f'disturbance.frame="{frame}"'], batch=6)
    plant = randomised_plant(cfg, ShipParams.from_config(cfg.plant, torch.float64, "cpu"))
    plant.reset(6, seed=3, episode=2)
    eta, nu, U, gamma = random_state(6, torch.Generator().manual_seed(0))
    ed, nd = plant.derivative(eta, nu, U, gamma)
    for b in range(6):
        er, nr = derivative_reference(plant.params.ship(b), frame, eta[b:b + 1], nu[b:b + 1], U[b:b + 1],
                                      gamma[b:b + 1])
        torch.testing.assert_close(ed[b:b + 1], er, rtol=1e-13, atol=1e-13)
        torch.testing.assert_close(nd[b:b + 1], nr, rtol=1e-12, atol=1e-12)
    # the ships differ: the draws did something
    assert len({float(plant.params.M[b, 0, 0]) for b in range(6)}) == 6


def test_inertia_of_known_factors_by_hand():
    """M_i = M_RB(s_m, s_I) + s_a M_A for the paper preset: M_RB = [[23.8, 0, 0], [0, 23.8, 1.0115],
    [0, 1.0115, 1.76]], M_A = diag(2, 10, 1) (Skjetne et al. 2004, Table 1)."""
    cfg = cfg_of(UNIFORM)
    plant = randomised_plant(cfg, ShipParams.from_config(cfg.plant, torch.float64, "cpu"))
    t = (lambda x: torch.tensor(x, dtype=torch.float64))
    f = ShipFactors(t([1.2]), t([0.9]), t([0.5]), t([[0.5, 1.0, 1.5, 2.0, 0.75]]), t([[1.0, 1.0, 1.0]]))
    plant.randomiser.factors = lambda u: f
    plant._set(torch.zeros(1, len(DRAW_COLUMNS), dtype=torch.float64))
    M = plant.params.M[0]
    hand = torch.tensor([[23.8 * 1.2 + 1.0, 0, 0], [0, 23.8 * 1.2 + 5.0, 1.0115 * 1.2],
                         [0, 1.0115 * 1.2, 1.76 * 0.9 + 0.5]], dtype=torch.float64)
    torch.testing.assert_close(M, hand, rtol=1e-15, atol=1e-14)
    torch.testing.assert_close(plant.params.Minv[0], torch.linalg.inv(hand), rtol=1e-13, atol=1e-13)
    D = plant.params.damping[0]
    torch.testing.assert_close(D[0], 0.5 * torch.tensor([0.72, 1.33, 5.87], dtype=torch.float64))
    torch.testing.assert_close(D[4], 0.75 * torch.tensor([1.9, -0.08, 0.75], dtype=torch.float64))


def test_unit_factors_are_the_nominal_ship():
    """Point ranges [1, 1]: one RK4 step equals the nominal plant's (rk4_step) to rounding."""
    ones = [f"randomise.params.{k}=[1, 1]" for k in ("mass", "inertia", "added_mass", "damping")]
    cfg = cfg_of([*UNIFORM, *ones, "plant.inertia_scale=1.3"], batch=4)
    params = ShipParams.from_config(cfg.plant, torch.float64, "cpu")
    plant = randomised_plant(cfg, params)
    plant.reset(4, seed=0)
    eta, nu, U, gamma = random_state(4, torch.Generator().manual_seed(1))
    got = plant.step(eta, nu, U, gamma, 0.02)
    want = rk4_step(params, "paper-eq1", eta, nu, U, gamma, 0.02)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w, rtol=1e-14, atol=1e-14)


def test_default_is_off_and_builds_the_nominal_plant():
    cfg = load_config(CASE1)
    assert cfg.randomise.kind == "none" and cfg.randomise.params == {}
    parts = build_parts(cfg)
    assert type(parts.plant) is CyberShip2
    assert isinstance(build_parts(cfg_of(UNIFORM)).plant, RandomisedCyberShip2)


# ------------------------------------------------------------------ draws
def test_draws_are_seeded_per_ship_and_episode():
    a, b = draw_uniforms(5, 4, episode=0), draw_uniforms(5, 4, episode=0)
    assert torch.equal(a, b)                                   # same seed, same draws
    assert not torch.equal(a, draw_uniforms(5, 4, episode=1))  # episode e + 1 differs
    assert not torch.equal(a, draw_uniforms(6, 4, episode=0))  # another seed differs
    assert torch.equal(draw_uniforms(5, 7)[:4], a)            # ship i of a batch = ship i of a bigger one
    assert not torch.equal(a[0], a[1])                         # the ships differ


def test_ranges_are_respected_and_filled():
    r = {"mass": [0.9, 1.1], "inertia": [0.7, 0.8], "added_mass": [0.5, 1.0], "damping": [1.2, 1.6],
         "time_constant": [2.0, 3.0]}
    f = UniformRandomisation(r).factors(draw_uniforms(0, 2000))
    for name, t in (("mass", f.mass), ("inertia", f.inertia), ("added_mass", f.added_mass),
                    ("damping", f.damping), ("time_constant", f.time_constant)):
        lo, hi = r[name]
        assert float(t.min()) >= lo and float(t.max()) <= hi, name
        # uniform on [lo, hi]: the mean within 5 standard errors of (lo + hi) / 2, both ends reached within 1%
        se = (hi - lo) / math.sqrt(12 * t.numel())
        assert abs(float(t.mean()) - (lo + hi) / 2) < 5 * se, name
        assert float(t.min()) < lo + 0.01 * (hi - lo) and float(t.max()) > hi - 0.01 * (hi - lo), name
    assert not torch.equal(f.damping[:, 0], f.damping[:, 1])   # per-entry: own factor per D3 entry
    shared = UniformRandomisation({**r, "damping_draw": "shared"}).factors(draw_uniforms(0, 10)).damping
    assert torch.equal(shared, shared[:, :1].expand(-1, 5))


def test_ship_i_of_a_batch_equals_ship_i_alone():
    """Trajectories of the first 3 ships of a batch of 3 and of 5: bit for bit (draws, plant, noise)."""
    r3 = Simulation(cfg_of(UNIFORM, batch=3, seed=4)).run()
    r5 = Simulation(cfg_of(UNIFORM, batch=5, seed=4)).run()
    assert np.array_equal(r3.arrays["eta"], r5.arrays["eta"][:, :3])
    alone = Simulation(cfg_of(UNIFORM, batch=1, seed=4)).run()
    assert np.array_equal(alone.arrays["eta"][:, 0], r5.arrays["eta"][:, 0])


# ------------------------------------------------------------------ training paths
def test_actdc_training_episodes_redraw_the_ships():
    """run_episode (acship train / evaluate): without noise and learning frozen, two episodes of the
    nominal ship are equal; randomised, each episode runs the ships that episode's draws give, and
    the episodes differ."""
    from acship.control.base import build_controller
    from acship.training.episodes import run_episode

    quiet = ["disturbance.stochastic_windows=[]", "disturbance.stochastic_delta=[]"]

    def episodes(extra):
        cfg = cfg_of([*quiet, *extra], path=CASE1_ACTDC, batch=2)
        ctl = build_controller(cfg, seed=cfg.seed)
        return [run_episode(cfg, ctl, e, learning=False).arrays["eta"] for e in (0, 1)]

    nominal = episodes([])
    assert np.array_equal(nominal[0], nominal[1])
    rand = episodes(UNIFORM)
    assert not np.array_equal(rand[0], rand[1])
    sim = Simulation(cfg_of([*quiet, *UNIFORM], path=CASE1_ACTDC, batch=2), episode=1)
    sim.controller.set_learning(False)
    assert np.array_equal(sim.run().arrays["eta"], rand[1])
    assert torch.equal(sim.plant.u, draw_uniforms(sim.cfg.seed, 2, episode=1))


def test_gym_env_redraws_each_ship_at_its_reset():
    """Ship i of the vector env with reset(seed=s) has the draws of a one-ship run with seed s + i in
    its episode n; at its autoreset it gets episode n + 1's ship; the single env with seed s + i equals it."""
    gym = pytest.importorskip("gymnasium")
    from acship.rl import ENV_ID

    B, T, seed = 3, 5, 11
    config = {"sim": {"duration": T * 0.02}, "randomise": {"kind": "uniform"}}
    venv = gym.make_vec(ENV_ID, num_envs=B, vectorization_mode="vector_entry_point", case="case1", config=config)
    obs0, _ = venv.reset(seed=seed)
    plant = venv.unwrapped.core.plant if hasattr(venv, "unwrapped") else venv.core.plant
    for i in range(B):
        assert torch.equal(plant.u[i], draw_uniforms(seed + i, 1, episode=0)[0])
    acts = np.random.default_rng(0).uniform(-1, 1, (T + 3, B, 3)).astype(np.float32)
    Obs = [obs0] + [venv.step(a)[0] for a in acts]
    for i in range(B):   # after T steps the autoreset: episode 1's draws
        assert torch.equal(plant.u[i], draw_uniforms(seed + i, 1, episode=1)[0])
    env = gym.make(ENV_ID, case="case1", config=config)
    obs, _ = env.reset(seed=seed + 1)
    assert np.array_equal(obs, Obs[0][1])
    for k in range(T):
        obs, *_ = env.step(acts[k, 1])
        assert np.array_equal(obs, Obs[k + 1][1])
    # the randomised ship is not the nominal one: the same actions on the nominal env differ
    nominal = gym.make(ENV_ID, case="case1", config={"sim": {"duration": T * 0.02}})
    nominal.reset(seed=seed + 1)
    assert not np.array_equal(nominal.step(acts[0, 1])[0], Obs[1][1])


# ------------------------------------------------------------------ evaluation
def test_shifted_config_equals_the_nominal_plant_built_as_that_ship():
    """shifted_config(mass=1.2, added_mass=0.5, damping=0.8): every ship runs the ship that [plant]
    gives with inertia_matrix = M_RB(1.2) + 0.5 M_A and every damping coefficient x 0.8 (an independent
    route, the nominal CyberShip2 plant), while the controller keeps the nominal model."""
    base = cfg_of(batch=2)
    shifted = shifted_config(base, mass=1.2, added_mass=0.5, damping=0.8)
    M_RB, M_A = split_inertia(ShipParams.from_config(base.plant, torch.float64, "cpu").M)
    M = M_RB.clone()
    M[:2, :2] *= 1.2
    M[1, 2] = M[2, 1] = M_RB[1, 2] * 1.2
    M = (M + 0.5 * M_A).tolist()
    from acship.plant.cybership2 import DAMPING_PRESETS

    coef = {k: [0.8 * c for c in v] for k, v in DAMPING_PRESETS["paper"].items()}
    explicit = cfg_of([f"plant.inertia_matrix={M}", f"plant.damping_coefficients={_toml_table(coef)}"], batch=2)
    a = Simulation(shifted).run().arrays["eta"]
    b = Simulation(explicit).run().arrays["eta"]
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11)
    assert not np.allclose(a, Simulation(base).run().arrays["eta"], atol=1e-6)
    nominal = unrandomised_config(shifted)
    assert nominal.randomise.kind == "none"
    assert np.array_equal(Simulation(nominal).run().arrays["eta"], Simulation(base).run().arrays["eta"])


def _toml_table(d):
    return "{" + ", ".join(f"{k} = {v}" for k, v in d.items()) + "}"


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("sets, pattern", [
    (["randomise.params.mass=[1.2, 0.8]"], r"error: randomise\.params\.mass: \[1\.2, 0\.8\] is an empty range"),
    (["randomise.params.damping=[0.0, 1.0]"], r"error: randomise\.params\.damping: a factor of 0\.0 leaves"),
    (["randomise.params.added_mass=[-1, 1]"], r"error: randomise\.params\.added_mass: a factor of -1"),
    (["randomise.params.time_constant=[0, 1]"], r"error: randomise\.params\.time_constant: a factor of 0"),
    (["randomise.params.masses=[1, 1]"], r"error: unknown key 'randomise\.params\.masses'"),
    (["randomise.params.mass=[1]"], r"error: randomise\.params\.mass: expected 2 values"),
    (['engine="fused"'], r"error: engine: 'fused' is not possible here \(randomise\.kind = 'uniform'"),
    (['randomise.kind="gaussian"'], r"error: randomise\.kind: 'gaussian' is not allowed"),
])
def test_bad_ranges_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, sets, pattern):
    out = tmp_path / "out"
    argv = ["simulate", str(CASE1), "--out", str(out), "--no-progress", "--set", "sim.duration=0.1"]
    for s in (UNIFORM if not any(s.startswith("randomise.kind") for s in sets) else []) + sets:
        argv += ["--set", s]
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip("\n").split("\n")
    assert code == 2 and len(err) == 1, err
    assert "Traceback" not in err[0]
    import re

    assert re.search(pattern, err[0]), err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_apg_training_episodes_redraw_the_ships_and_differentiate_through_them():
    """The APG rollout (acship apg train) builds episode e's ships from the draws of (seed, e), and the
    episode cost's gradient reaches the policy through the randomised plant."""
    from acship.apg.policy import APGPolicyController
    from acship.apg.rollout import Rollout
    from acship.apg.train import Trainer, load_training_config

    sets = ['randomise.kind="uniform"', "sim.duration=0.1", "apg.ships=2", "apg.horizon=5", "apg.output_init=0.1"]
    cfg, st = load_training_config(ROOT / "research" / "apg" / "apg_case1.toml", sets)
    tr = Trainer(cfg, st)
    costs = []
    for e in (0, 1):
        roll = Rollout(cfg, APGPolicyController(cfg, tr.policy, st.env), e, tr.weights)
        assert isinstance(roll.loop.plant, RandomisedCyberShip2)
        assert torch.equal(roll.loop.plant.u, draw_uniforms(cfg.seed, 2, episode=e))
        c = sum(roll.step().sum() for _ in range(5))
        costs.append(float(c.detach()))
        tr.policy.zero_grad()
        c.backward()
        g = torch.cat([p.grad.flatten() for p in tr.policy.parameters() if p.grad is not None])
        assert torch.isfinite(g).all() and float(g.abs().max()) > 0
    assert costs[0] != costs[1]


def test_body_force_and_current_per_ship_equal_the_nominal_plant_of_that_ship():
    """With a held body force and NED current (actuators and sea on), ship b's RK4 step equals
    cybership2.CyberShip2 built on ship b's parameters (relative velocity, Fossen 2021 Sec. 10.3)."""
    cfg = cfg_of(UNIFORM, batch=5)
    plant = randomised_plant(cfg, ShipParams.from_config(cfg.plant, torch.float64, "cpu"))
    plant.reset(5, seed=9)
    gen = torch.Generator().manual_seed(2)
    eta, nu, U, gamma = random_state(5, gen)
    tau_b = torch.randn(5, 3, generator=gen, dtype=torch.float64)
    Vc = 0.2 * torch.randn(5, 2, generator=gen, dtype=torch.float64)
    got = plant.step(eta, nu, U, gamma, 0.05, tau_b, Vc)
    for b in range(5):
        one = CyberShip2(plant.params.ship(b)).step(eta[b:b + 1], nu[b:b + 1], U[b:b + 1], gamma[b:b + 1], 0.05,
                                                    tau_b[b:b + 1], Vc[b:b + 1])
        for g, w in zip(got, one):
            torch.testing.assert_close(g[b:b + 1], w, rtol=1e-13, atol=1e-13)


def test_actuator_lag_factor_equals_the_limits_actuator_with_scaled_time_constants():
    """time_constant factor [2, 2] on T = [0.3, 0.4, 0.5] s (other factors 1): the run equals the nominal plant
    with the limits actuator's T = [0.6, 0.8, 1.0] s (an independent route: the actuator's own lag)."""
    ones = [f"randomise.params.{k}=[1, 1]" for k in ("mass", "inertia", "added_mass", "damping")]
    act = ['actuators.kind="limits"', "actuators.params.max=[5, 5, 2]"]
    a = Simulation(cfg_of([*act, "actuators.params.time_constant=[0.3, 0.4, 0.5]", *UNIFORM, *ones,
                           "randomise.params.time_constant=[2, 2]"], batch=2)).run()
    b = Simulation(cfg_of([*act, "actuators.params.time_constant=[0.6, 0.8, 1.0]"], batch=2)).run()
    np.testing.assert_allclose(a.arrays["tau_applied"], b.arrays["tau_applied"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.arrays["eta"], b.arrays["eta"], rtol=1e-11, atol=1e-11)
    c = Simulation(cfg_of([*act, "actuators.params.time_constant=[0.3, 0.4, 0.5]"], batch=2)).run()
    assert not np.allclose(a.arrays["tau_applied"], c.arrays["tau_applied"], atol=1e-6)
    # drawn per ship: two ships of a range get two lags
    d = Simulation(cfg_of([*act, "actuators.params.time_constant=[0.3, 0.4, 0.5]", *UNIFORM], batch=2)).run()
    assert not np.allclose(d.arrays["tau_applied"][:, 0], d.arrays["tau_applied"][:, 1], atol=1e-6)


def test_auto_engine_runs_a_randomised_config_eagerly():
    """The kernel has one ship model for the batch: engine = 'auto' gives the eager engine, naming why."""
    from acship.engine.backend import choose_backend

    cfg = load_config(CASE1, [*UNIFORM, 'engine="auto"'])
    b = choose_backend(cfg)
    assert b.name == "eager" and "randomise.kind = 'uniform'" in b.why


def test_gym_batch_gives_each_ship_its_own_actuator_lag():
    """The Gymnasium batch with the limits actuator: its ZOH coefficients are per ship, a = exp(-h / (T s_T,b))."""
    pytest.importorskip("gymnasium")
    from acship.rl.core import ShipBatch
    from acship.rl.options import EnvOptions

    cfg = cfg_of([*UNIFORM, 'actuators.kind="limits"', "actuators.params.time_constant=[0.3, 0.4, 0.0]"])
    core = ShipBatch(cfg, EnvOptions.from_dict({}), 3)
    core.reset(np.ones(3, bool), np.array([5, 6, 7]), np.zeros(3, np.int64))
    a, g = core.actuator._coefficients(0.02, core.eta)
    s = torch.stack([UniformRandomisation({}).factors(draw_uniforms(seed, 1)).time_constant[0] for seed in (5, 6, 7)])
    T = torch.tensor([0.3, 0.4, 0.0], dtype=torch.float64) * s
    want = torch.where(T > 0, torch.exp(-0.02 / T.clamp(min=1e-300)), torch.zeros_like(T))
    torch.testing.assert_close(a, want, rtol=1e-14, atol=0)
    assert float(a[:, 2].abs().max()) == 0.0 and float(g[:, 2].abs().max()) == 0.0   # T = 0: no lag
    assert len({float(x) for x in a[:, 0]}) == 3
