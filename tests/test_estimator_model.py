"""The estimator's model of the ship is its own: ``[estimator.model]``,
default the nominal paper preset, whatever ``[plant]`` says."""

import numpy as np
import pytest
import torch

from acship import load_config
from acship.config import ConfigError
from acship.engine.runner import simulate
from acship.estimation import build_observer
from acship.plant.cybership2 import INERTIA_PRESETS, ShipParams
from acship.studies.robustness import study as robustness

EKF = ["sensors.enabled=true", 'estimator.kind="ekf"', "sim.duration=1.0"]


def filter_M(cfg):
    params = ShipParams.from_config(cfg.plant, torch.float64, "cpu")
    return build_observer(cfg, params).model.params.M


def test_plant_changes_leave_the_filter_on_the_nominal_model():
    nominal = torch.tensor(INERTIA_PRESETS["paper"], dtype=torch.float64)
    cfg = load_config("case1_tdc", EKF + ["plant.inertia_scale=1.3", 'plant.damping="skjetne2004"'])
    assert torch.equal(filter_M(cfg), nominal)
    assert cfg.estimator.model.inertia == "paper" and cfg.estimator.model.damping == "paper"
    # the filter's own section changes the filter (and not the true ship)
    cfg2 = load_config("case1_tdc", EKF + ["estimator.model.inertia_scale=1.3"])
    assert torch.allclose(filter_M(cfg2), 1.3 * nominal) and cfg2.plant.inertia_scale == 1.0


def test_default_model_matches_the_default_plant_so_default_runs_are_unchanged():
    cfg = load_config("case1_tdc", EKF, batch=2)
    same = load_config("case1_tdc", EKF + ["estimator.model.inertia_scale=1.0"], batch=2)
    a, b = simulate(cfg).arrays, simulate(same).arrays
    np.testing.assert_array_equal(a["eta_hat"], b["eta_hat"])


def test_mismatch_changes_the_truth_not_the_estimate_model():
    matched = simulate(load_config("case1_tdc", EKF, batch=2))
    heavy = simulate(load_config("case1_tdc", EKF + ["plant.inertia_scale=1.25"], batch=2))
    assert not np.array_equal(matched.arrays["eta"], heavy.arrays["eta"])


@pytest.mark.parametrize("override, match", [
    ("estimator.model.inertia_scale=0", r"estimator\.model\.inertia_scale: 0\.0 is out of range"),
    ("estimator.model.inertia_matrix=[[1, 2, 0], [2, 1, 0], [0, 0, 1]]", r"estimator\.model\.inertia_matrix"),
    ('estimator.model.damping_coefficients={d99 = [1, 2, 3]}', r"estimator\.model\.damping_coefficients\.d99"),
    ('estimator.model.inertia="heavy"', r"estimator\.model\.inertia: 'heavy' is not allowed"),
])
def test_model_section_is_checked_under_its_own_key(override, match):
    with pytest.raises(ConfigError, match=match):
        load_config("case1_tdc", EKF + [override])


def test_robustness_study_has_the_mismatch_case():
    rows, wall = robustness.run_cell("case1_tdc", "ekf-mismatch", [0.0, 0.05], ships=2, extra=["sim.duration=1.0"])
    assert [r["observer"] for r in rows] == ["ekf-mismatch"] * 2
    assert all(np.isfinite(r["seen_pos_err_m"]) for r in rows)
