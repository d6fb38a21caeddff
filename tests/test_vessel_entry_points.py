"""The supply vessel through the entry points beside `simulate` (docs/VESSELS.md, "In the closed-loop engine").

`acship sweep` and `acship train` run the same closed loop as `simulate`: a sweep cell's metric equals a
`simulate` run of the cell's config, and the first training episode of AC-TDC (from its initial weights)
equals a one-episode `simulate` of the same config, on the supply vessel as on CyberShip II.
"""

from __future__ import annotations

import json
import warnings

import numpy as np

from acship.config import load_config, preset_path
from acship.engine.runner import simulate

BASE = preset_path("supply_dp")


def _quiet_simulate(cfg):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")        # engine = 'auto' on another vessel: the eager engine, said once
        return simulate(cfg)


def test_sweep_cells_on_the_supply_vessel_equal_simulate(tmp_path):
    from acship.sweeps import sweep as sw

    p = tmp_path / "sweep.toml"
    p.write_text(f'name = "supply"\nbase = "{BASE}"\nships = 2\nseed = 3\nmetrics = ["rmse_x_all", "rmse_y_all"]\n'
                 '[set]\n"sim.duration" = 5.0\n[grid]\n"controller.kp" = [0.01, 0.04]\n')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sw.run_sweep(sw.load_sweep(p), tmp_path / "out", progress=False)
    assert res["ran"] == 2 and res["failed"] == 0
    means = {(r["controller.kp"], r["metric"]): float(r["mean"]) for r in res["rows"]}
    for kp in ("0.01", "0.04"):
        want = _quiet_simulate(load_config(BASE, ["sim.duration=5.0", f"controller.kp={kp}"], batch=2, seed=3))
        for m in ("rmse_x_all", "rmse_y_all"):
            np.testing.assert_allclose(means[kp, m], want.per_ship[m].mean(), rtol=1e-12, err_msg=(kp, m))
    assert means["0.01", "rmse_x_all"] != means["0.04", "rmse_x_all"]     # the grid reaches the controller


def test_train_actdc_on_the_supply_vessel_first_episode_equals_simulate(tmp_path):
    from acship.cli import main

    sets = ['controller.kind="actdc"', "sim.duration=4.0", "metrics.t_after=1.0"]
    out = tmp_path / "train"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["train", str(BASE), "--episodes", "2", "--batch", "2", "--seed", "5", "--out", str(out),
                   "--no-progress", *[x for s in sets for x in ("--set", s)]])
    assert rc == 0 and (out / "checkpoints" / "final.pt").exists()
    episodes = json.loads((out / "episodes.json").read_text())
    assert [e["episode"] for e in episodes] == [0, 1]
    want = _quiet_simulate(load_config(BASE, sets, batch=2, seed=5))
    for m in ("rmse_x_all", "rmse_y_all", "rmse_psi_all", "rmse_x_after"):
        np.testing.assert_allclose(episodes[0][m], want.per_ship[m].mean(), rtol=1e-10, err_msg=m)
