"""Every torch comparison controller (PID, ST-SMC + TDE, backstepping, LADRC) is batched over ships and runs in
float64 and float32: ship i of a batch is ship i run in a smaller batch (each ship draws its own noise, D8),
float32 follows float64 over a disturbed episode, and each runs from its config through `acship simulate`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import acship
from acship.cli import main

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "research/configs"
KINDS = ["pid", "stsmc", "backstepping", "adrc"]
SETS = ["sim.duration=4", "disturbance.stochastic_windows=[[0.0, 4.0]]",
        "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"]


@pytest.mark.parametrize("kind", KINDS)
def test_ship_i_does_not_depend_on_the_batch_and_float32_follows_float64(kind):
    big = acship.simulate(acship.load_config(CFG / "case2_tdc.toml", [f"controller.kind={kind}", *SETS], batch=4))
    small = acship.simulate(acship.load_config(CFG / "case2_tdc.toml", [f"controller.kind={kind}", *SETS], batch=2))
    np.testing.assert_allclose(big.arrays["U"][:, :2], small.arrays["U"], rtol=1e-12, atol=1e-12)
    assert not np.allclose(big.arrays["U"][:, 0], big.arrays["U"][:, 1])      # the ships differ (own noise)
    f32 = acship.simulate(acship.load_config(CFG / "case2_tdc.toml", [f"controller.kind={kind}", *SETS,
                                                                      'dtype="float32"'], batch=4))
    assert f32.arrays["eta"].dtype == np.float32
    np.testing.assert_allclose(f32.arrays["eta"], big.arrays["eta"], rtol=0, atol=2e-3)


@pytest.mark.parametrize("kind", [*KINDS, "mpc"])
def test_each_runs_from_its_case_config_through_acship_simulate(kind, tmp_path):
    for case in (1, 2):
        out = tmp_path / f"case{case}"
        rc = main(["simulate", str(CFG / f"case{case}_{kind}.toml"), "--set", "sim.duration=0.2", "--batch", "2",
                   "--out", str(out), "--no-progress"])
        assert rc == 0
        m = json.loads((out / "metrics.json").read_text())
        assert m["n_ships"] == 2 and m["n_diverged"] == 0
        with np.load(out / "trajectory.npz") as z:
            assert np.isfinite(z["U"]).all()
