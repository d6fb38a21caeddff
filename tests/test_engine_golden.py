"""The closed loop against arrays written by an earlier commit (tests/fixtures/engine_golden.npz).

Every preset, research config and example config at B = 2 over a short run (its disturbance windows
and second metric window scaled into it, tests/fixtures/make_engine_golden.py): the eager engine
(learner ``fast`` and ``generic``) must give eta, nu, U and every per-ship metric (D31) bit for
bit, the fused kernel to 1e-10; a few steps of the Gymnasium vector env (residual and direct modes)
bit for bit.  The fixture names the commit it came from (``commit``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

FIXTURES = Path(__file__).parent / "fixtures"
GOLDEN = np.load(FIXTURES / "engine_golden.npz")
_spec = importlib.util.spec_from_file_location("make_engine_golden", FIXTURES / "make_engine_golden.py")
MAKER = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(MAKER)
RUNS = [str(r) for r in GOLDEN["runs"]]
FILES = {MAKER.label(p): p for p in MAKER.config_files()}
KERNEL_TOL = 1e-10


def variant_overrides(variant: str) -> list[str]:
    """The settings that select a variant: the eager engine with a learner implementation, or the kernel
    (the fixture's commit named both through controller.learner.implementation)."""
    if variant == "fused":
        return ['engine="fused"']
    return ['engine="eager"', f'controller.learner.implementation="{variant}"']


def test_fixture_is_from_a_commit_and_covers_every_config():
    assert len(str(GOLDEN["commit"])) == 40
    # every config of that commit is still here and checked; configs added since (new controllers) have
    # their own tests against hand-derived values
    assert {r.rsplit("/", 1)[0] for r in RUNS} <= set(FILES)


@pytest.mark.parametrize("run", RUNS)
def test_run_matches_golden(run):
    from acship.config.load import load_config
    from acship.engine.runner import simulate

    name, variant = run.rsplit("/", 1)
    path = FILES[name]
    sets = MAKER.common_overrides(path) + variant_overrides(variant)
    if variant == "generic":
        sets.append(f"sim.duration={MAKER.GENERIC_DURATION}")
    res = simulate(load_config(path, sets))
    keys = [k for k in GOLDEN.files if k.startswith(run + "/")]
    assert len(keys) > len(MAKER.ARRAYS)
    for key in keys:
        want = GOLDEN[key]
        tail = key[len(run) + 1:]
        got = res.per_ship[tail[len("metric/"):]] if tail.startswith("metric/") else res.arrays[tail]
        got = np.asarray(got, dtype=np.float64)
        assert got.shape == want.shape, key
        if variant == "fused":
            np.testing.assert_allclose(got, want, rtol=0, atol=KERNEL_TOL, equal_nan=True, err_msg=key)
        else:
            assert np.array_equal(got, want, equal_nan=True), f"{key}: max diff {np.nanmax(np.abs(got - want))}"


@pytest.mark.parametrize("mode", ["residual", "direct"])
def test_vector_env_matches_golden(mode):
    got = MAKER.env_rollout(mode)
    for k, v in got.items():
        assert np.array_equal(v, GOLDEN[f"env/{mode}/{k}"]), f"env/{mode}/{k}"
