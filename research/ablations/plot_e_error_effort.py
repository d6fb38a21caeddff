"""Study e figure: tracking error against control effort on log axes (the sweep's scatter is linear).

Reads runs/ablations/e/results.csv and, for AC-TDC at the paper's gains, study a's `paper` cell
(runs/ablations/a/results.csv); writes research/ablations/results/e/e_error_effort_log.png.
    .venv/bin/python research/ablations/plot_e_error_effort.py
"""

import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load(path):
    cells = {}
    for r in csv.DictReader(open(path)):
        cells.setdefault(r["cell"], {})[r["metric"]] = r
    return cells


def errbar(ax, x, y, **kw):
    mx, my = float(x["mean"]), float(y["mean"])
    ax.errorbar(mx, my, xerr=[[mx - float(x["ci_low"])], [float(x["ci_high"]) - mx]],
                yerr=[[my - float(y["ci_low"])], [float(y["ci_high"]) - my]], **kw)
    return mx, my


def main():
    e = load("runs/ablations/e/results.csv")
    a = load("runs/ablations/a/results.csv")
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for m in e.values():
        x, y = m["effort_all"], m["rmse_pos_all"]
        if x["status"] != "ok":
            continue
        tdc = y["label"] == "tdc"
        mx, my = errbar(ax, x, y, fmt="o" if tdc else "s", color="C0" if tdc else "C1",
                        ms=6 if tdc else 9, mfc="C0" if tdc else "none")
        if tdc:
            ax.annotate(f"{float(y['controller.kp']):g}/{float(y['controller.kd']):g}", (mx, my),
                        textcoords="offset points", xytext=(5, 4), fontsize=8)
    paper = next(m for m in a.values() if m["rmse_pos_all"]["label"] == "paper")
    errbar(ax, paper["effort_all"], paper["rmse_pos_all"], fmt="s", ms=9, mfc="none", color="C1")
    ax.plot([], [], "o", color="C0", label="TDC (Kp/Kd)")
    ax.plot([], [], "s", color="C1", mfc="none", label="AC-TDC at 2/2 (study a) and 8/8")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("effort_all = h sum ||U||^2 (mean, 95% CI)")
    ax.set_ylabel("rmse_pos_all [m] (mean, 95% CI)")
    ax.set_title("Study e, case 2: tracking error against control effort")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig("research/ablations/results/e/e_error_effort_log.png", dpi=110)


if __name__ == "__main__":
    main()
