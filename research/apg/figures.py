"""Figures of docs/APG.md from an `acship apg train` folder and `acship apg gradients --out` files.

    python research/apg/figures.py RUN --gradients init.json[,trained.json] --out docs/apg
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    """Write training.png (cost and position RMSE per iteration) and gradients.png (|dJ/dtheta| over H)."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run", help="an acship apg train folder")
    ap.add_argument("--gradients", default="", help="comma-separated label=file.json of acship apg gradients")
    ap.add_argument("--out", required=True, help="folder for the PNG files")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    hist = json.loads((Path(args.run) / "history.json").read_text())
    it = [h["iteration"] for h in hist]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(it, [h["cost"] for h in hist], "o-")
    ax[0].set(xlabel="iteration (one 30 s episode, fresh noise)", ylabel="mean step cost", title="training cost")
    ax[1].plot(it, [h["rmse_pos"] for h in hist], "o-")
    ax[1].set(xlabel="iteration", ylabel="position RMSE (m)", title="training episodes")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "training.png", dpi=120)
    if args.gradients:
        fig, ax = plt.subplots(figsize=(5, 3.4))
        for item in args.gradients.split(","):
            label, _, path = item.partition("=")
            rows = json.loads(Path(path).read_text())
            H = [r["horizon"] for r in rows]
            ax.loglog(H, [r["grad_norm"] for r in rows], "o-", label=f"{label}: |dJ_H/dtheta|, J_H the mean")
            ax.loglog(H, [r["grad_norm"] * r["horizon"] for r in rows], "s--", label=f"{label}: x H (the sum)")
        ax.set(xlabel="horizon H (control steps of 0.02 s)", ylabel="gradient norm", title="gradient over the horizon")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "gradients.png", dpi=120)


if __name__ == "__main__":
    main()
