"""Disturbance windows and other keys that could be silent no-ops.

Windows must be finite, 0 <= t0 < t1, disjoint (errors: tests/test_bad_input.py); what a
user may well mean is a warning naming the key, logged once by the runner: a window past
``sim.duration`` (cut there), one shorter than a step, a ``metrics.t_after`` after the end.
"""

import numpy as np
import pytest

from acship import load_config
from acship.config.checks import config_warnings
from acship.engine import runner
from acship.engine.runner import simulate
from acship.plant.disturbance import delta_schedule, window_mask


def test_window_steps_follow_d8_and_are_cut_at_the_end():
    m = window_mask([[0.0, 0.1], [0.5, 1e308]], steps=40, h=0.02).numpy()  # 1e308 / h would overflow
    assert np.flatnonzero(m).tolist() == [0, 1, 2, 3, 4] + list(range(25, 40))
    d = delta_schedule([[0.2, 0.3]], [[1.0, 2.0, 3.0]], steps=40, h=0.02).numpy()
    assert np.flatnonzero(d[:, 0]).tolist() == [10, 11, 12, 13, 14]


def test_a_huge_window_end_runs_and_matches_the_run_long_window():
    a = simulate(load_config("case1_tdc", ["sim.duration=0.5", "disturbance.stochastic_windows=[[0.1, 1e300]]",
                                           "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"], batch=2))
    b = simulate(load_config("case1_tdc", ["sim.duration=0.5", "disturbance.stochastic_windows=[[0.1, 0.5]]",
                                           "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"], batch=2))
    np.testing.assert_array_equal(a.arrays["gamma"], b.arrays["gamma"])
    assert not a.arrays["gamma"][:5].any() and a.arrays["gamma"][5:].all()


@pytest.mark.parametrize("overrides, key, what", [
    (["disturbance.stochastic_windows=[[0.5, 3.0]]", "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"],
     r"disturbance.stochastic_windows[0] = [0.5, 3.0]", "ends after sim.duration = 1 s: it is cut there"),
    (["disturbance.deterministic_windows=[[2.0, 3.0]]"],
     r"disturbance.deterministic_windows[0] = [2.0, 3.0]", "starts at or after sim.duration = 1 s: it has no effect"),
    (["disturbance.deterministic_windows=[[0.5, 0.505]]"],
     r"disturbance.deterministic_windows[0] = [0.5, 0.505]", "is shorter than one step (sim.dt = 0.02 s)"),
    (["metrics.t_after=2.0"], "metrics.t_after = 2 s", "is after sim.duration = 1 s"),
])
def test_what_a_user_may_mean_is_a_warning_naming_the_key(overrides, key, what, capsys, monkeypatch):
    monkeypatch.setattr(runner, "_WARNED", set())
    cfg = load_config("case1_tdc", ["sim.duration=1.0", "disturbance.stochastic_windows=[]",
                                    "disturbance.stochastic_delta=[]", "metrics.t_after=0.5", *overrides])
    assert any(key in w and what in w for w in config_warnings(cfg)), config_warnings(cfg)
    capsys.readouterr()
    simulate(cfg)
    simulate(cfg)  # once per process
    err = capsys.readouterr().err
    assert err.count(key) == 1 and f"acship: warning: {key}" in err, err


def test_default_record_ships_fit_any_batch_but_explicit_ones_must():
    run = simulate(load_config("case1_actdc", ["sim.duration=0.04"], batch=2))
    assert run.arrays["weights_ships"].tolist() == [0, 1]  # the default [0, 1, 2, 3], clipped
    with pytest.raises(Exception, match=r"record\.ships: ship 3 is outside the batch"):
        load_config("case1_actdc", ["record.ships=[0, 3]"], batch=2)
    with pytest.raises(Exception, match=r"record\.ships: expected distinct ship indices"):
        load_config("case1_actdc", ["record.ships=[1, 1]"], batch=2)
