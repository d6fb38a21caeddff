"""Batch invariance, bit for bit: ship i of a batch of B is identical to
ship i of any other batch, on every CPU path.

Each ship draws its own random streams (acship.seeding), so this holds when no kernel's
result depends on the batch size or on a ship's place in the batch.  The fast AC-TDC path
broke it through ``Tensor.pow`` (vector and scalar code give different last bits) and is
checked over the presets' full 30 s; the generic path's autograd loops cost ~0.1 s a step,
so it is checked over 1 s with B up to 16 (its kernels are the same at every step).
"""

import numpy as np
import pytest
import torch

from acship import load_config
from acship.engine.runner import simulate

BATCHES = (64, 16, 5, 1)


def assert_batch_invariant(preset, overrides, batches=BATCHES, keys=("eta", "nu", "U")):
    runs = {B: simulate(load_config(preset, overrides, batch=B, seed=7)) for B in batches}
    big = max(batches)
    for B in batches:
        assert runs[B].diverged == [], (preset, B)
        for k in keys:
            got, want = runs[B].arrays[k], runs[big].arrays[k][:, :B]
            assert np.array_equal(got, want), (f"{preset} {overrides}: {k} of ships 0..{B - 1} of a batch of {B} "
                                               f"differs from a batch of {big} by {np.max(np.abs(got - want)):.3g}")
    return runs


@pytest.mark.slow
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_fast_actdc_is_batch_invariant_over_30_s(case):
    runs = assert_batch_invariant(f"{case}_actdc", ["sim.duration=30", 'controller.learner.implementation="fast"'],
                                  keys=("eta", "nu", "U", "u_ac", "J", "e_c"))
    assert all(r.extra["learner_implementation"] == "fast" for r in runs.values())
    for B, r in runs.items():  # and the learned weights
        for name, w in r.extra["weights_files"]["weights_final.npz"].items():
            assert np.array_equal(w, runs[64].extra["weights_files"]["weights_final.npz"][name][:B]), name


# auto: the fused kernel (its double and its float instantiation); fast: the eager runner
@pytest.mark.slow
@pytest.mark.parametrize("impl,dtype", [("auto", "float64"), ("auto", "float32"), ("fast", "float64")])
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_tdc_is_batch_invariant_over_30_s(case, impl, dtype):
    assert_batch_invariant(f"{case}_tdc", ["sim.duration=30", f'controller.learner.implementation="{impl}"',
                                           f'dtype="{dtype}"'])


@pytest.mark.slow
@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_fused_actdc_is_batch_invariant_over_30_s(case, dtype):
    runs = assert_batch_invariant(f"{case}_actdc", ["sim.duration=30", f'dtype="{dtype}"'],
                                  keys=("eta", "nu", "U", "u_ac", "J", "e_c"))
    from conftest import expected_implementation

    assert all(r.extra["learner_implementation"] == expected_implementation(r.config) for r in runs.values())


@pytest.mark.slow
def test_generic_actdc_is_batch_invariant():
    runs = assert_batch_invariant("case1_actdc", ["sim.duration=1.0", 'controller.learner.implementation="generic"'],
                                  batches=(16, 5, 1), keys=("eta", "nu", "U", "u_ac", "J"))
    assert all(r.extra["learner_implementation"] == "generic" for r in runs.values())


@pytest.mark.parametrize("preset", ["case1_tdc", "case2_actdc"])
def test_sensors_and_ekf_are_batch_invariant(preset):
    # the EKF's batched Jacobians (torch.func.jacrev) and 6x6 products: 1 s, B up to 16
    assert_batch_invariant(preset, ["sim.duration=1.0", "sensors.enabled=true", 'estimator.kind="ekf"'],
                           batches=(16, 5, 1), keys=("eta", "U", "z", "eta_hat", "P_eta"))


#: On CUDA a library may pick kernels by problem size and does not promise bit-identity; this is
#: the bound the test holds the fast path to there (U over 5 s).  NOT YET MEASURED on a device
#: (the session that wrote it had none): docs/RELIABILITY.md says so; replace it by the measured
#: maximum (with a margin) on the first CUDA run.
CUDA_BOUND_U = 1e-9


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_fast_actdc_batch_bound_on_cuda():
    runs = {B: simulate(load_config("case1_actdc", ["sim.duration=5"], batch=B, seed=7, device="cuda"))
            for B in BATCHES}
    worst = max(float(np.max(np.abs(runs[B].arrays["U"] - runs[64].arrays["U"][:, :B]))) for B in BATCHES)
    print(f"CUDA: max |U(ship i of B) - U(ship i of 64)| over 5 s = {worst:.3g}")
    assert worst <= CUDA_BOUND_U
