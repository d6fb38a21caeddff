"""The three plugins of this folder driven from Python instead of the CLI.

    python examples/run_from_python.py
"""

from pathlib import Path

import acship

here = Path(__file__).resolve().parent
plugins = [str(here / f) for f in ("pid_controller.py", "spiral_path.py", "clipped_step.py")]

pid = acship.load_config("case1_tdc", ["controller.kind=pid_ff", "sim.duration=10.0"], plugins=plugins, batch=4)
tdc = acship.load_config("case1_tdc", ["sim.duration=10.0"], batch=4)
for name, cfg in (("PID + feed-forward", pid), ("TDC (paper)", tdc)):
    r = acship.simulate(cfg)
    agg = r.aggregate
    print(f"{name:20s} RMSE x {agg['rmse_x_all']['mean']:.4f} m, effort {agg['effort_all']['mean']:.1f}")

spiral = acship.load_config("case1_tdc", ["path.kind=spiral", "sim.duration=10.0"], plugins=plugins)
print("spiral, TDC: RMSE y", round(float(acship.simulate(spiral).aggregate["rmse_y_all"]["mean"]), 4), "m")

clipped = acship.load_config("case1_actdc", ['controller.learner.actor_step="clipped"', "sim.duration=2.0"],
                             plugins=plugins, batch=2)
r = acship.simulate(clipped)
print("AC-TDC with the clipped actor step:", r.extra["learner_implementation"], "path,",
      f"RMSE x {r.aggregate['rmse_x_all']['mean']:.4f} m")
