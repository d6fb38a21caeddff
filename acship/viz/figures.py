"""Figures of saved runs, one code for ``acship plot``, ``acship compare`` and ``acship reproduce``.

Every function takes labelled runs (:class:`Series`: a label, a :class:`~acship.io.saved.RunData`
and a colour) and returns a :class:`matplotlib.figure.Figure` (None when the runs lack the
arrays it needs); :func:`save` writes it.  Conventions, checked by the tests:

- every axis names its quantity and unit;
- every line family and every shaded span has an entry in the figure's legend (below the axes);
- bands are 5-95% of the ships at each time (the x-y plot: of the cross-track offset);
  lines are the mean over ships or named ships, as the legend says;
- time axes shade the disturbance windows of the first run (stochastic D8, deterministic eq. 53);
- labels do not overlap (constrained layout, short axis labels; :func:`label_overlaps` checks).

The figures use matplotlib's object API (no pyplot state), so they are safe in any process.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..io.atomic import atomic_write_bytes
from ..io.saved import RunData

BAND = (5.0, 95.0)
DPI = 100
PALETTE = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
SHIP_PALETTE = ("0.15", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")
STATE_UNITS = ("m", "m", "rad")
STATE_NAMES = ("x", "y", r"\psi")
U_NAMES = (r"$F_x$ (N)", r"$F_y$ (N)", r"$\tau_\psi$ (N m)")
GAMMA_NAMES = (r"$\Gamma_u$", r"$\Gamma_v$", r"$\Gamma_r$")
DESIRED = dict(color="black", ls="--", lw=1.0)


@dataclass
class Series:
    """One run as a figure shows it."""

    label: str
    run: RunData
    color: str = "tab:blue"


def series_of(runs: dict, colors: dict | None = None) -> list[Series]:
    """[Series] from {label: RunData}, colours from ``colors`` or the palette in order."""
    return [Series(lab, r, (colors or {}).get(lab, PALETTE[i % len(PALETTE)])) for i, (lab, r) in
            enumerate(runs.items())]


# --------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------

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


def band(x: np.ndarray):
    """(mean, lo, hi) over ships (axis 1), NaN-aware (diverged ships are NaN)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(x, 1), nan_percentile(x, BAND[0]), nan_percentile(x, BAND[1])


def representative_ship(runs) -> int:
    """The median ship by position RMSE after t_after, averaged over the runs (the lower median for
    an even count; diverged ships are left out).  ``runs``: {label: RunData} or [RunData]."""
    runs = list(runs.values()) if isinstance(runs, dict) else list(runs)
    if len({len(r.per_ship["rmse_x_after"]) for r in runs}) != 1:
        runs = runs[:1]  # ships of different batches are not the same samples
    score = np.mean([np.hypot(r.per_ship["rmse_x_after"], r.per_ship["rmse_y_after"]) for r in runs], 0)
    ok = np.flatnonzero(np.isfinite(score))
    if ok.size == 0:
        return 0
    order = ok[np.argsort(score[ok], kind="stable")]
    return int(order[(ok.size - 1) // 2])


def shade_windows(ax, cfg, legend: bool = False) -> list:
    """Shade the stochastic (D8) and deterministic (D7, eq. 53) windows of a run's config;
    with ``legend`` the patches for the figure's legend."""
    d = cfg.disturbance
    for t0, t1 in d.stochastic_windows:
        ax.axvspan(t0, min(t1, cfg.sim.duration), color="tab:orange", alpha=0.10, lw=0)
    for t0, t1 in d.deterministic_windows:
        ax.axvspan(t0, min(t1, cfg.sim.duration), color="tab:purple", alpha=0.15, lw=0)
    handles = []
    if legend:
        if any(t0 < cfg.sim.duration for t0, _ in d.stochastic_windows):
            handles.append(Patch(color="tab:orange", alpha=0.25, label="shaded: stochastic disturbance on (D8)"))
        if any(t0 < cfg.sim.duration for t0, _ in d.deterministic_windows):
            handles.append(Patch(color="tab:purple", alpha=0.3, label="shaded: deterministic disturbance on (eq. 53)"))
    return handles


def band_handle(color: str, line=None):
    """A legend handle for a mean line over its band."""
    patch = Patch(color=color, alpha=0.25)
    return (patch, line) if line is not None else patch


def new_figure(w: float, h: float) -> Figure:
    """A figure of ``w`` x ``h`` inches on the Agg canvas (files only, never a window)."""
    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)  # files only, never a window: the Agg canvas, whatever pyplot's backend
    return fig


def finish(fig, axes, cfg, handles, labels, title: str = "", time_axes: bool = True, ncol: int = 2) -> None:
    """Shade the windows (time axes), put one legend below the axes, grid, title."""
    if time_axes and cfg is not None:
        shading = shade_windows(axes[0], cfg, legend=True)
        for ax in axes[1:]:
            shade_windows(ax, cfg)
        handles, labels = list(handles) + shading, list(labels) + [h.get_label() for h in shading]
        for ax in axes:
            ax.set_xlim(0, cfg.sim.duration)
    for ax in axes:
        ax.grid(alpha=0.3)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)


def save(fig: Figure, fig_dir: str | Path, name: str, formats=("png",)) -> Path:
    """Write ``fig`` as ``fig_dir/name.<ext>`` for each format (atomically); the first path."""
    fig_dir = Path(fig_dir)
    paths = []
    for i, ext in enumerate(formats):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=DPI)
        if i == 0 and len(formats) > 1:
            # the constrained layout is solved by the first save; the other formats keep it
            # instead of solving it again (a fifth of `acship reproduce`'s figure time)
            fig.set_layout_engine("none")
        atomic_write_bytes(fig_dir / f"{name}.{ext}", buf.getvalue())
        paths.append(fig_dir / f"{name}.{ext}")
    return paths[0]


def label_overlaps(fig: Figure) -> list[tuple[str, str]]:
    """Pairs of texts of ``fig`` whose drawn boxes overlap: axis labels, titles, the suptitle and
    legends against each other, and against every axes' tick labels (the test of 'no overlapping labels')."""
    if not hasattr(fig.canvas, "get_renderer"):
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    named = []
    for i, ax in enumerate(fig.axes):
        for what, t in (("xlabel", ax.xaxis.label), ("ylabel", ax.yaxis.label), ("title", ax.title)):
            if t.get_visible() and t.get_text():
                named.append((f"axes {i} {what} {t.get_text()!r}", t.get_window_extent(r)))
        if ax.get_legend() is not None:
            named.append((f"axes {i} legend", ax.get_legend().get_window_extent(r)))
    if fig._suptitle is not None and fig._suptitle.get_text():
        named.append(("suptitle", fig._suptitle.get_window_extent(r)))
    for j, leg in enumerate(fig.legends):
        named.append((f"figure legend {j}", leg.get_window_extent(r)))
    ticks = []
    for i, ax in enumerate(fig.axes):
        (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        for t in ax.get_xticklabels() + ax.get_yticklabels():
            x, y = t.get_position()
            inside = x0 <= x <= x1 if t in ax.get_xticklabels() else y0 <= y <= y1  # drawn ticks only
            if t.get_visible() and t.get_text() and inside:
                ticks.append((f"axes {i} tick {t.get_text()!r}", t.get_window_extent(r)))
    out = []
    for a in range(len(named)):
        for b in range(a + 1, len(named)):
            if named[a][1].overlaps(named[b][1]):
                out.append((named[a][0], named[b][0]))
        for name, box in ticks:
            if named[a][1].overlaps(box):
                out.append((named[a][0], name))
    return out


def _ship_color(i: int) -> str:
    return SHIP_PALETTE[i % len(SHIP_PALETTE)]


def _lines(series: list[Series], ships: list[int]):
    """(series, ship, colour, label) to draw: one run with several ships colours by ship; several
    runs colour by run (first ship)."""
    if len(series) == 1:
        s = series[0]
        return [(s, b, _ship_color(i) if len(ships) > 1 else s.color, f"{s.label}, ship {b}")
                for i, b in enumerate(ships)]
    return [(s, ships[0], s.color, f"{s.label}, ship {ships[0]}") for s in series]


# --------------------------------------------------------------------------
# Figures of any run
# --------------------------------------------------------------------------

def states(series: list[Series], ships=(), title: str = "") -> Figure:
    """x, y, psi and their errors e = eta_d - eta (yaw wrapped, D15) over time: mean and 5-95% band
    over ships per run, the desired path dashed, and (one run) the named ships' lines."""
    cfg = series[0].run.cfg
    fig = new_figure(11, 8)
    axes = fig.subplots(3, 2, sharex=True)
    handles, labels = [], []
    for s in series:
        r, B = s.run, s.run.cfg.batch
        t, e = r.t_state, r.tracking_error()
        for i in range(3):
            for col, x in ((0, r.arrays["eta"][..., i]), (1, e[..., i])):
                m, lo, hi = band(x)
                if B > 1:
                    axes[i, col].fill_between(t, lo, hi, color=s.color, alpha=0.2, lw=0)
                (ln,) = axes[i, col].plot(t, m, color=s.color, lw=1.0)
        handles.append(band_handle(s.color, ln) if B > 1 else ln)
        labels.append(f"{s.label}: mean over {B} ships, band 5-95% of ships" if B > 1 else f"{s.label}, ship 0")
    if len(series) == 1 and ships and series[0].run.cfg.batch > 1:
        r = series[0].run
        e = r.tracking_error()
        for j, b in enumerate(ships):
            for i in range(3):
                for col, x in ((0, r.arrays["eta"][:, b, i]), (1, e[:, b, i])):
                    (ln,) = axes[i, col].plot(r.t_state, x, color=_ship_color(j), lw=0.7, alpha=0.9)
            handles.append(ln)
            labels.append(f"ship {b}")
    path = series[0].run.eta_d_path
    for i in range(3):
        (d,) = axes[i, 0].plot(series[0].run.t_state, path[:, i], **DESIRED)
        axes[i, 0].set_ylabel(f"${STATE_NAMES[i]}$ ({STATE_UNITS[i]})")
        axes[i, 1].set_ylabel(f"$e_{{{STATE_NAMES[i]}}}$ ({STATE_UNITS[i]})")
        axes[i, 1].axhline(0, color="0.3", lw=0.5)
    handles.insert(0, d)
    labels.insert(0, r"desired $\eta_d$")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    finish(fig, list(axes.ravel()), cfg, handles, labels,
           title or r"position, heading and tracking errors ($e = \eta_d - \eta$, yaw wrapped)")
    return fig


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
    return np.stack([e_lo[:-1], e_lo[1:], e_hi[1:], e_hi[:-1]], 1)[ok]


def path_xy(series: list[Series], ships, title: str = "") -> Figure:
    """x-y path (x north, y east) against the desired one: a panel per run with its 5-95%
    cross-track band (up to three runs), and an overlay panel when there are several runs."""
    panels = [[s] for s in series] if len(series) <= 3 else []
    if len(series) > 1:
        panels.append(list(series))
    fig = new_figure(4.2 * len(panels) + 0.6, 5.2)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    pd = series[0].run.eta_d_path[:, :2]
    seen: dict[str, object] = {}
    for ax, group in zip(axes, panels):
        (d,) = ax.plot(pd[:, 1], pd[:, 0], **DESIRED)
        seen.setdefault(r"desired $\eta_d$", d)
        for s in group:
            p = s.run.arrays["eta"][..., :2]
            if len(group) == 1 and s.run.cfg.batch > 2:
                lo, hi = cross_track_band(s.run.eta_d_path[:, :2], p)
                quads = _band_polys(lo[..., ::-1], hi[..., ::-1])  # plotted as (y, x): east, north
                ax.add_collection(PolyCollection(quads, facecolors=s.color, edgecolors=s.color, alpha=0.25,
                                                 linewidths=0.0))
                seen.setdefault(f"{s.label}: 5-95% cross-track band of {s.run.cfg.batch} ships",
                                band_handle(s.color))
        for s, b, color, label in _lines(group, list(ships)):
            p = s.run.arrays["eta"][..., :2]
            (ln,) = ax.plot(p[:, b, 1], p[:, b, 0], color=color, lw=1.0)
            seen.setdefault(label, ln)
        ax.set_xlabel("y, east (m)")
        ax.set_ylabel("x, north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.grid(alpha=0.3)
        ax.set_title(" vs ".join(s.label for s in group) if len(group) > 1 else group[0].label, fontsize=9)
    finish(fig, list(axes), None, list(seen.values()), list(seen), title or "x-y path", time_axes=False)
    return fig


def inputs(series: list[Series], ships, title: str = "") -> Figure:
    """U = [F_x, F_y, tau_psi] (inertial frame, D4) of named ships, and where a run's u_TDC differs
    from U, its actor term U - u_TDC (eq. 23), dashed."""
    cfg = series[0].run.cfg
    fig = new_figure(9, 7.5)
    axes = fig.subplots(3, 1, sharex=True)
    seen: dict[str, object] = {}
    for s, b, color, label in _lines(series, list(ships)):
        r = s.run
        actor = r.has("u_tdc") and r.arrays["u_tdc"] is not r.arrays["U"] and \
            not np.array_equal(r.arrays["u_tdc"], r.arrays["U"], equal_nan=True)
        for i, ax in enumerate(axes):
            (ln,) = ax.plot(r.t_step, r.arrays["U"][:, b, i], color=color, lw=0.7, alpha=0.9)
            seen.setdefault(f"U, {label}", ln)
            if actor:
                (la,) = ax.plot(r.t_step, r.arrays["U"][:, b, i] - r.arrays["u_tdc"][:, b, i], color=color,
                                lw=0.9, ls="--")
                seen.setdefault(rf"actor term U - $u_{{TDC}}$ (eq. 23), {label}", la)
    for i, ax in enumerate(axes):
        ax.set_ylabel(U_NAMES[i])
    axes[-1].set_xlabel("t (s)")
    finish(fig, list(axes), cfg, list(seen.values()), list(seen), title or "control inputs (inertial frame, D4)")
    return fig


def disturbance(series: list[Series], ships, title: str = "") -> Figure:
    """Gamma over time (paper Figs. 5, 11): the stochastic part Gamma_tilde (the same in runs of
    one seed, common random numbers) and, where it is on, each run's deterministic part
    Gamma_bar = Gamma - Gamma_tilde (eq. 53; it depends on the ship's own nu)."""
    cfg = series[0].run.cfg
    units = gamma_units(cfg.disturbance.frame)
    fig = new_figure(9, 7)
    axes = fig.subplots(3, 1, sharex=True)
    seen: dict[str, object] = {}
    lines = _lines(series, list(ships))
    for j, (s, b, color, label) in enumerate(lines):
        r = s.run
        gt = r.arrays["gamma_tilde"][:, b]
        gbar = r.arrays["gamma"][:, b] - gt
        for i, ax in enumerate(axes):
            if j == 0 or len(series) == 1:
                # grey: one noise for every run of the seed; one run's several ships: each its colour
                (ln,) = ax.plot(r.t_step, gt[:, i], color=color if len(series) == 1 and len(lines) > 1 else "0.55",
                                lw=0.5)
                seen.setdefault(r"$\tilde\Gamma$ stochastic part, " + (label if len(series) == 1 else
                                f"ship {b} (every run of seed {r.cfg.seed})"), ln)
            if np.nanmax(np.abs(gbar[:, i]), initial=0.0) > 0:
                (lb,) = ax.plot(r.t_step, gbar[:, i], color=color, lw=1.0, zorder=3)
                seen.setdefault(rf"$\bar\Gamma$ deterministic part (eq. 53), {label}", lb)
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"{GAMMA_NAMES[i]} ({units[i]})")
    axes[-1].set_xlabel("t (s)")
    finish(fig, list(axes), cfg, list(seen.values()), list(seen),
           title or f"disturbance (frame {cfg.disturbance.frame}, D5)")
    return fig


def line_legend(color: str, label: str, **kw) -> Line2D:
    """A legend handle: a line of ``color`` labelled ``label``."""
    return Line2D([], [], color=color, label=label, **kw)
