"""The measurement-robustness study's tables and figures (acship.studies.robustness.study's rows:
one per preset, observer and noise level)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ...config import ConfigError


def plot_paired(rows, path) -> Path:
    """The figure of paired changes against the noise-free level, written to ``path``."""
    ta = f"{rows[0]['t_after_s']:g}" if rows else "5"
    metrics = [("d_pos_rmse_after_m", f"change of position RMSE, t >= {ta} s (m)"),
               ("d_psi_rmse_after_deg", f"change of heading RMSE, t >= {ta} s (deg)"),
               ("tv", "total variation of U (N)")]
    return plot(rows, path, metrics, "Paired change against the noise-free level (same ships and draws), "
                "and input variation; 95% t bands")


def read_csv(path) -> list[dict]:
    """Rows back from :func:`write_csv` (numbers as numbers)."""
    rows = []
    with Path(path).open(newline="") as f:
        for r in csv.DictReader(f):
            row = {}
            for k, v in r.items():
                if k in ("case", "controller", "observer"):
                    row[k] = v
                elif k in ("ships", "diverged"):
                    row[k] = int(v)
                else:
                    row[k] = float(v)
            rows.append(row)
    return rows


def _ci(r, name, fmt):
    m, lo, hi = r[name], r[f"{name}_lo"], r[f"{name}_hi"]
    if not math.isfinite(m):
        return "n/a"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return fmt.format(m)
    return f"{fmt.format(m)} [{fmt.format(lo)}, {fmt.format(hi)}]"


def _num(v: float, fmt: str) -> str:
    """``fmt`` of v, or "0" for an exact zero (the first level's paired change, a noise-free input)."""
    return "0" if v == 0 else fmt.format(v)


def _ci0(r, name, fmt):
    return "0" if r[name] == 0 and r[f"{name}_lo"] == 0 and r[f"{name}_hi"] == 0 else _ci(r, name, fmt)


def _results_table(rows, readme: bool) -> str:
    """The study's rows as a markdown table; ``readme``: without the diverged column (the README states
    the count), an exact zero printed as 0, TV in e-notation."""
    ta = f"{rows[0]['t_after_s']:g}" if rows else "5"
    change = _ci0 if readme else _ci
    cols = ["case", "controller", "observer", "sigma_p (m)", "sigma_psi (deg)",
            *([] if readme else ["diverged"]), f"position RMSE, t >= {ta} s (m) [95% CI]",
            "paired change (m) [95% CI]" if readme else "paired change vs first level (m) [95% CI]",
            f"heading RMSE, t >= {ta} s (deg) [95% CI]", "paired change (deg) [95% CI]",
            "position error seen (m)", "TV of U (N)"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(["---"] * len(cols)) + "|"]
    for r in rows:
        cells = [r["case"], r["controller"], r["observer"], f"{r['sigma_p_m']:g}", f"{r['sigma_psi_deg']:g}",
                 *([] if readme else [f"{r['diverged']}/{r['ships']}"]),
                 _ci(r, "pos_rmse_after_m", "{:.4f}"), change(r, "d_pos_rmse_after_m", "{:+.4f}"),
                 _ci(r, "psi_rmse_after_deg", "{:.3f}"), change(r, "d_psi_rmse_after_deg", "{:+.3f}"),
                 _num(r["seen_pos_err_m"], "{:.4f}") if readme else f"{r['seen_pos_err_m']:.4f}",
                 f"{r['tv']:.2e}" if readme else f"{r['tv']:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_table(rows) -> str:
    """The study's rows as a markdown table."""
    return _results_table(rows, readme=False)


def readme_table(rows) -> str:
    """The README's results table: :func:`markdown_table` without the diverged column (the README
    states the count), an exact zero printed as 0."""
    return _results_table(rows, readme=True)


def paired_table(rows, sigma_p=(0.05, 0.1)) -> str:
    """A short table of the paired changes at the levels ``sigma_p`` (the README's supplement)."""
    cols = ["case", "sigma_p (m)", "paired change of position RMSE (m)", "paired change of heading RMSE (deg)",
            "position error seen (m)", "TV of U (N)"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(["---"] * len(cols)) + "|"]
    for r in rows:
        if not any(math.isclose(r["sigma_p_m"], s) for s in sigma_p):
            continue
        lines.append("| " + " | ".join([r["case"], f"{r['sigma_p_m']:g}", _ci(r, "d_pos_rmse_after_m", "{:+.4f}"),
                                        _ci(r, "d_psi_rmse_after_deg", "{:+.3f}"), f"{r['seen_pos_err_m']:.4f}",
                                        f"{r['tv']:.2e}"]) + " |")
    return "\n".join(lines) + "\n"


def replace_block(text: str, key: str, body: str) -> str:
    """``text`` with the lines between ``<!-- begin: key -->`` and ``<!-- end: key -->`` replaced by
    ``body``; a ConfigError naming the key when the markers are missing."""
    begin, end = f"<!-- begin: {key} -->", f"<!-- end: {key} -->"
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < i:
        raise ConfigError(f"README: the markers {begin!r} ... {end!r} are missing")
    return text[:i + len(begin)] + "\n" + body + text[j:]


def plot(rows, path, metrics=None, title=None) -> Path:
    """Metric against sigma_p, one row per case, one column per (key, label) in ``metrics``; 95% t bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({r["case"] for r in rows})
    ta = f"{rows[0]['t_after_s']:g}" if rows else "5"
    log_scale = metrics is None
    metrics = metrics or [("pos_rmse_after_m", f"position RMSE, t >= {ta} s (m)"),
                          ("psi_rmse_after_deg", f"heading RMSE, t >= {ta} s (deg)")]
    fig, axes = plt.subplots(len(cases), len(metrics), figsize=(4.8 * len(metrics), 3.6 * len(cases)),
                             squeeze=False)
    styles = {("tdc", "raw"): ("C0", "--", "o", 2.6), ("tdc", "ekf"): ("C0", "-", "o", 2.6),
              ("tdc", "ekf-mismatch"): ("C0", ":", "o", 2.6),
              ("actdc", "raw"): ("C3", "--", "s", 1.2), ("actdc", "ekf"): ("C3", "-", "s", 1.2),
              ("actdc", "ekf-mismatch"): ("C3", ":", "s", 1.2)}
    for i, case in enumerate(cases):
        for j, (m, label) in enumerate(metrics):
            ax = axes[i, j]
            for (ctrl, obs), (col, ls, mk, lw) in styles.items():
                sel = [r for r in rows if r["case"] == case and r["controller"] == ctrl and r["observer"] == obs]
                if not sel:
                    continue
                x = np.array([r["sigma_p_m"] for r in sel])
                y = np.array([r[m] for r in sel])
                lo = np.array([r.get(f"{m}_lo", np.nan) for r in sel])
                hi = np.array([r.get(f"{m}_hi", np.nan) for r in sel])
                name = {"tdc": "TDC", "actdc": "AC-TDC"}.get(ctrl, ctrl) + {
                    "ekf": " + EKF", "ekf-mismatch": " + EKF, ship 1.25 M"}.get(obs, ", raw")
                ax.plot(x, y, color=col, ls=ls, marker=mk, ms=4, lw=lw, label=name)
                ax.fill_between(x, lo, hi, color=col, alpha=0.15, lw=0)
            vals = np.array([r[m] for r in rows if r["case"] == case], dtype=float)
            if (log_scale or m == "tv") and np.any(np.isfinite(vals) & (vals > 0)):
                ax.set_yscale("log")
            if m.startswith("d_"):
                ax.axhline(0.0, color="k", lw=0.8)
            ax.set_xlabel("sigma_p (m)   [sigma_psi = sigma_p / 0.05 x 1 deg]")
            ax.set_ylabel(label)
            ax.set_title(f"{case}: {label}")
            ax.grid(True, which="both", alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=8)
    fig.suptitle(title or "Tracking RMSE against measurement noise (mean over ships, 95% t band)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
