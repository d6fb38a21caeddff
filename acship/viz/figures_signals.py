"""Figures of a run's own signals (the AC-TDC learner and weights, the EKF) and of paired
differences; the conventions of :mod:`acship.viz.figures`."""

from __future__ import annotations

import math

import numpy as np

from .figures import (
    STATE_NAMES,
    STATE_UNITS,
    Series,
    band,
    band_handle,
    finish,
    line_legend,
    new_figure,
    shade_windows,
)

AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green")
AXES_TEXT = ("x", "y", r"\psi")


def _weight_keys(run) -> tuple[str, str] | None:
    """The recorded actor and critic output weights over time (``W_a2_t``, ``W_c2_t`` for D20's
    one hidden layer; the last layer whatever the depth)."""
    a = sorted(k for k in run.arrays if k.startswith("W_a") and k.endswith("_t"))
    c = sorted(k for k in run.arrays if k.startswith("W_c") and k.endswith("_t"))
    return (a[-1], c[-1]) if a and c else None


def _weights_time(r, n: int) -> np.ndarray:
    if n == len(r.t_step):
        return r.t_step
    if n == len(r.t_state):
        return r.t_state
    return np.linspace(0.0, r.cfg.sim.duration, n)


def weights(s: Series, ship: int, zoom: float = 10.0, title: str = ""):
    """Figs. 8-10, 14-16: the actor's and the critic's output weights of one recorded ship over the
    run and, right, their change over the last ``zoom`` s.  Actor weights are coloured by the
    output they feed (a_x, a_y, a_psi: one legend entry per family); None without the arrays."""
    r = s.run
    keys = _weight_keys(r)
    if keys is None:
        return None
    rec = [int(b) for b in np.asarray(r.arrays.get("weights_ships", r.cfg.record.ships))]
    rec = [b for b in rec if b < r.cfg.batch] or [0]
    ship = ship if ship in rec else rec[0]
    j = rec.index(ship)
    cfg = r.cfg
    t0 = max(0.0, cfg.sim.duration - zoom)
    fig = new_figure(11, 7.5)
    axes = fig.subplots(2, 2)
    handles, labels = [], []
    for row, (key, net) in enumerate(zip(keys, ("actor", "critic"))):
        w = np.asarray(r.arrays[key], dtype=np.float64)[:, j]          # (S, n_in, n_out)
        t = _weights_time(r, w.shape[0])
        sel = t >= t0
        k0 = int(np.argmax(sel)) if sel.any() else 0
        n_in, n_out = w.shape[1], w.shape[2]
        for o in range(n_out):
            color = AXIS_COLORS[o % 3] if net == "actor" else "tab:purple"
            axes[row, 0].plot(t, w[:, :, o], color=color, lw=0.6)
            axes[row, 1].plot(t[sel], w[sel, :, o] - w[k0, :, o], color=color, lw=0.6)
            what = (f"actor {key[:-2]}: the {n_in} weights into output $a_{{{AXES_TEXT[o]}}}$" if net == "actor"
                    and n_out == 3 else f"{net} {key[:-2]}: {n_in * n_out} output weights")
            if o > 0 and not (net == "actor" and n_out == 3):
                continue  # one legend entry per colour family
            handles.append(line_legend(color, what))
            labels.append(what)
        axes[row, 0].set_title(f"{net} output weights {key[:-2]}, ship {ship}", fontsize=9)
        axes[row, 0].set_ylabel("w (-)")
        axes[row, 0].set_xlim(0, cfg.sim.duration)
        axes[row, 1].set_title(f"{net}: zoom, change since t = {t0:g} s", fontsize=9)
        axes[row, 1].set_ylabel(f"w(t) - w({t0:g} s) (-)")
        axes[row, 1].set_xlim(t0, cfg.sim.duration)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    finish(fig, [axes[0, 0], axes[1, 0]], cfg, handles, labels,
           title or f"{s.label}: output weights over time (D20, D21)", ncol=2)
    for ax in (axes[0, 1], axes[1, 1]):
        shade_windows(ax, cfg)
        ax.grid(alpha=0.3)
        ax.set_xlim(t0, cfg.sim.duration)
    return fig


def learner(s: Series, ship: int, title: str = ""):
    """Figs. 8, 14 (learner signals): the critic's J, the critic and actor errors e_c, e_a
    (D23), the inner-loop steps used per control step (D26, caps dotted) and the learning rates
    (D28): mean and 5-95% band over ships, and the named ship; None without the arrays."""
    r = s.run
    if not r.has("J", "n_critic_steps", "n_actor_steps"):
        return None
    cfg, ln = r.cfg, r.cfg.controller.learner
    critic, actor = "tab:blue", "tab:orange"
    rows = [("J (-)", "critic output J", (("J", critic),), None),
            ("error (-)", "critic error $e_c$ and actor error $e_a$ (D23)", (("e_c", critic), ("e_a", actor)), None),
            ("steps (-)", f"inner steps per control step (D26; caps n_c = {ln.n_c}, n_a = {ln.n_a} dash-dotted)",
             (("n_critic_steps", critic), ("n_actor_steps", actor)), (ln.n_c, ln.n_a)),
            ("rate (-)", r"learning rates $\rho_c$, $\rho_a$ (D28)", (("rho_c", critic), ("rho_a", actor)), None)]
    rows = [row for row in rows if all(r.has(k) for k, _ in row[2])]
    fig = new_figure(9, 2.0 * len(rows) + 1.4)
    axes = np.atleast_1d(fig.subplots(len(rows), 1, sharex=True))
    t, B = r.t_step, cfg.batch
    for ax, (ylabel, what, signals, caps) in zip(axes, rows):
        for key, color in signals:
            x = np.asarray(r.arrays[key], dtype=np.float64)
            m, lo, hi = band(x)
            if B > 1:
                ax.fill_between(t, lo, hi, color=color, alpha=0.2, lw=0)
                ax.plot(t, m, color=color, lw=0.8)
            ax.plot(t, x[:, ship], color=color, lw=0.5, ls=":" if B > 1 else "-", alpha=0.9)
        for cap in caps or ():
            ax.axhline(cap, color="0.4", ls="-.", lw=0.8)
        ax.set_ylabel(ylabel)
        ax.set_title(what, fontsize=9)
    # one legend entry per line family: the colour says critic or actor, the style mean or ship
    if B > 1:
        handles = [band_handle(critic, line_legend(critic, "")), band_handle(actor, line_legend(actor, "")),
                   line_legend("0.3", "", ls=":", lw=0.8)]
        labels = [f"critic signals: mean over {B} ships, band 5-95% of ships",
                  f"actor signals: mean over {B} ships, band 5-95% of ships", f"dotted: ship {ship}"]
    else:
        handles = [line_legend(critic, ""), line_legend(actor, "")]
        labels = [f"critic signals, ship {ship}", f"actor signals, ship {ship}"]
    axes[-1].set_xlabel("t (s)")
    finish(fig, list(axes), cfg, handles, labels, title or f"{s.label}: learner signals", ncol=2)
    return fig


def estimate(s: Series, ship: int, title: str = ""):
    """The measurements z and, for an estimator run, the estimate eta_hat with its 2-sigma band
    (sqrt of the posterior variance P_eta) against the truth eta (left), and the errors
    eta_hat - eta, z - eta (right; yaw wrapped, D15); None for a run without sensors."""
    r = s.run
    if not r.has("z"):
        return None
    cfg, t = r.cfg, r.t_state
    eta = np.asarray(r.arrays["eta"], dtype=np.float64)[:, ship]
    z = np.asarray(r.arrays["z"], dtype=np.float64)[:, ship]
    fresh = np.asarray(r.arrays.get("z_fresh", np.ones(z.shape[:2])), dtype=np.float64)[:, ship] > 0.5

    def wrap(a):
        return np.remainder(a + math.pi, 2 * math.pi) - math.pi

    z = z.copy()
    z[:, 2] = eta[:, 2] + wrap(z[:, 2] - eta[:, 2])  # the compass's wrapped psi on the truth's branch
    ekf = r.has("eta_hat", "P_eta")
    fig = new_figure(11, 8)
    axes = fig.subplots(3, 2, sharex=True)
    handles, labels = {}, {}
    for i in range(3):
        a, b = axes[i, 0], axes[i, 1]
        (tr,) = a.plot(t, eta[:, i], color="black", lw=0.9)
        handles["truth"] = tr
        (zm,) = a.plot(t[fresh], z[fresh, i], ".", color="0.5", ms=2)
        (ze,) = b.plot(t[fresh], z[fresh, i] - eta[fresh, i], ".", color="0.5", ms=2)
        handles["z"] = zm
        if ekf:
            hat = np.asarray(r.arrays["eta_hat"], dtype=np.float64)[:, ship, i]
            sd = np.sqrt(np.maximum(np.asarray(r.arrays["P_eta"], dtype=np.float64)[:, ship, i], 0.0))
            err = hat - eta[:, i]
            if i == 2:
                err = wrap(err)
            a.fill_between(t, hat - 2 * sd, hat + 2 * sd, color="tab:blue", alpha=0.25, lw=0)
            (eh,) = a.plot(t, hat, color="tab:blue", lw=0.9)
            b.fill_between(t, -2 * sd, 2 * sd, color="tab:blue", alpha=0.25, lw=0)
            (ee,) = b.plot(t, err, color="tab:blue", lw=0.9)
            handles["hat"], handles["err"] = band_handle("tab:blue", eh), ee
        b.axhline(0, color="0.3", lw=0.5)
        a.set_ylabel(f"${STATE_NAMES[i]}$ ({STATE_UNITS[i]})")
        b.set_ylabel(f"error ${STATE_NAMES[i]}$ ({STATE_UNITS[i]})")
    labels = {"truth": r"truth $\eta$", "z": "measurement z (error z - $\\eta$ right)"}
    if ekf:
        labels["hat"] = r"estimate $\hat\eta \pm 2\sigma$ ($\sigma^2$: posterior $P_\eta$)"
        labels["err"] = r"estimation error $\hat\eta - \eta$ (band $\pm 2\sigma$)"
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    what = f"estimator {cfg.estimator.kind}" if ekf else "sensors, no estimator"
    finish(fig, list(axes.ravel()), cfg, [handles[k] for k in labels], list(labels.values()),
           title or f"{s.label}: measurements and estimate, ship {ship} ({what}, D30)")
    return fig


def differences(groups: dict, base_label: str, title: str = "", relative: bool = True):
    """Paired (or unpaired) differences with their 95% intervals, one row per metric and one
    colour per compared run, the zero line marked: the summary figure of a comparison.

    ``groups``: {run label: [(metric label, diff summary, baseline mean)]}; ``relative``: the
    difference as a % of the baseline run's mean (metrics of different units on one axis)."""
    names = [m for m, _, _ in next(iter(groups.values()))]
    fig = new_figure(8, 0.32 * len(names) * max(1, len(groups)) ** 0.5 + 1.8)
    ax = fig.subplots()
    n = len(groups)
    handles, labels = [], []
    palette = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown")
    for g, (label, rows) in enumerate(groups.items()):
        y = np.arange(len(rows)) + (g - (n - 1) / 2) * 0.8 / max(n, 1)
        scale = np.array([100.0 / abs(b) if relative and b and math.isfinite(b) else (np.nan if relative else 1.0)
                          for _, _, b in rows])
        m = np.array([d["mean"] for _, d, _ in rows]) * scale
        lo = np.array([d["ci_low"] for _, d, _ in rows]) * scale
        hi = np.array([d["ci_high"] for _, d, _ in rows]) * scale
        xerr = np.vstack([np.where(np.isfinite(lo), m - lo, 0.0), np.where(np.isfinite(hi), hi - m, 0.0)])
        h = ax.errorbar(m, y, xerr=xerr, fmt="o", color=palette[g % len(palette)], capsize=3, ms=4)
        handles.append(h)
        kind = "paired" if all(d.get("paired", True) for _, d, _ in rows) else "unpaired"
        labels.append(f"{label} - {base_label}: mean {kind} difference, 95% interval")
    zero = ax.axvline(0.0, color="black", lw=1.0)
    handles.append(zero)
    labels.append("0: no difference")
    ax.set_yticks(np.arange(len(names)))
    ax.set_yticklabels(names, fontsize=8)
    ax.invert_yaxis()
    ax.set_ylabel("metric (D31)")
    ax.set_xlabel(f"difference, % of {base_label}'s mean" if relative else "difference (metric's unit)")
    finish(fig, [ax], None, handles, labels, title or f"differences against {base_label}", time_axes=False, ncol=1)
    return fig
