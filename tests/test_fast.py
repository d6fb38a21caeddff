"""The fast exact path of the learner and the benchmark.

- The fast path (acship/learner/fast.py) against the generic autograd path
  (acship/learner/hdp.py): whole closed-loop runs, both cases, the default
  `paper` rule, D25 `nlms` and `plain` critic steps, D24 `exact` and
  `eq47-literal`, with tolerances chosen so that within one control step some
  ships stop their inner loops early and others hit the cap (D26); the test
  asserts that this mixture happened.
- :func:`closed_form_steps` against the D26 loop iterated in plain Python on
  hand-made e0, a that are exact binary fractions, so that E = e^2 / 2 meets
  T_c exactly at a known step.
- Decimated recording (record.every) keeps exactly the samples it claims.
- early_exit 'never' and 'always' give the same results, bit for bit.
- The benchmark's per-ship NumPy port (acship/bench.py) follows acship's
  trajectory for one ship: two implementations of the same algorithm.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import torch

from acship.bench.harness import (
    _run_subprocess,
    bench_config,
    memory_estimate,
    numpy_port_episode,
    numpy_port_inputs,
    run_one,
)
from acship.bench.report import targets_report
from acship.bench.specs import _specs
from acship.config import load_config
from acship.engine.runner import Simulation, simulate
from acship.learning.fast import closed_form_steps

CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"
F64 = torch.float64
KEYS = ("W_a1", "W_a2", "W_c1", "W_c2")
ARRAYS = ("eta", "nu", "U", "u_tdc", "u_ac", "J", "e_c", "e_a", "W_a2_t", "W_c2_t")


def run(case: int, *sets: str, batch: int = 3, duration: float = 1.0, impl: str = "auto"):
    cfg = load_config(CONFIGS / f"case{case}_actdc.toml",
                      [f"sim.duration={duration}", f'controller.learner.implementation="{impl}"', *sets], batch=batch)
    return simulate(cfg)


def weights(res, which="weights_final.npz"):
    return res.extra["weights_files"][which]


def mixed_steps(n: np.ndarray, cap: int) -> int:
    """Control steps at which one ship stopped early (0 < n < cap) while another hit the cap."""
    early = (n > 0) & (n < cap)
    return int(((n == cap).any(1) & early.any(1)).sum())


# ============================================================================
# Fast path == generic path
# ============================================================================

# A half fraction of case x critic step x actor gradient: every pair of levels appears once.
# Tolerances: with the Table 2 values the actor always hits its cap (|J| stays far above
# sqrt(2 T_a)) and, in 1 s, the nlms critic never does (the plain one always does); these make
# the ships of one batch stop at different inner steps (the test asserts it).
MIX = {"nlms": "controller.learner.n_c=22", "plain": "controller.learner.tol_c=1e-4"}
GRID = [(1, "nlms", "exact", 1.0), (1, "plain", "eq47-literal", 0.8), (2, "nlms", "eq47-literal", 1.0),
        (2, "plain", "exact", 1.5)]


@pytest.mark.parametrize("case,critic_step,gradient,tol_a", GRID)
def test_fast_path_equals_generic_path(case, critic_step, gradient, tol_a):
    sets = [f'controller.learner.critic_step="{critic_step}"', f'controller.learner.actor_gradient="{gradient}"',
            f"controller.learner.tol_a={tol_a}", MIX[critic_step]]
    fast = run(case, *sets, impl="fast")
    gen = run(case, *sets, impl="generic")
    assert fast.extra["learner_implementation"] == "fast" and gen.extra["learner_implementation"] == "generic"
    lc = fast.config.controller.learner
    for name, cap in (("n_critic_steps", lc.n_c), ("n_actor_steps", lc.n_a)):
        np.testing.assert_array_equal(fast.arrays[name], gen.arrays[name], err_msg=name)
        assert mixed_steps(fast.arrays[name][1:], cap) >= 1, f"{name}: no step with early and capped ships"
    for name in ARRAYS:
        np.testing.assert_allclose(fast.arrays[name], gen.arrays[name], rtol=0, atol=1e-10, err_msg=name)
    for k in KEYS:
        np.testing.assert_allclose(weights(fast)[k], weights(gen)[k], rtol=0, atol=1e-10, err_msg=k)
    # the run did learn: the output weights moved, the frozen input layers did not (D21)
    w0 = weights(fast, "weights_init.npz")
    assert np.abs(weights(fast)["W_a2"] - w0["W_a2"]).max() > 1e-3
    assert np.array_equal(weights(fast)["W_a1"], w0["W_a1"]) and np.array_equal(weights(fast)["W_c1"], w0["W_c1"])


def test_auto_picks_fast_for_paper_rule_and_generic_otherwise():
    from conftest import expected_implementation

    paper = run(1, duration=0.04, batch=1)      # the fused kernel where it builds, else fast
    assert paper.extra["learner_implementation"] == expected_implementation(paper.config) in ("fused", "fast")
    eager = Simulation(paper.config).run()      # step by step, the same rule takes the closed form
    assert eager.extra["learner_implementation"] == "fast"
    assert run(1, 'controller.learner.rule="backprop"', duration=0.04,
               batch=1).extra["learner_implementation"] == "generic"


# ============================================================================
# closed_form_steps against the iterated D26 loop
# ============================================================================

def iterated_steps(e0: float, a: float, tol: float, cap: int) -> int:
    """D26 as a loop: step while e^2 / 2 > tol and fewer than cap steps; each step e <- a e."""
    e, n = e0, 0
    while 0.5 * e * e > tol and n < cap:
        e, n = a * e, n + 1
    return n


def exact_tol(e0: Fraction, a: Fraction, k: int) -> float:
    """T_c = (e0 a^k)^2 / 2, exactly representable (checked), so that E_k = T_c exactly."""
    v = (e0 * a ** k) ** 2 / 2
    assert Fraction(float(v)) == v
    return float(v)


# (e0, a, k): E_k = T_c exactly, so the loop stops at exactly k (E_k <= T_c; E_{k-1} > T_c)
BOUNDARY = [(Fraction(1), Fraction(1, 2), 10), (Fraction(-3, 4), Fraction(3, 4), 7),
            (Fraction(5, 8), Fraction(-1, 2), 6), (Fraction(3, 2), Fraction(7, 8), 6),
            (Fraction(1, 16), Fraction(1, 4), 1)]


@pytest.mark.parametrize("e0,a,k", BOUNDARY)
def test_closed_form_stops_where_the_loop_stops_at_the_tolerance(e0, a, k):
    tol = exact_tol(e0, a, k)
    below = math.nextafter(tol, 0.0)     # one ulp less: E_k > T_c now, so one more step
    above = exact_tol(e0, a, k - 1) if k > 1 else None
    cases = [(tol, 100, k), (below, 100, k + 1), (tol, k, k), (tol, k - 1, k - 1)]
    if above is not None:
        cases.append((above, 100, k - 1))   # E_{k-1} = T_c: stops one step earlier
    for t, cap, want in cases:
        assert iterated_steps(float(e0), float(a), t, cap) == want
        got = closed_form_steps(torch.tensor([float(e0)], dtype=F64), torch.tensor([float(a)], dtype=F64), t, cap)
        assert got.dtype == torch.long and int(got) == want, (t, cap)


def test_closed_form_edge_cases_batched():
    """One call, one ship per case: already met (0), a = 0 (1 step), |a| >= 1 (cap), e0 = 0 (0)."""
    tol, cap = 2.0 ** -21, 100
    e0 = torch.tensor([2.0 ** -11, 1.0, 1.0, 1.0, -1.0, 0.0, 1.0], dtype=F64)
    a = torch.tensor([0.5, 0.0, 1.0, -1.0, 1.5, 0.5, 0.5], dtype=F64)
    want = [iterated_steps(float(x), float(y), tol, cap) for x, y in zip(e0, a)]
    assert want == [0, 1, 100, 100, 100, 0, 10]
    assert closed_form_steps(e0, a, tol, cap).tolist() == want


def test_closed_form_random_cases_against_the_loop():
    """10^4 random (e0, a) from the ranges the critic loop meets (a = 1 - rho s / (eps + s))."""
    g = torch.Generator().manual_seed(5)
    e0 = (torch.rand(10000, generator=g, dtype=F64) - 0.5) * 10.0 ** torch.randint(-4, 2, (10000,), generator=g)
    a = 1.0 - torch.rand(10000, generator=g, dtype=F64) ** 2 * 0.4 - 0.004
    got = closed_form_steps(e0, a, 1e-6, 100).tolist()
    want = [iterated_steps(float(x), float(y), 1e-6, 100) for x, y in zip(e0, a)]
    assert got == want
    assert 0 < sum(w == 100 for w in want) < len(want) and sum(w == 0 for w in want) > 0


# ============================================================================
# Decimated recording
# ============================================================================

def test_decimated_recording_keeps_the_samples_it_claims():
    """T = 23 steps, record.every = 5: states at k = 0, 5, 10, 15, 20 and the final 23; inputs and
    the weights over time at k = 0, 5, ..., 20; every kept sample equals the undecimated run's."""
    full = run(1, "record.ships=[0, 2]", duration=0.46, batch=3)
    dec = run(1, "record.ships=[0, 2]", "record.every=5", duration=0.46, batch=3)
    h = 0.02
    assert full.config.steps == 23
    np.testing.assert_array_equal(dec.arrays["step_index"], [0, 5, 10, 15, 20, 23])
    np.testing.assert_array_equal(dec.arrays["input_step_index"], [0, 5, 10, 15, 20])
    np.testing.assert_allclose(dec.arrays["t"], [0.0, 5 * h, 10 * h, 15 * h, 20 * h, 23 * h], rtol=0, atol=1e-15)
    states, steps = [0, 5, 10, 15, 20, 23], [0, 5, 10, 15, 20]
    for name in ("eta", "nu", "eta_d"):
        assert dec.arrays[name].shape == (6, 3, 3)
        np.testing.assert_array_equal(dec.arrays[name], full.arrays[name][states], err_msg=name)
    for name in ("U", "u_ac", "J", "n_actor_steps"):
        assert dec.arrays[name].shape[0] == 5
        np.testing.assert_array_equal(dec.arrays[name], full.arrays[name][steps], err_msg=name)
    for name, shape in (("W_a2_t", (10, 3)), ("W_c2_t", (12, 1))):
        assert full.arrays[name].shape == (23, 2) + shape and dec.arrays[name].shape == (5, 2) + shape
        np.testing.assert_array_equal(dec.arrays[name], full.arrays[name][steps], err_msg=name)
    np.testing.assert_array_equal(dec.arrays["weights_ships"], [0, 2])
    # the weights over time are those after each step's update: the last equals the final weights
    np.testing.assert_array_equal(full.arrays["W_a2_t"][-1], weights(full)["W_a2"][[0, 2]])
    # decimation changes what is kept, not the run: the metrics use every step (D31)
    for k in ("rmse_x_all", "iae_psi_all", "effort_all", "tv_all"):
        np.testing.assert_array_equal(full.per_ship[k], dec.per_ship[k], err_msg=k)


# ============================================================================
# early_exit
# ============================================================================

@pytest.mark.parametrize("impl", ["fast", "generic"])
def test_early_exit_never_equals_always(impl):
    """A stopped ship's step is masked to exactly zero, so running the rest of the budget changes
    nothing.  tol_a = 1 makes every ship of the batch stop early at some control steps, so the
    early exit is taken."""
    sets = ("controller.learner.tol_a=1.0", "controller.learner.n_c=22")
    a = run(2, *sets, 'controller.learner.early_exit="always"', impl=impl, duration=0.4, batch=2)
    b = run(2, *sets, 'controller.learner.early_exit="never"', impl=impl, duration=0.4, batch=2)
    na = a.arrays["n_actor_steps"][1:]
    assert ((na < 65).all(1)).sum() >= 1            # every ship stopped 5+ steps before the cap: the exit ran
    for name in (*ARRAYS, "n_critic_steps", "n_actor_steps"):
        np.testing.assert_array_equal(a.arrays[name], b.arrays[name], err_msg=name)
    for k in KEYS:
        np.testing.assert_array_equal(weights(a)[k], weights(b)[k], err_msg=k)


# ============================================================================
# The benchmark's NumPy port follows acship
# ============================================================================

@pytest.mark.parametrize("case", [1, 2])
def test_numpy_port_follows_acship_for_one_ship(case):
    """25 control steps (case 2's deterministic window starts at step 150, so it is off here;
    the held noise is on from step 0 in case 2, from step 300 in case 1)."""
    cfg = load_config(CONFIGS / f"case{case}_actdc.toml", ["sim.duration=0.5"], batch=1)
    res = simulate(cfg)
    port = numpy_port_episode(cfg, numpy_port_inputs(cfg, 1), ship=0)
    assert port["steps_run"] == 25
    np.testing.assert_allclose(port["eta"], res.arrays["eta"][:, 0], rtol=0, atol=1e-10)
    for mine, theirs in (("U", "U"), ("u_ac", "u_ac"), ("u_tdc", "u_tdc"), ("J", "J"), ("e_c", "e_c"),
                         ("e_a", "e_a")):
        np.testing.assert_allclose(port[mine], res.arrays[theirs][:, 0], rtol=0, atol=1e-10, err_msg=mine)
    np.testing.assert_array_equal(port["n_c"], res.arrays["n_critic_steps"][:, 0])
    np.testing.assert_array_equal(port["n_a"], res.arrays["n_actor_steps"][:, 0])
    for k in KEYS:
        np.testing.assert_allclose(port["weights"][k], weights(res)[k][0], rtol=0, atol=1e-10, err_msg=k)
    assert 0 < port["n_c"][1:].min() and port["n_a"].max() == 70


def test_numpy_port_refuses_what_it_does_not_implement():
    cfg = load_config(CONFIGS / "case1_actdc.toml", ['controller.tde_recursion="applied"'])
    with pytest.raises(ValueError, match="controller.tde_recursion"):
        numpy_port_episode(cfg, numpy_port_inputs(cfg, 1, steps=2))


# ============================================================================
# The benchmark's bookkeeping
# ============================================================================

def test_memory_estimate_by_hand():
    """B = 2, T = 10 steps, record.every = 3: states kept at k = 0, 3, 6, 9, 10 (5), inputs at
    k = 0, 3, 6, 9 (4); AC-TDC records 3 x 3 (U, gamma, gamma_tilde) + 3 + 3 (u_tdc, u_ac)
    + 7 scalars = 22 values per ship-step; float64."""
    cfg = bench_config("actdc", 2, "float64", "cpu", duration=0.2, record_every=3)
    est = memory_estimate(cfg)
    assert est["per_step_values"] == 22
    assert est["recorder_state_bytes"] == 5 * 2 * 6 * 8
    assert est["recorder_step_bytes"] == 4 * 2 * 22 * 8
    assert est["noise_bytes"] == 10 * 2 * 3 * 8
    assert est["eta_d_bytes"] == 5 * 3 * 8       # one path, a view over the ships
    # the default at B = 8192: 1501 x 8192 x 6 + 1500 x 8192 x 22 values of the recorder, in float64
    big = memory_estimate(bench_config("actdc", 8192, "float64", "cpu", duration=30.0))
    assert big["recorder_state_bytes"] + big["recorder_step_bytes"] == (1501 * 6 + 1500 * 22) * 8192 * 8


def test_run_one_measures_and_extrapolates():
    spec = dict(controller="tdc", batch=2, dtype="float64", device="cpu", duration=0.2, budget=None)
    row = run_one(spec)
    assert row["complete"] and row["steps_run"] == row["steps"] == 10
    assert row["ship_steps_per_s"] == pytest.approx(2 * 10 / row["episode_s"])
    assert row["peak_rss_mib"] > 50 and row["mean_actor_steps"] is None
    row = run_one(dict(spec, controller="actdc", duration=2.0, budget=1e-9))   # stopped after control step 1
    assert not row["complete"] and row["steps_run"] == 1 and row["steps"] == 100
    assert row["episode_s"] > 50 * row["step_ms"] / 1e3 and row["mean_actor_steps"] == 70.0
    sh = run_one(dict(spec, recording_share=True))          # record.every = 1 against first-and-last only
    assert sh["kind"] == "recording_share" and sh["complete"] and sh["steps"] == 10
    assert sh["share"] == pytest.approx(1.0 - sh["without_s"] / sh["with_s"])


def test_specs_defaults_and_errors():
    class A:
        batches, dtypes, devices, duration, quick, numpy_ships = None, "float64,float32", "cpu", 30.0, False, 2
    specs = _specs(A)
    runs = [(s["controller"], s.get("implementation", "auto"), s["dtype"], s["batch"], bool(s.get("recording_share")))
            for s in specs]
    for ctrl in ("tdc", "actdc"):
        for dt in ("float64", "float32"):
            assert [r[3] for r in runs if r[:3] == (ctrl, "auto", dt) and not r[4]] == [1, 64, 1024, 8192]
        assert (ctrl, "auto", "float64", 1024, True) in runs         # what recording costs
    assert ("actdc", "generic", "float64", 1024, False) in runs and ("numpy", "auto", "float64", 2, False) in runs
    assert all(s["threads"] == 1 and s["budget"] == 30.0 for s in specs)
    A.batches = "3,5"
    assert ("actdc", "generic", 5) in [(s["controller"], s.get("implementation"), s["batch"]) for s in _specs(A)]
    for field, bad, msg in (("batches", "2,x", "--batches"), ("dtypes", "float16", "--dtypes: 'float16'"),
                            ("devices", "tpu", "--devices: 'tpu'")):
        B = type("B", (A,), {field: bad})
        with pytest.raises(ValueError, match=msg):
            _specs(B)


def test_targets_report():
    def row(ctrl, impl, b, episode, complete=True, rate=None):
        return {"controller": ctrl, "implementation": impl, "device": "cpu", "dtype": "float64", "batch": b,
                "episode_s": episode, "complete": complete, "record_every": 1,
                "ship_steps_per_s": rate if rate is not None else b * 1500 / episode}
    rows = [row("actdc", "fast", 1024, 10.0), row("actdc", "fast", 1, 6.0, complete=False),
            dict(row("numpy", "numpy-port", 1, 7.0), record_every=None)]
    by = {t["target"]: t for t in targets_report(rows)}
    t1024 = by["AC-TDC, B = 1024, float64, cpu: episode <= 20 s"]
    assert t1024["status"] == "met" and t1024["factor"] == 0.5
    t1 = by["AC-TDC, B = 1, float64, cpu: episode <= 3 s"]
    assert t1["status"] == "missed" and t1["factor"] == 2.0 and t1["extrapolated"]
    sp = by["AC-TDC, B = 1024, float64, cpu: >= 300x the NumPy port's ship-steps/s"]
    # (1024 * 1500 / 10) / (1500 / 7) = 716.8
    assert sp["status"] == "met" and sp["measured_ratio"] == pytest.approx(716.8)
    assert by["TDC, B = 1024, float64, cpu: episode <= 2 s"]["status"] == "not measured"


def test_worker_subprocess_protocol():
    """One configuration in its own process, as `acship bench` runs each."""
    row = _run_subprocess(dict(controller="tdc", batch=1, dtype="float32", device="cpu", duration=0.1, budget=60))
    assert "error" not in row, row
    assert row["dtype"] == "float32" and row["steps"] == 5 and row["complete"]
    json.dumps(row)
