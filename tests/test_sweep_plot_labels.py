"""Sweep plots carry units and real intervals: a one-point line plot of a paired
difference draws its 95% interval (it used to say '95% band' and draw none)."""

import numpy as np

from acship.sweeps import sweep_plots as sp


def _capture(monkeypatch):
    figs = []
    monkeypatch.setattr(sp, "_save", lambda fig, path: figs.append(fig) or path)
    return figs


def test_single_point_delta_plot_draws_its_interval(monkeypatch, tmp_path):
    figs = _capture(monkeypatch)
    rows = [{"cell": "c0", "controller.kp": "2.0", "metric": "delta_rmse_x_after", "mean": "-0.01",
             "ci_low": "-0.03", "ci_high": "0.01"}]
    tab = sp.Table(rows, ["controller.kp"])
    sp.plot_lines(tab, "delta_rmse_x_after", "controller.kp", None, tmp_path / "x.png", t_after=5.0)
    ax = figs[0].axes[0]
    assert ax.get_ylabel().startswith("paired difference of RMSE x, t >= 5 s (m)")
    segs = [s for c in ax.collections for s in getattr(c, "get_segments", lambda: [])()]
    assert any(np.allclose(s[:, 1], [-0.03, 0.01]) for s in segs), segs   # the interval, drawn
    assert "0: no difference" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_labels_name_units(monkeypatch, tmp_path):
    figs = _capture(monkeypatch)
    rows = [{"cell": f"c{i}", "label": lab, "metric": m, "mean": "1", "ci_low": "0.5", "ci_high": "1.5"}
            for i, lab in enumerate(("a", "b")) for m in ("rmse_pos_all", "wall_time_s", "effort_all")]
    tab = sp.Table(rows, ["label"])
    for m, want in (("rmse_pos_all", "position RMSE, whole run (m)"), ("wall_time_s", "wall time of the cell (s)"),
                    ("effort_all", "effort h sum |U|^2, whole run (N^2 s)")):
        sp.plot_bars(tab, m, "label", tmp_path / f"{m}.png")
        assert figs[-1].axes[0].get_ylabel().startswith(want), figs[-1].axes[0].get_ylabel()
