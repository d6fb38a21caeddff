"""A diverged ship is frozen whole.

Ship 1 of three is kicked by a huge disturbance at step K0, so it diverges at step K0 + 1.
From that step on every recorded array of it (states, inputs, J and the learner's
statistics, the output weights over time) is NaN, its final weights are those at
divergence (the weights after step K0's update, the last one it took), nothing of it
learns on, and the other ships are bit-identical to a run in which nothing diverged.
"""

import re

import numpy as np
import pytest

from acship import load_config
from acship.engine.runner import simulate
from acship.plant.disturbance import Disturbance

K0, SHIP, B = 20, 1, 3   # short: the generic path's autograd loops cost ~0.1 s a step


class Kick(Disturbance):
    """The configured disturbance, plus Gamma = 1e9 on ship SHIP at step K0 (a test-only disturbance)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.stochastic = self.stochastic.clone()
        self.stochastic[K0, SHIP] = 1e9


def runs(preset, *overrides):
    cfg = load_config(preset, ["sim.duration=0.7", "record.ships=[0, 1, 2]", *overrides], batch=B, seed=4)
    # both on the eager runner (a caller's disturbance always is): bit-for-bit comparable
    return simulate(cfg, disturbance=Kick), simulate(cfg, disturbance=Disturbance)


def check_frozen(kicked, calm):
    a, c = kicked.arrays, calm.arrays
    assert [d["ship"] for d in kicked.diverged] == [SHIP] and kicked.diverged[0]["step"] == K0 + 1
    assert a["diverged_step"].tolist() == [-1, K0 + 1, -1] and calm.diverged == []
    others = [i for i in range(B) if i != SHIP]
    for name, arr in a.items():
        if (name == "eta_d" or not isinstance(arr, np.ndarray) or arr.ndim < 2 or arr.shape[1] != B
                or arr.dtype.kind != "f"):
            continue  # eta_d is the path, not a ship's
        # the other ships: bit-identical to the calm run
        np.testing.assert_array_equal(arr[:, others], c[name][:, others], err_msg=name)
        # the kicked ship: whole up to its divergence, NaN from the divergence step on
        idx = a["step_index"] if arr.shape[0] == len(a["step_index"]) else a["input_step_index"]
        after = idx >= K0 + 1
        assert np.isnan(arr[after, SHIP]).all(), name
        before = idx <= K0 if name not in ("gamma", "gamma_tilde") else idx < K0
        np.testing.assert_array_equal(arr[before, SHIP], c[name][before, SHIP], err_msg=name)
    return a


@pytest.mark.parametrize("impl", ["fast", "generic"])
def test_diverged_actdc_ship_frozen_whole(impl):
    kicked, calm = runs("case1_actdc", f'controller.learner.implementation="{impl}"')
    assert kicked.extra["learner_implementation"] == impl
    a = check_frozen(kicked, calm)
    # weights over time (record.ships = [0, 1, 2]): NaN from the divergence step on, like every array
    for name in ("W_a2_t", "W_c2_t"):
        w, wc = a[name], calm.arrays[name]
        assert np.isnan(w[K0 + 1:, SHIP]).all() and np.isfinite(w[:K0 + 1, SHIP]).all(), name
        np.testing.assert_array_equal(w[:K0 + 1, SHIP], wc[:K0 + 1, SHIP], err_msg=name)
        np.testing.assert_array_equal(w[:, [0, 2]], wc[:, [0, 2]], err_msg=name)
    # final weights: those at divergence, i.e. after step K0's update (the W_t sample at K0)
    final = kicked.extra["weights_files"]["weights_final.npz"]
    calm_final = calm.extra["weights_files"]["weights_final.npz"]
    np.testing.assert_array_equal(final["W_a2"][SHIP], a["W_a2_t"][K0, SHIP])
    np.testing.assert_array_equal(final["W_c2"][SHIP], a["W_c2_t"][K0, SHIP])
    assert not np.array_equal(final["W_a2"][SHIP], calm_final["W_a2"][SHIP])  # it did stop learning
    for k in final:  # the input layers (frozen by the paper's rule) and the other ships
        np.testing.assert_array_equal(final[k][[0, 2]], calm_final[k][[0, 2]], err_msg=k)
        assert np.isfinite(final[k]).all(), k


def test_diverged_tdc_ship_frozen_whole():
    kicked, calm = runs("case1_tdc")
    check_frozen(kicked, calm)


def test_divergence_reason_names_the_component_and_bound_and_the_time_is_rounded(capsys):
    """dt = 0.04, kicked at step 200: diverged at step 201, t = 201 * 0.04 = 8.040000000000001 in
    floating point, printed and stored as 8.04."""
    from acship.engine.runner import divergence_reason

    assert divergence_reason([0.0, 5.1289, 0, 0, 0, 0], 5.1, 10.0) == "|y| = 5.13 > sim.position_bound = 5.1"
    assert divergence_reason([0.0, 5.1001, 0, 0, 0, 0], 5.1, 10.0) == "|y| = 5.1001 > sim.position_bound = 5.1"
    assert divergence_reason([0, 0, 0, 0, -12.5, 0], 5.1, 10.0) == "|v| = 12.5 > sim.velocity_bound = 10"
    assert divergence_reason([0, 0, 0, 0, 0, float("nan")], 5.1, 10.0) == "r = nan (not finite)"

    class LateKick(Disturbance):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.stochastic = self.stochastic.clone()
            self.stochastic[200, 0] = 2e3  # |u| jumps by ~80 m/s > 50

    cfg = load_config("case1_tdc", ["sim.dt=0.04", "sim.duration=8.4", "sim.velocity_bound=50",
                                    "sim.position_bound=1e9"], batch=1)
    capsys.readouterr()
    res = simulate(cfg, disturbance=LateKick)
    d = res.diverged[0]
    assert d["step"] == 201 and d["t"] == 8.04 and 201 * 0.04 != 8.04
    assert re.fullmatch(r"\|[uvr]\| = [\d.e+]+ > sim\.velocity_bound = 50", d["reason"]), d["reason"]
    assert f"diverged at step 201 (t = 8.04 s): {d['reason']}; its later samples are NaN" in capsys.readouterr().err
