"""Figures of ``acship reproduce``: the counterparts of the paper's Figs. 5-16 (issue 4).

Every function takes the two saved runs of one case (``{"tdc": RunData,
"actdc": RunData}``, see :mod:`acship.report`) and writes PNG and PDF.
Time axes carry the disturbance windows as shaded spans (D8, D9).  Bands are
the 5-95% range over ships at each time; lines are the mean over ships or
the representative ship, as each legend says.  Figures that need the
actor-critic's arrays (W_a2_t, W_c2_t, J, n_critic_steps, n_actor_steps)
are skipped, with a note, when a run lacks them.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from .report import LABEL, RunData, tracking_error  # noqa: E402

COLOR = {"tdc": "tab:red", "actdc": "tab:blue", "desired": "black"}
BAND = (5.0, 95.0)
DPI = 100
FORMATS = ("png", "pdf")
STATE_UNITS = ("m", "m", "rad")
STATE_NAMES = ("x", "y", r"\psi")
U_NAMES = (r"$F_x$ (N)", r"$F_y$ (N)", r"$\tau_\psi$ (N m)")
LEGEND_RECT = (0, 0.07, 1, 1)  # room for the figure legend below the axes
GAMMA_NAMES = (r"$\Gamma_u$", r"$\Gamma_v$", r"$\Gamma_r$")


def gamma_units(frame: str) -> tuple:
    """Units of Gamma by how it enters the plant (D5)."""
    if frame == "paper-eq1":  # tau_env = M R^T Gamma: an inertial acceleration
        return ("m/s$^2$", "m/s$^2$", "rad/s$^2$")
    return ("N", "N", "N m")


def nan_percentile(x: np.ndarray, q: float) -> np.ndarray:
    """np.nanpercentile(x, q, axis=1) (linear interpolation) without its per-row Python loop:
    NaNs sort last, so row k's finite values are its first n_k sorted entries."""
    x = np.asarray(x, dtype=np.float64)
    s = np.sort(x, axis=1)
    n = np.isfinite(x).sum(1)
    pos = q / 100.0 * np.maximum(n - 1, 0)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, np.maximum(n - 1, 0))
    rows = np.arange(x.shape[0])
    frac = (pos - lo).reshape((-1,) + (1,) * (x.ndim - 2))
    a, b = s[rows, lo], s[rows, hi]
    out = a + (b - a) * frac
    out[n == 0] = np.nan
    return out


def _band(x: np.ndarray):
    """(mean, lo, hi) over ships (axis 1), NaN-aware (diverged ships are NaN)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(x, 1), nan_percentile(x, BAND[0]), nan_percentile(x, BAND[1])


def shade_windows(ax, cfg, legend: bool = False) -> list:
    """Shade the stochastic (D8) and deterministic (D7) windows of a run's config."""
    d = cfg.disturbance
    for t0, t1 in d.stochastic_windows:
        ax.axvspan(t0, min(t1, cfg.sim.duration), color="tab:orange", alpha=0.10, lw=0)
    for t0, t1 in d.deterministic_windows:
        ax.axvspan(t0, min(t1, cfg.sim.duration), color="tab:purple", alpha=0.15, lw=0)
    handles = []
    if legend:
        if d.stochastic_windows:
            handles.append(Patch(color="tab:orange", alpha=0.25, label="stochastic part on (D8)"))
        if d.deterministic_windows:
            handles.append(Patch(color="tab:purple", alpha=0.3, label="deterministic part on (eq. 53)"))
    return handles


def _save(fig, fig_dir: Path, name: str) -> Path:
    fig_dir.mkdir(parents=True, exist_ok=True)
    for ext in FORMATS:
        fig.savefig(fig_dir / f"{name}.{ext}", dpi=DPI)
    plt.close(fig)
    return fig_dir / f"{name}.png"


def _finish(fig, axes, cfg, extra_handles=(), title=""):
    handles, labels = axes[0].get_legend_handles_labels()
    hs = shade_windows(axes[0], cfg, legend=True)
    for ax in axes[1:]:
        shade_windows(ax, cfg)
    fig.legend(list(handles) + list(extra_handles) + hs, list(labels) + [h.get_label() for h in
               list(extra_handles) + hs], loc="lower center", ncol=3, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    for ax in axes:
        ax.set_xlim(0, cfg.sim.duration)
        ax.grid(alpha=0.3)
    fig.tight_layout(rect=LEGEND_RECT)


# --------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------

def plot_disturbance(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 5, 11: Gamma over time for one ship; Gamma_tilde (stochastic part) is the same
    for both controllers (common random numbers), Gamma_bar (eq. 53) depends on each ship's nu."""
    cfg = runs["tdc"].cfg
    units = gamma_units(cfg.disturbance.frame)
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for i, ax in enumerate(axes):
        t = runs["tdc"].t_step
        ax.plot(t, runs["tdc"].arrays["gamma_tilde"][:, ship, i], color="0.55", lw=0.5,
                label=r"$\tilde\Gamma$ stochastic part (both controllers)")
        for ctrl in ("tdc", "actdc"):
            r = runs[ctrl]
            gbar = r.arrays["gamma"][:, ship, i] - r.arrays["gamma_tilde"][:, ship, i]
            if np.nanmax(np.abs(gbar)) > 0:
                ax.plot(r.t_step, gbar, color=COLOR[ctrl], lw=1.0,
                        label=rf"$\bar\Gamma$ deterministic part, {LABEL[ctrl]}")
        ax.set_ylabel(f"{GAMMA_NAMES[i]} ({units[i]})")
    axes[-1].set_xlabel("t (s)")
    _finish(fig, list(axes), cfg, title=f"{case}: disturbance on ship {ship} "
            f"(frame {cfg.disturbance.frame}, D5)")
    return _save(fig, fig_dir, "disturbance")


def _normals(pd: np.ndarray) -> np.ndarray:
    """Unit normals of the desired path, orientation kept continuous; where the tangent
    vanishes (case 2's turning points) the previous normal is held."""
    tan = np.gradient(pd, axis=0)
    n = np.stack([-tan[:, 1], tan[:, 0]], -1)
    norm = np.linalg.norm(n, axis=-1)
    scale = np.nanmax(norm) if np.isfinite(norm).any() else 1.0
    out = np.zeros_like(n)
    prev = np.array([1.0, 0.0])
    for k in range(len(n)):  # time loop in plotting set-up only
        if norm[k] > 1e-9 * max(scale, 1e-300):
            v = n[k] / norm[k]
            if v @ prev < 0:
                v = -v
            prev = v
        out[k] = prev
    return out


def cross_track_band(pd: np.ndarray, p: np.ndarray):
    """Edges of the 5-95% band over ships of the cross-track offset (p - pd) . n."""
    n = _normals(pd)
    off = np.einsum("tbi,ti->tb", p - pd[:, None, :], n)
    lo, hi = nan_percentile(off, BAND[0]), nan_percentile(off, BAND[1])
    return pd + lo[:, None] * n, pd + hi[:, None] * n


def _band_polys(e_lo, e_hi):
    ok = np.isfinite(e_lo).all(-1) & np.isfinite(e_hi).all(-1)
    ok = ok[:-1] & ok[1:]
    quads = np.stack([e_lo[:-1], e_lo[1:], e_hi[1:], e_hi[:-1]], 1)[ok]
    return quads


def plot_path_xy(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 6a, 12a: x-y path, desired against both controllers."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.6))
    pd = runs["tdc"].arrays["eta_d"][:, 0, :2]
    for ax, ctrls in zip(axes, (("tdc",), ("actdc",), ("tdc", "actdc"))):
        ax.plot(pd[:, 1], pd[:, 0], "--", color=COLOR["desired"], lw=1.0, label="desired")
        for ctrl in ctrls:
            p = runs[ctrl].arrays["eta"][..., :2]
            if len(ctrls) == 1:
                lo, hi = cross_track_band(pd, p)
                quads = _band_polys(lo[..., ::-1], hi[..., ::-1])  # plotted as (y, x): east, north
                pc = PolyCollection(quads, facecolors=COLOR[ctrl], edgecolors=COLOR[ctrl], alpha=0.25,
                                    linewidths=0.0)
                ax.add_collection(pc)
            ax.plot(p[:, ship, 1], p[:, ship, 0], color=COLOR[ctrl], lw=1.0, label=f"{LABEL[ctrl]}, ship {ship}")
        ax.set_xlabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.grid(alpha=0.3)
        ax.set_title(" vs ".join(LABEL[c] for c in ctrls) if len(ctrls) > 1 else
                     f"{LABEL[ctrls[0]]}: ship {ship} and 5-95% cross-track band", fontsize=9)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    axes[0].set_ylabel("x (m)")
    fig.suptitle(f"{case}: x-y path (x north, y east)", fontsize=10)
    fig.tight_layout()
    return _save(fig, fig_dir, "path_xy")


def plot_states(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 6b-d, 12b-d: x, y, psi and their errors over time, mean and 5-95% band over ships."""
    cfg = runs["tdc"].cfg
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True)
    eta_d = runs["tdc"].arrays["eta_d"][:, 0, :]
    for ctrl in ("tdc", "actdc"):
        r = runs[ctrl]
        t = r.t_state
        e = tracking_error(r)
        for i in range(3):
            for col, x in ((0, r.arrays["eta"][..., i]), (1, e[..., i])):
                m, lo, hi = _band(x)
                ax = axes[i, col]
                ax.fill_between(t, lo, hi, color=COLOR[ctrl], alpha=0.2, lw=0)
                ax.plot(t, m, color=COLOR[ctrl], lw=1.0, label=f"{LABEL[ctrl]} mean over ships (band 5-95%)")
    for i in range(3):
        axes[i, 0].plot(runs["tdc"].t_state, eta_d[:, i], "--", color=COLOR["desired"], lw=0.9, label="desired")
        axes[i, 0].set_ylabel(f"${STATE_NAMES[i]}$ ({STATE_UNITS[i]})")
        axes[i, 1].set_ylabel(f"$e_{{{STATE_NAMES[i]}}}$ ({STATE_UNITS[i]})")
        axes[i, 1].axhline(0, color="0.3", lw=0.5)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    _finish(fig, list(axes.ravel()), cfg, title=f"{case}: position, heading and tracking errors "
            r"(e = $\eta_d - \eta$, yaw wrapped)")
    return _save(fig, fig_dir, "states")


def plot_inputs(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 7, 13: U = [Fx, Fy, tau_psi] (inertial frame, D4) for one ship, and the
    actor's share U - u_TDC of AC-TDC (eq. 23)."""
    cfg = runs["tdc"].cfg
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        for ctrl in ("tdc", "actdc"):
            r = runs[ctrl]
            ax.plot(r.t_step, r.arrays["U"][:, ship, i], color=COLOR[ctrl], lw=0.6, alpha=0.85,
                    label=f"U, {LABEL[ctrl]}, ship {ship}")
        ra = runs["actdc"]
        if ra.has("u_tdc"):
            ax.plot(ra.t_step, ra.arrays["U"][:, ship, i] - ra.arrays["u_tdc"][:, ship, i], color="tab:green",
                    lw=0.9, label=r"AC-TDC's actor term U - $u_{TDC}$ (eq. 23)")
        ax.set_ylabel(U_NAMES[i])
    axes[-1].set_xlabel("t (s)")
    _finish(fig, list(axes), cfg, title=f"{case}: control inputs")
    return _save(fig, fig_dir, "inputs")


def _weights_time(r: RunData, n: int) -> np.ndarray:
    if n == len(r.t_step):
        return r.t_step
    if n == len(r.t_state):
        return r.t_state
    return np.linspace(0.0, r.cfg.sim.duration, n)


def plot_weights(case: str, runs: dict, ship: int, fig_dir: Path, zoom: float = 10.0) -> Path | None:
    """Figs. 8-10, 14-16: actor (W_a2) and critic (W_c2) output weights of the first recorded
    ship over time: the whole run, and their change over the last ``zoom`` seconds."""
    r = runs["actdc"]
    if not r.has("W_a2_t", "W_c2_t"):
        return None
    rec = [s for s in r.cfg.record.ships if s < r.cfg.batch]
    s_idx, s_name = 0, (rec[0] if rec else 0)
    cfg = r.cfg
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for row, (key, name) in enumerate((("W_a2_t", r"actor $W_{a2}$"), ("W_c2_t", r"critic $W_{c2}$"))):
        w = np.asarray(r.arrays[key])[:, s_idx].reshape(r.arrays[key].shape[0], -1)
        t = _weights_time(r, w.shape[0])
        for col in (0, 1):
            ax = axes[row, col]
            if col == 1:
                # zoom: the change since the window's start, so the small late motion shows (Figs. 9, 10)
                t0 = max(0.0, cfg.sim.duration - zoom)
                sel = t >= t0
                k0 = int(np.argmax(sel)) if sel.any() else 0
                ax.plot(t[sel], w[sel] - w[k0], lw=0.7)
                ax.set_xlim(t0, cfg.sim.duration)
                ax.set_title(f"{name}: zoom, change since t = {t0:g} s", fontsize=9)
                ax.set_ylabel(f"w(t) - w({t0:g} s) (-)")
            else:
                ax.plot(t, w, lw=0.7)
                ax.set_xlim(0, cfg.sim.duration)
                ax.set_title(f"{name}: {w.shape[1]} output weights, ship {s_name}", fontsize=9)
                ax.set_ylabel("weight (-)")
            ax.grid(alpha=0.3)
            shade_windows(ax, cfg)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(f"{case}: AC-TDC output weights over time (D20, D21)", fontsize=10)
    fig.tight_layout()
    return _save(fig, fig_dir, "weights")


def plot_learner(case: str, runs: dict, ship: int, fig_dir: Path) -> Path | None:
    """Fig. 8, 14 (learner signals): the critic's J, and the inner-loop steps used per
    control step (D26), mean and 5-95% band over ships."""
    r = runs["actdc"]
    if not r.has("J", "n_critic_steps", "n_actor_steps"):
        return None
    cfg = r.cfg
    ln = cfg.controller.learner
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t = r.t_step
    for ax, key, label, cap in ((axes[0], "J", r"critic output $J$ (-)", None),
                                (axes[1], "n_critic_steps", "critic steps per control step", ln.n_c),
                                (axes[2], "n_actor_steps", "actor steps per control step", ln.n_a)):
        x = np.asarray(r.arrays[key], dtype=np.float64)
        m, lo, hi = _band(x)
        ax.fill_between(t, lo, hi, color=COLOR["actdc"], alpha=0.2, lw=0)
        ax.plot(t, m, color=COLOR["actdc"], lw=0.8, label="mean over ships (band 5-95%)")
        ax.plot(t, x[:, ship], color="0.2", lw=0.5, alpha=0.7, label=f"ship {ship}")
        if cap is not None:
            ax.axhline(cap, color="0.4", ls=":", lw=0.8)
        ax.set_ylabel(label)
    axes[-1].set_xlabel("t (s)")
    _finish(fig, list(axes), cfg, title=f"{case}: AC-TDC learner (caps n_c = {ln.n_c}, n_a = {ln.n_a} dotted)")
    return _save(fig, fig_dir, "learner")


FIGURES = (
    ("disturbance", "Disturbance over time (paper Figs. 5, 11)", plot_disturbance),
    ("path_xy", "x-y path, desired against TDC and AC-TDC (Figs. 6, 12)", plot_path_xy),
    ("states", "x, y, psi and their errors over time (Figs. 6, 12)", plot_states),
    ("inputs", "Control inputs U (Figs. 7, 13)", plot_inputs),
    ("weights", "Actor and critic output weights, with zoom (Figs. 8-10, 14-16)", plot_weights),
    ("learner", "Critic output J and inner-loop steps used (Figs. 8, 14)", plot_learner),
)


def make_figures(case: str, runs: dict, ship: int, fig_dir: Path) -> tuple[list, list]:
    """All figures of one case: ([(name, caption, png path)], [notes on skipped figures])."""
    made, notes = [], []
    for name, caption, fn in FIGURES:
        path = fn(case, runs, ship, Path(fig_dir))
        if path is None:
            notes.append(f"figure '{name}' ({caption}) skipped: the AC-TDC run has no actor-critic arrays "
                         "(W_a2_t, W_c2_t, J, n_critic_steps, n_actor_steps).")
        else:
            made.append((name, caption, path))
    return made, notes
