"""The Otter USV follows a waypoint path under a current: ILOS guidance, PID heading autopilot, surge PI.

Two ships start off the path; the 6-DOF Otter (PVS's model) is driven through its two propellers, the
autopilot's yaw moment and the speed controller's surge force allocated to the shaft speeds as PVS's Otter does.
Run it (a few seconds on a CPU; writes a figure):

    python examples/otter_waypoints.py --out otter_waypoints.png

Parameters come from examples/otter_waypoints.toml (or ``--config``): the waypoints, the circle of acceptance,
the guidance law and its table, the autopilot's and speed controller's tables, the current, the step and
duration.
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path

import torch

from acship.errors import ConfigError
from acship.plant.guidance import AUTOPILOTS, GUIDANCE, SPEED_CONTROLLERS, WaypointPath, follow_path
from acship.plant.vessels import build_vessel

HERE = Path(__file__).resolve().parent


def run(cfg: dict) -> dict:
    """Build the parts from ``cfg`` (the .toml's tables) and run them; returns follow_path's arrays and the path."""
    g = cfg["guidance"]
    vessel = build_vessel(cfg["vessel"]["kind"], cfg["vessel"].get("params"))
    starts = torch.tensor(cfg["ships"]["start"], dtype=torch.float64)       # (B, 3): x, y, psi (deg)
    B = starts.shape[0]
    path = WaypointPath(g["waypoints"], B, g["radius"], g.get("switching", "circle"))
    law = GUIDANCE.get(g["kind"])(g.get("params"))
    ap = AUTOPILOTS.get(g["autopilot"]["kind"])(g["autopilot"].get("params"))
    sp = SPEED_CONTROLLERS.get(g["speed"]["kind"])(g["speed"].get("params"))
    eta = torch.zeros(B, vessel.dof, dtype=torch.float64)
    eta[:, 0:2] = starts[:, 0:2]
    eta[:, -1] = starts[:, 2] * math.pi / 180
    nu = torch.zeros(B, vessel.dof, dtype=torch.float64)
    u = torch.zeros(B, len(vessel.actuators.names), dtype=torch.float64)
    s = cfg["sim"]
    cur = cfg.get("current", {})
    current = (cur["speed"], cur["direction_deg"] * math.pi / 180) if cur else None
    with torch.inference_mode():
        out = follow_path(vessel, path, law, ap, sp, eta, nu, u, int(round(s["duration"] / s["h"])), s["h"], current)
    out["done"] = path.done
    out["waypoints"] = path.wp
    return out


def plot(out: dict, h: float, file: str) -> None:
    """North-east track, cross-track error and shaft speeds."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eta, y_e, n = out["eta"].numpy(), out["y_e"].numpy(), out["u"].numpy()
    wp = out["waypoints"].numpy()
    tt = [k * h for k in range(y_e.shape[0])]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    ax[0].plot(wp[:, 1], wp[:, 0], "k--o", label="waypoints")
    for b in range(eta.shape[1]):
        ax[0].plot(eta[:, b, 1], eta[:, b, 0], label=f"ship {b}")
        ax[1].plot(tt, y_e[:, b], label=f"ship {b}")
        ax[2].plot(tt, n[1:, b, 0], label=f"ship {b} n1")
        ax[2].plot(tt, n[1:, b, 1], ls=":", label=f"ship {b} n2")
    ax[0].set(xlabel="east y (m)", ylabel="north x (m)", title="track", aspect="equal")
    ax[1].set(xlabel="t (s)", ylabel="y_e (m)", title="cross-track error")
    ax[2].set(xlabel="t (s)", ylabel="shaft speed (rad/s)", title="propellers")
    for a in ax:
        a.grid(True)
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(file, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Otter USV waypoint following (ILOS)")
    ap.add_argument("--config", default=str(HERE / "otter_waypoints.toml"))
    ap.add_argument("--out", default="otter_waypoints.png")
    a = ap.parse_args(argv)
    try:
        cfg = tomllib.loads(Path(a.config).read_text())
        out = run(cfg)
    except (ConfigError, KeyError, OSError, tomllib.TOMLDecodeError) as exc:
        print(f"error: {a.config}: {exc}", file=sys.stderr)
        return 2
    plot(out, cfg["sim"]["h"], a.out)
    y_e = out["y_e"]
    last_leg = out["leg"] == out["waypoints"].shape[0] - 2
    print(f"done: {out['done'].tolist()}; max |y_e| on the last leg after 20 s on it: "
          f"{[round(float(y_e[last_leg[:, b], b][400:].abs().max()), 3) for b in range(y_e.shape[1])]} m; "
          f"figure: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
