"""The fused kernel in float32 ("float32 agreement to a documented tolerance").

``dtype = "float32"`` runs the kernel's float instantiation (``fused_run_f32``: every state,
weight, sum and vector tanh in float).  Its run is held, over full 30 s episodes of both cases,
AC-TDC and TDC, B = 5 (and B = 1, which is ship 0 of B = 5 bit for bit), to two references:

- the eager float32 runner (``controller.learner.implementation = "fast"``; TDC on the eager
  runner): torch's float32, an independent computation of the same run in the same precision;
- the float64 run (the kernel's double instantiation, itself equal to the generic torch.optim
  path to 1e-10 in tests/test_fused.py): how far float32 drifts from the exact computation.

Neither reference can be met bit for bit: float32 rounds every operation to eps = 6e-8, the
kernel and torch round in different orders and evaluate tanh, sin and cos differently, and
1500 control steps of a closed loop carry those last-bit differences on.  TDC amplifies them
most: eq. 18 divides a second difference of eta by h^2 = 4e-4 and multiplies by Mbar (about 30),
so U differs by ~1e-3 N where eta differs by ~1e-5 m.  The AC-TDC learner's discrete stopping
decisions (D26) change the critic's step count at a few percent of the ship-steps (by up to 10
steps, where the critic's contraction factor is close to 1), yet its trajectories differ no more
than TDC's: a step more or less near the tolerance moves the weights by little.

Tolerances (absolute; a metric relative), with the largest difference measured over the 4
presets x 5 ships against either reference in brackets; the eager float32 runner itself differs
from float64 by as much as the kernel does (docs/PERFORMANCE.md has the table):

    eta, nu, gamma           1e-4   [1.7e-5]        U, u_tdc        1e-2   [2.4e-3]
    u_ac                     3e-4   [5.7e-5]        J, e_c, e_a     2e-3   [2.9e-4]
    weights (over time, final)  4e-3   [6.9e-4]     D31 metrics     2e-4 relative [2.8e-5; rmse 1.3e-5]
    critic / actor step counts: differ at <= 10% of the ship-steps  [3.1%; the actor's never]

and, against the eager float32 runner, what both take from the same float32 set-up exactly: the
held noise Gamma_tilde (D8), the path (D10), the initial weights (D21) and the learning rates (D28).
The float32 run must also differ from float64 by more than rounding a float64 run to float32
would (half an ulp, 2.4e-7 at |eta| <= 6): so a kernel that ran in double and rounded at the end
fails here, as does one that returned float64 arrays (the dtypes are checked against the eager
float32 run's).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from acship.config import load_config
from acship.engine.fused_backend import fused_supported, run_fused
from acship.engine.runner import Simulation
from acship.errors import ConfigError

CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"

#: absolute tolerances of the float32 kernel's arrays against either reference (module docstring)
TOL = {"eta": 1e-4, "nu": 1e-4, "gamma": 1e-4, "gamma_tilde": 1e-4, "eta_d": 1e-4, "U": 1e-2, "u_tdc": 1e-2,
       "u_ac": 3e-4, "J": 2e-3, "e_c": 2e-3, "e_a": 2e-3, "W_a2_t": 4e-3, "W_c2_t": 4e-3}
WEIGHTS_TOL = 4e-3
METRICS_RTOL = 2e-4
RHO_RTOL = 1e-7                     # the learning rate rounded to float32 (D28)
STEP_COUNTS_DIFFER_AT_MOST = 0.10   # share of ship-steps where the D26 step counts differ
#: |eta_f32 - eta_f64| must exceed this somewhere: > 4 ulp at |eta| ~ 5, far above rounding a
#: float64 run to float32 (measured 5.9e-6 .. 9.0e-6)
REALLY_FLOAT32 = 1e-6
SAME_SETUP = ("gamma_tilde", "eta_d", "rho_c", "rho_a")    # exactly the eager float32 runner's


def config(case: int, kind: str, dtype: str, batch: int):
    sets = ["sim.duration=30.0", f'dtype="{dtype}"']
    if kind == "actdc":
        sets.append('controller.learner.implementation="fast"')   # the eager reference's path; run_fused ignores it
    return load_config(CONFIGS / f"case{case}_{kind}.toml", sets, batch=batch)


def assert_same_structure(got, ref):
    """The eager float32 run's arrays, metrics and weights files: names, shapes and dtypes."""
    assert list(got.arrays) == list(ref.arrays)
    for name, want in ref.arrays.items():
        assert got.arrays[name].shape == want.shape and got.arrays[name].dtype == want.dtype, name
    assert list(got.per_ship) == list(ref.per_ship)
    assert all(got.per_ship[k].dtype == v.dtype for k, v in ref.per_ship.items())
    for fname, want in ref.extra.get("weights_files", {}).items():
        have = got.extra["weights_files"][fname]
        assert list(have) == list(want)
        assert all(have[k].dtype == w.dtype and have[k].shape == w.shape for k, w in want.items()), fname


def assert_within_tolerance(got, ref, label: str):
    for name, tol in TOL.items():
        if name not in ref.arrays:
            continue
        a, b = got.arrays[name].astype(np.float64), ref.arrays[name].astype(np.float64)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{label} {name}: NaN mask")
        np.testing.assert_allclose(a, b, rtol=0, atol=tol, err_msg=f"{label} {name}")
    for name in ("rho_c", "rho_a"):
        if name in ref.arrays:
            np.testing.assert_allclose(got.arrays[name], ref.arrays[name], rtol=RHO_RTOL, err_msg=f"{label} {name}")
    for name in ("n_critic_steps", "n_actor_steps"):
        if name in ref.arrays:
            share = float(np.mean(got.arrays[name] != ref.arrays[name]))
            assert share <= STEP_COUNTS_DIFFER_AT_MOST, f"{label} {name}: differ at {share:.1%} of the ship-steps"
    for key, want in ref.per_ship.items():
        np.testing.assert_allclose(got.per_ship[key], want, rtol=METRICS_RTOL, atol=0, err_msg=f"{label} {key}")
    assert got.diverged == ref.diverged == []
    if ref.extra.get("weights_files"):
        for fname, want in ref.extra["weights_files"].items():
            for k, w in want.items():
                np.testing.assert_allclose(got.extra["weights_files"][fname][k].astype(np.float64), w, rtol=0,
                                           atol=WEIGHTS_TOL, err_msg=f"{label} {fname} {k}")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["actdc", "tdc"])
@pytest.mark.parametrize("case", [1, 2])
def test_float32_full_episode_within_tolerance(lib, case, kind):
    eager32 = Simulation(config(case, kind, "float32", 5)).run()
    f32 = run_fused(config(case, kind, "float32", 5), lib=lib)
    f64 = run_fused(config(case, kind, "float64", 5), lib=lib)
    alone = run_fused(config(case, kind, "float32", 1), lib=lib)

    assert f32.arrays["eta"].dtype == np.float32 and f64.arrays["eta"].dtype == np.float64
    assert_same_structure(f32, eager32)
    if kind == "actdc":
        assert eager32.extra["learner_implementation"] == "fast" and f32.extra["learner_implementation"] == "fused"
        init, want = f32.extra["weights_files"]["weights_init.npz"], eager32.extra["weights_files"]["weights_init.npz"]
        assert all(np.array_equal(init[k], want[k]) for k in want)            # D21, the same float32 draws
    for name in SAME_SETUP:
        if name in eager32.arrays:
            np.testing.assert_array_equal(f32.arrays[name], eager32.arrays[name], err_msg=name)

    assert_within_tolerance(f32, eager32, "float32 kernel vs eager float32")
    assert_within_tolerance(f32, f64, "float32 kernel vs float64")
    worst = float(np.max(np.abs(f32.arrays["eta"].astype(np.float64) - f64.arrays["eta"])))
    assert worst > REALLY_FLOAT32, f"float32 run within {worst:.2g} of float64: not computed in float32?"

    # B = 1 is ship 0 of B = 5, bit for bit (so the tolerances hold there too)
    for name, a in alone.arrays.items():
        b = f32.arrays[name]
        b = b[:1] if name in ("diverged_step", "weights_ships") else b[:, :1] if b.ndim >= 2 else b
        assert np.array_equal(a, b), name
    assert all(np.array_equal(alone.per_ship[k], v[:1]) for k, v in f32.per_ship.items())
    for fname, w in f32.extra.get("weights_files", {}).items():
        assert all(np.array_equal(alone.extra["weights_files"][fname][k], v[:1]) for k, v in w.items()), fname

def test_float32_tanh_within_4_ulp(lib):
    """The kernel's float vector tanh (Cephes tanhf / expf) against float64 tanh, in float32 ulp."""
    x = np.concatenate([np.linspace(-30, 30, 200001), np.geomspace(1e-38, 1.0, 1001), -np.geomspace(1e-38, 1.0, 101),
                        [0.0, 0.625, -0.625, np.nextafter(np.float32(0.625), np.float32(0)), 9.0, 44.0]])
    x = x.astype(np.float32)
    y = np.empty_like(x)
    lib.fused_tanh_f32(x.size, x.ctypes.data, y.ctypes.data)
    ref = np.tanh(x.astype(np.float64))
    ulp = np.spacing(np.abs(ref).astype(np.float32)).astype(np.float64)
    assert (np.abs(y - ref) <= 4 * ulp).all()
    z = np.array([np.nan, np.inf, -np.inf, 3e38, -3e38], np.float32)
    w = np.empty_like(z)
    lib.fused_tanh_f32(z.size, z.ctypes.data, w.ctypes.data)
    assert np.isnan(w[0]) and list(w[1:]) == [1.0, -1.0, 1.0, -1.0]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_config_fused_accepts_float32_and_float64(dtype):
    """``implementation = "fused"`` is a config error only where the kernel cannot run (the CPU, the
    truth, ...); float32 is no longer one of those."""
    sets = [f'dtype="{dtype}"', 'controller.learner.implementation="fused"']
    cfg = load_config(CONFIGS / "case1_actdc.toml", sets)
    assert fused_supported(cfg) == (True, "")
    with pytest.raises(ConfigError, match="'fused' is not possible here .*truth"):
        load_config(CONFIGS / "case1_actdc.toml", [*sets, "sensors.enabled=true"])
