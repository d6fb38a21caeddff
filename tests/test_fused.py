"""The fused kernel (acship/fused) against the runner.

- Exactness: ``run_fused(cfg)`` against ``simulate(cfg)``: every recorded array, the per-ship
  metrics (D31), the weights files and the weights over time, to 1e-10 (float64).  Full 30 s
  episodes of both case studies against the generic autograd path (one ship: its cost is per
  operation, so more ships would not cost less), and against the fast exact path at B = 5 and 64
  (acship/learner/fast.py, itself checked against the generic path by tests/test_fast.py); the
  TDC presets at B = 64; every option of D5, D13, D16, D17, D24, D25, the fixed-pd actor,
  substeps, decimated recording and the inner-loop budgets (D26) on short episodes against the
  generic path.
- D25 `nlms` actor: ill-conditioned (its weights grow to ~1e3 and the normalised step divides by
  a vanishing gradient), so the fast and the generic paths themselves part after about 1 s;
  compared on 0.4 s, the weights relatively.
- Batch invariance: ship i of B in {1, 5, 16, 64} is bit-identical to ship i of any other B,
  and to itself under 1 or 2 threads and a chunked run, in float64 and in float32 (the kernel's
  float instantiation, 16 ships a block; its agreement with the eager float32 runner and with
  float64 is in tests/test_fused_f32.py).
- Divergence: ships that leave the position bound, or whose state overflows, at different
  steps; their arrays, NaN masks, diverged list and metrics match the runner's.
- Carried learners (train, evaluate --frozen) and the fallback when no kernel can be built.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import kernel_unavailable

from acship.config import load_config
from acship.control import build_controller
from acship.engine import runner
from acship.engine.fused_backend import FusedUnavailableWarning, fused_supported, run_fused
from acship.engine.runner import Simulation
from acship.fused.build import build

CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"


def simulate(cfg, **kw):
    """The eager runner, the reference every fused run is held to (acship.engine.runner.simulate itself
    would take the fused kernel for these configs)."""
    return Simulation(cfg, **kw).run()


simulate_fused_or_eager = runner.simulate  # the dispatch: fused where it applies, else the eager runner
TOL = 1e-10
WEIGHT_KEYS = ("W_a1", "W_a2", "W_c1", "W_c2")


def config(case: int, kind: str = "actdc", *sets: str, batch: int = 5, duration: float = 30.0,
           impl: str = "generic"):
    extra = [f'controller.learner.implementation="{impl}"'] if kind == "actdc" else []
    return load_config(CONFIGS / f"case{case}_{kind}.toml", [f"sim.duration={duration}", *extra, *sets], batch=batch)


def assert_same_run(fused, ref, atol: float = TOL, weights_atol: float | None = None, ships=None):
    """Every array, metric and weights file of ``ref`` (the runner's) in ``fused``, to ``atol``;
    NaN exactly where the runner has NaN; integer arrays equal.  ``ships``: compare only these."""
    sel = slice(None) if ships is None else ships
    assert list(fused.arrays) == list(ref.arrays)
    for name, want in ref.arrays.items():
        got = fused.arrays[name]
        assert got.shape == want.shape and got.dtype == want.dtype, name
        if name in ("W_a2_t", "W_c2_t"):          # per recorded ship; checked below (with ships=None)
            continue
        if got.ndim >= 2 and got.shape[1] == fused.config.batch:
            got, want = got[:, sel], want[:, sel]
        if want.dtype.kind != "f":
            np.testing.assert_array_equal(got, want, err_msg=name)
        elif name in ("n_critic_steps", "n_actor_steps"):
            np.testing.assert_array_equal(got, want, err_msg=name)   # inner steps (D26): exactly
        else:
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=f"{name}: NaN mask")
            np.testing.assert_allclose(got, want, rtol=0, atol=atol, err_msg=name)
    for key, want in ref.per_ship.items():     # metrics (D31): efforts reach 1e3, so relative too
        np.testing.assert_allclose(fused.per_ship[key][sel], want[sel], rtol=TOL, atol=TOL, err_msg=key)
    assert list(fused.per_ship) == list(ref.per_ship)
    assert fused.diverged == ref.diverged
    if ref.extra:
        w_atol = atol if weights_atol is None else weights_atol
        for name in ("W_a2_t", "W_c2_t") if ships is None else ():
            np.testing.assert_allclose(fused.arrays[name], ref.arrays[name], rtol=0, atol=w_atol, err_msg=name)
        for fname in ("weights_init.npz", "weights_final.npz"):
            got, want = fused.extra["weights_files"][fname], ref.extra["weights_files"][fname]
            assert list(got) == list(want)
            for k in want:
                np.testing.assert_allclose(got[k][sel], want[k][sel], rtol=0, atol=w_atol, err_msg=f"{fname} {k}")
        assert fused.extra["learner_implementation"] == "fused"


def mixed_steps(n: np.ndarray, cap: int) -> int:
    """Control steps at which one ship stopped early (0 < n < cap) while another hit the cap."""
    early = (n > 0) & (n < cap)
    return int(((n == cap).any(1) & early.any(1)).sum())


# ============================================================================
# Full episodes
# ============================================================================

@pytest.mark.xdist_group("generic_30s")  # one worker computes the shared generic episodes (conftest)
@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_full_episode_equals_generic_path(lib, case):
    """30 s, Table 2, 3 ships (the generic torch.optim path, computed once per session and shared with
    tests/test_optim.py).  The fused ship i of a batch of 64 is the same ship bit for bit (tested
    below), so this also holds ships of B = 64 to the generic path."""
    from conftest import full_episode

    ref = full_episode(case, "generic")
    cfg = ref.config
    fused = run_fused(cfg)
    assert_same_run(fused, ref)
    assert ref.arrays["n_critic_steps"][1:].mean() > 10 and ref.arrays["n_actor_steps"].max() == 70


@pytest.mark.parametrize("case,batch,sets", [
    (1, 5, ("controller.learner.n_c=22", "controller.learner.tol_a=1.0")),   # mixed inner-loop stops (D26)
    (2, 64, ()),
])
@pytest.mark.slow
def test_full_episode_equals_fast_path(lib, case, batch, sets):
    cfg = config(case, "actdc", *sets, batch=batch, impl="fast")
    ref = simulate(cfg)
    fused = run_fused(cfg)
    assert_same_run(fused, ref)
    if sets:
        assert mixed_steps(fused.arrays["n_critic_steps"][1:], 22) >= 1
        assert mixed_steps(fused.arrays["n_actor_steps"], 70) >= 1


@pytest.mark.parametrize("case", [1, 2])
def test_tdc_full_episode_equals_runner(lib, case):
    cfg = config(case, "tdc", batch=64)
    assert_same_run(run_fused(cfg), simulate(cfg))


# ============================================================================
# Every option, on short episodes against the generic path
# ============================================================================

# case 2 (its noise is on from t = 0) with an eq. 53 window inside the 1 s episode (D7, D8)
SHORT = ("disturbance.deterministic_windows=[[0.3, 0.9]]",)
OPTIONS = [
    (),
    ('controller.velocity="measured"',),                                          # D13
    ('controller.tde_recursion="applied"',),                                      # D16
    ('controller.learner.gain="mbar"', "controller.learner.action_scale=2.5"),     # D17
    ('controller.learner.actor_gradient="eq47-literal"',),                        # D24
    ('controller.learner.critic_step="plain"', "controller.learner.tol_c=1e-4"),   # D25 critic
    ('disturbance.frame="inertial-force"', "disturbance.deterministic_scale=2.0"),  # D5
    ('disturbance.frame="body-force"', "sim.substeps=3"),                          # D5, D6
    ('controller.learner.actor="fixed-pd"', "controller.learner.fixed_gain=[0.5, 1.0, 2.0]"),
    ("controller.learner.n_c=22", "controller.learner.tol_a=1.0", "controller.learner.lr_every=2"),  # D26, D28
    ("controller.learner.n_a=0", 'controller.velocity="measured"', 'controller.tde_recursion="applied"'),
    ("controller.learner.n_c=0", "record.every=7", "record.ships=[4, 0]", "metrics.t_after=0.33"),
    ("controller.learner.actor_hidden=[7]", "controller.learner.critic_hidden=[5]", "initial.offset=[0.3, -0.2, 0.1]",
     "initial.nu0=[0.1, 0.0, 0.02]"),
    ("initial.offset=[0.2, -0.1, 4.0]",),     # yaw errors beyond -pi: the D15 wrap at work
]


@pytest.mark.parametrize("sets", OPTIONS, ids=lambda s: " ".join(s) or "table2")
def test_options_equal_generic_path(lib, sets):
    cfg = config(2, "actdc", *SHORT, *sets, duration=1.0)
    assert_same_run(run_fused(cfg), simulate(cfg))


TDC_OPTIONS = [(), ('controller.velocity="measured"',), ('controller.tde_recursion="applied"',),
               ('disturbance.frame="inertial-force"',), ('disturbance.frame="body-force"', "sim.substeps=2"),
               ("initial.offset=[0.2, -0.1, 4.0]",)]


@pytest.mark.parametrize("sets", TDC_OPTIONS, ids=lambda s: " ".join(s) or "preset")
def test_tdc_options_equal_runner(lib, sets):
    cfg = config(2, "tdc", *sets, batch=16, duration=8.0)
    assert_same_run(run_fused(cfg), simulate(cfg))


def test_nlms_actor_short_episode(lib):
    """D25 `nlms` actor: 0.4 s (20 steps).  States, inputs and critic values to 1e-10; the actor
    weights, grown to ~1e3, to a relative 1e-4 (the fast and generic paths differ by as much)."""
    cfg = config(1, "actdc", 'controller.learner.actor_step="nlms"', batch=3, duration=0.4)
    ref, fused = simulate(cfg), run_fused(cfg)
    assert np.abs(ref.arrays["W_a2_t"]).max() > 100
    assert_same_run(fused, ref, weights_atol=1e-4 * np.abs(ref.arrays["W_a2_t"]).max())


# ============================================================================
# Batch and thread invariance, chunks
# ============================================================================

SHIP_ARRAYS = ("eta", "nu", "U", "gamma", "gamma_tilde", "u_tdc", "u_ac", "J", "e_c", "e_a", "n_critic_steps",
               "n_actor_steps", "rho_c")


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_batch_thread_and_chunk_invariance(lib, dtype):
    """Ship i's numbers are bit-identical whatever B (1, 5, 16, 64), the thread count (1, 2) and
    the chunking: each ship runs the same vector instructions in whichever lane it lands."""
    # record.ships left at its default [0, 1, 2, 3], which records the ships each batch has
    dt = f'dtype="{dtype}"'
    runs = {B: run_fused(config(1, "actdc", dt, batch=B, duration=12.0)) for B in (1, 5, 16, 64)}
    runs["64x2"] = run_fused(config(1, "actdc", dt, batch=64, duration=12.0), threads=2)
    runs["16 chunks"] = run_fused(config(1, "actdc", dt, batch=16, duration=12.0), chunk_steps=37)
    assert all(r.arrays["U"].dtype == np.dtype(dtype) for r in runs.values())
    base = runs[64]
    for key, r in runs.items():
        n = r.config.batch
        for name in SHIP_ARRAYS:
            assert np.array_equal(r.arrays[name], base.arrays[name][:, :n], equal_nan=True), (key, name)
        for k in r.per_ship:
            assert np.array_equal(r.per_ship[k], base.per_ship[k][:n], equal_nan=True), (key, k)
        final, want = r.extra["weights_files"]["weights_final.npz"], base.extra["weights_files"]["weights_final.npz"]
        for k in WEIGHT_KEYS:
            assert np.array_equal(final[k], want[k][:n]), (key, k)
        m = len(r.arrays["weights_ships"])
        assert np.array_equal(r.arrays["W_a2_t"], base.arrays["W_a2_t"][:, :m]), key
    # the threads really split the ships: the 2-thread run of 64 ships equals the 1-thread run bit for bit
    assert np.array_equal(runs["64x2"].arrays["U"], base.arrays["U"])


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_tdc_batch_invariance(lib, dtype):
    dt = f'dtype="{dtype}"'
    runs = {B: run_fused(config(2, "tdc", dt, batch=B, duration=10.0)) for B in (1, 5, 16, 64)}
    runs["2 threads"] = run_fused(config(2, "tdc", dt, batch=64, duration=10.0), threads=2)
    for r in runs.values():
        n = r.config.batch
        for name in ("eta", "nu", "U", "gamma", "u_tdc"):
            assert np.array_equal(r.arrays[name], runs[64].arrays[name][:, :n]), name


# ============================================================================
# Divergence
# ============================================================================

def test_divergence_beyond_bound_matches_runner(lib):
    """Case 1 with |x|, |y| <= 5.08: two of eight ships leave the bound, at steps 349 and 378.
    The recorded arrays, NaN masks, metrics and diverged list equal the runner's.  A diverged ship
    is frozen, its learner too: its weights over time are NaN from its divergence step (the
    runner's convention for every other array) and its final weights are those it diverged with."""
    cfg = config(1, "actdc", "sim.position_bound=5.08", "record.ships=[0, 2, 6]", batch=8, duration=10.0, impl="fast")
    ref, fused = simulate(cfg), run_fused(cfg)
    div = ref.arrays["diverged_step"]
    assert sorted(d["ship"] for d in ref.diverged) == [2, 6] and div[2] != div[6]
    import re

    beyond = r"\|(x|y|psi|u|v|r)\| = \S+ > sim\.position_bound = 5\.08"   # the component, the bound
    assert all(re.fullmatch(beyond, d["reason"]) for d in ref.diverged), ref.diverged
    assert [(d["ship"], d["step"], d["reason"]) for d in fused.diverged] == \
        [(d["ship"], d["step"], d["reason"]) for d in ref.diverged]
    alive = [0, 1, 3, 4, 5, 7]
    assert_same_run(fused, ref, ships=alive)       # every array, metric and weight of the surviving ships
    for name in ("eta", "U", "u_ac", "J", "n_actor_steps"):
        np.testing.assert_array_equal(np.isnan(fused.arrays[name]), np.isnan(ref.arrays[name]), err_msg=name)
        np.testing.assert_allclose(fused.arrays[name], ref.arrays[name], rtol=0, atol=TOL, err_msg=name)
    for i, s in enumerate(fused.arrays["weights_ships"]):
        got, want = fused.arrays["W_a2_t"][:, i], ref.arrays["W_a2_t"][:, i]
        d = div[s] if div[s] >= 0 else got.shape[0]
        np.testing.assert_allclose(got[:d], want[:d], rtol=0, atol=TOL)
        assert np.isnan(got[d:]).all() and np.isnan(fused.arrays["W_c2_t"][d:, i]).all()
        final = fused.extra["weights_files"]["weights_final.npz"]
        assert np.array_equal(final["W_a2"][s], got[d - 1])
        assert np.array_equal(final["W_c2"][s], fused.arrays["W_c2_t"][d - 1, i])
    for k in ref.per_ship:
        assert np.isnan(fused.per_ship[k][[2, 6]]).all()


@pytest.mark.parametrize("kind,scale", [("actdc", 50.0), ("tdc", 50.0), ("tdc", 100.0)])
def test_divergence_not_finite_matches_runner(lib, kind, scale):
    """Case 2 with the noise scaled up and no bounds: states overflow to inf / NaN at different
    steps (at 100x every ship does, and the runner stops early).  The growth before the overflow
    is explosive, and 50 times the noise amplifies rounding in the surviving AC-TDC ships too
    (the fast path against the generic one: alike), so values are compared up to 20 steps before
    each ship's divergence to a relative 1e-6; the bookkeeping exactly."""
    cfg = config(2, kind, f"disturbance.delta_scale={scale}", "sim.position_bound=1e300", "sim.velocity_bound=1e300",
                 batch=8, duration=10.0, impl="fast")
    ref, fused = simulate(cfg), run_fused(cfg)
    import re

    nonfinite = r"(x|y|psi|u|v|r) = (nan|inf|-inf) \(not finite\)"   # the component that overflowed
    assert ref.diverged and all(re.fullmatch(nonfinite, d["reason"]) for d in ref.diverged), ref.diverged
    assert all(re.fullmatch(nonfinite, d["reason"]) for d in fused.diverged), fused.diverged
    # which component overflows first can differ with the last bit of an explosive growth; ship and step do not
    assert [(d["ship"], d["step"]) for d in fused.diverged] == [(d["ship"], d["step"]) for d in ref.diverged]
    np.testing.assert_array_equal(fused.arrays["diverged_step"], ref.arrays["diverged_step"])
    div = np.where(ref.arrays["diverged_step"] < 0, cfg.steps + 1, ref.arrays["diverged_step"])
    for name, want in ref.arrays.items():
        if want.dtype.kind != "f" or name in ("W_a2_t", "W_c2_t") or want.shape[1:2] != (8,):
            continue
        got = fused.arrays[name]
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=name)
        early = np.arange(got.shape[0])[:, None] < div[None, :] - 20
        np.testing.assert_allclose(got[early], want[early], rtol=1e-6, atol=TOL, err_msg=name)
    for k in ref.per_ship:
        np.testing.assert_array_equal(np.isnan(fused.per_ship[k]), np.isnan(ref.per_ship[k]), err_msg=k)
    if scale == 100.0:
        assert len(ref.diverged) == 8


# ============================================================================
# Carried learners
# ============================================================================

def test_second_training_episode_and_frozen_evaluation(lib):
    """`acship train` carries weights and the D28 counter into episode 1; `evaluate --frozen`
    turns learning off.  run_fused takes both as arguments."""
    cfg = config(2, "actdc", batch=3, duration=2.0, impl="fast")
    controller = build_controller(cfg, seed=cfg.seed)
    ref0 = Simulation(cfg, controller=controller, episode=0).run()
    ref1 = Simulation(cfg, controller=controller, episode=1).run()
    f0 = run_fused(cfg, episode=0)
    f1 = run_fused(cfg, episode=1, weights=f0.extra["weights_files"]["weights_final.npz"],
                   k_global=f0.extra["k_global"])
    assert f0.extra["k_global"] == cfg.steps == controller.learner.k_global // 2
    assert_same_run(f0, ref0)
    assert_same_run(f1, ref1)
    assert ref1.arrays["rho_c"][0, 0] == cfg.controller.learner.lr_floor
    # frozen: no inner steps, rho held at the carried counter's rate
    frozen = build_controller(cfg, seed=cfg.seed)
    frozen.reset(cfg.batch, torch.float64, torch.device("cpu"))
    frozen.learner.load(ref1.extra["weights_files"]["weights_final.npz"])
    frozen.learner.k_global = 7
    frozen.frozen = True
    ref2 = Simulation(cfg, controller=frozen, episode=2).run()
    f2 = run_fused(cfg, episode=2, weights=ref1.extra["weights_files"]["weights_final.npz"], k_global=7, learning=False)
    assert_same_run(f2, ref2)
    assert (f2.arrays["n_actor_steps"] == 0).all() and f2.extra["k_global"] == 7


# ============================================================================
# What the fused path supports; the fallback
# ============================================================================

@pytest.mark.parametrize("sets,why", [
    (("sensors.enabled=true",), "truth"),
    (('estimator.kind="ekf"', "sensors.enabled=true"), "truth"),
    (('controller.learner.rule="backprop"',), "rule"),
    (('controller.learner.critic_target="direct-hdp"',), "critic_target"),
    (("controller.learner.weight_renorm=true",), "weight_renorm"),
    (("controller.learner.actor_hidden=[4, 4]",), "one layer"),
])
def test_unsupported_configs_are_named(sets, why):
    cfg = config(1, "actdc", *sets, batch=1, duration=0.1)
    ok, reason = fused_supported(cfg)
    assert not ok and why in reason
    with pytest.raises(ValueError, match=why):
        run_fused(cfg)


def test_hook_runs_fused_where_supported_and_the_runner_elsewhere(lib):
    cfg = config(1, "actdc", batch=2, duration=0.2, impl="auto")
    assert simulate_fused_or_eager(cfg).extra["learner_implementation"] == "fused"
    for impl in ("generic", "fast"):                                     # asked for by name: the runner
        named = config(1, "actdc", batch=2, duration=0.2, impl=impl)
        assert simulate_fused_or_eager(named).extra["learner_implementation"] == impl
    f32 = config(1, "actdc", 'dtype="float32"', batch=2, duration=0.2, impl="auto")   # the float instantiation
    res = simulate_fused_or_eager(f32)
    assert res.extra["learner_implementation"] == "fused" and res.arrays["U"].dtype == np.float32
    for impl in ("fused", "fast"):      # named: the kernel (accepted in float32 too), or the eager runner
        named = config(1, "actdc", 'dtype="float32"', batch=2, duration=0.2, impl=impl)
        assert simulate_fused_or_eager(named).extra["learner_implementation"] == impl
    sensors = config(1, "actdc", 'dtype="float32"', "sensors.enabled=true", batch=2, duration=0.2, impl="auto")
    assert simulate_fused_or_eager(sensors).extra["learner_implementation"] == "fast"   # not fused: still eager


@pytest.mark.parametrize("env,value,why", [("ACSHIP_FUSED_FORCE_FAIL", "1", "ACSHIP_FUSED_FORCE_FAIL"),
                                           ("ACSHIP_FUSED_DISABLE", "1", "ACSHIP_FUSED_DISABLE"),
                                           ("CXX", "no-such-compiler-acship", "no C++ compiler"),
                                           ("CXX", "false", "build failed")])
def test_build_failure_returns_none_with_one_warning(monkeypatch, tmp_path, env, value, why):
    monkeypatch.setenv("ACSHIP_CACHE", str(tmp_path))
    monkeypatch.setenv(env, value)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert build() is None
    assert len(caught) == 1 and issubclass(caught[0].category, FusedUnavailableWarning)
    assert why in str(caught[0].message) and "\n" not in str(caught[0].message)
    # the hook then runs the eager fast path, with the runner's results
    cfg = config(1, "actdc", batch=2, duration=0.1, impl="auto")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate_fused_or_eager(cfg)
    assert len(caught) == 1 and res.extra["learner_implementation"] == "fast"
    np.testing.assert_array_equal(res.arrays["U"], simulate(cfg).arrays["U"])
    assert not list(tmp_path.rglob("*.tmp"))            # no half-written library left behind


@pytest.mark.slow
def test_build_compiles_once_into_the_cache(monkeypatch, tmp_path):
    """A fresh cache folder: compiled (atomically: no temporary left), keyed by source, flags,
    compiler and CPU; the kernel's tanh is within 4 ulp of the C library's."""
    monkeypatch.setenv("ACSHIP_CACHE", str(tmp_path))
    lib = build()
    if lib is None:
        kernel_unavailable("the fused kernel cannot be built here")
    info = lib.acship_build_info
    assert info["compiled_now"] and Path(info["path"]).is_file()
    assert Path(info["path"]).parent.parent == tmp_path / "fused" and not list(tmp_path.rglob("*.tmp"))
    assert build() is lib
    x = np.concatenate([np.linspace(-30, 30, 200001), np.geomspace(1e-300, 1.0, 1001), [0.0, 0.625, -0.625]])
    y = np.empty_like(x)
    lib.fused_tanh(x.size, x.ctypes.data, y.ctypes.data)
    ref = np.tanh(x)
    assert (np.abs(y - ref) <= 4 * np.spacing(np.abs(ref))).all()
    z = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300])
    w = np.empty_like(z)
    lib.fused_tanh(z.size, z.ctypes.data, w.ctypes.data)
    assert np.isnan(w[0]) and list(w[1:]) == [1.0, -1.0, 1.0, -1.0]


def test_run_folder_with_tensorboard_takes_the_kernel_and_replays_the_events(lib, tmp_path):
    """acship simulate / reproduce: the fused run, its TensorBoard tags written from the recorded
    arrays afterwards; the same numbers as the eager runner's folder to 1e-10."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from acship.engine.folders import run_to_folder

    cfg = config(2, "actdc", "log.tensorboard=true", batch=3, duration=0.5, impl="auto")
    res = run_to_folder(cfg, tmp_path / "f", progress=False)
    assert res.extra["learner_implementation"] == "fused"
    ref = simulate(cfg)          # the eager runner (it logs live; here without a logger)
    np.testing.assert_allclose(res.arrays["U"], ref.arrays["U"], rtol=0, atol=TOL)
    acc = EventAccumulator(str(tmp_path / "f" / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert {"tracking/e_x", "control/u_ac_x", "learner/J", "weights/W_a2/0_0", "final/rmse_x_all"} <= set(tags)
    assert len(acc.Scalars("learner/J")) == cfg.steps
