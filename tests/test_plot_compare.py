"""`acship plot` and `acship compare`: on small saved TDC, AC-TDC and EKF
runs, the files, the figures' axis labels and legend entries read back from the matplotlib
objects, no overlapping labels, and the compare table's differences against a numpy / scipy
recomputation from the trajectory files themselves."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from acship import load_run
from acship.analysis.compare import compare_runs, welch_difference
from acship.analysis.tables import MAIN_METRICS, METRICS
from acship.cli import main
from acship.engine.metrics import metrics_from_arrays
from acship.viz import figures as F
from acship.viz.runplots import run_figures

CONFIGS = Path(__file__).resolve().parent.parent / "research" / "configs"
B = 3
# case 2: noise from t = 0 (D9), so the ships differ; 2 s with the second D31 window from t = 1 s
SHORT = ["--batch", str(B), "--set", "sim.duration=2", "--set", "metrics.t_after=1", "--no-progress"]
AC_FAST = ["--set", "controller.learner.n_c=5", "--set", "controller.learner.n_a=5"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("pc")
    spec = {"tdc": ("case2_tdc", []), "actdc": ("case2_actdc", AC_FAST),
            "ekf": ("case2_tdc", ["--set", "sensors.enabled=true", "--set", "estimator.kind=ekf"]),
            "seed1": ("case2_tdc", ["--seed", "1"]), "dt": ("case2_tdc", ["--set", "sim.dt=0.04"])}
    out = {}
    for name, (cfg, extra) in spec.items():
        out[name] = base / name
        assert main(["simulate", str(CONFIGS / f"{cfg}.toml"), "--out", str(out[name]), *SHORT, *extra]) == 0
    return out


def _legend(fig) -> list[str]:
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def _check_axes(fig, name):
    for i, ax in enumerate(fig.axes):
        y = ax.get_ylabel()
        assert y and "(" in y and y.rstrip().endswith(")"), (name, i, y)   # a quantity and its unit
    bottom = [ax.get_xlabel() for ax in fig.axes if ax.get_xlabel()]
    assert bottom and all("(" in x for x in bottom), (name, bottom)
    assert F.label_overlaps(fig) == [], (name, F.label_overlaps(fig))


# --------------------------------------------------------------------------
# plot
# --------------------------------------------------------------------------

@pytest.mark.parametrize("which, formats, expect", [
    ("tdc", "png,pdf", {"path_xy", "states", "inputs", "disturbance"}),
    ("actdc", "png", {"path_xy", "states", "inputs", "disturbance", "weights", "learner"}),
    ("ekf", "png", {"path_xy", "states", "inputs", "disturbance", "estimate"}),
])
def test_plot_writes_the_run_figures(runs, tmp_path, which, formats, expect, capsys):
    out = tmp_path / "figs"
    assert main(["plot", str(runs[which]), "--out", str(out), "--ships", "0,2", "--format", formats]) == 0
    for ext in formats.split(","):
        assert {p.stem for p in out.glob(f"*.{ext}")} == expect, ext
    for p in out.iterdir():
        assert p.stat().st_size > 3000, p
    printed = capsys.readouterr().out
    assert f"{len(expect)} figure(s)" in printed


def test_default_out_is_the_run_folder(runs):
    assert main(["plot", str(runs["tdc"])]) == 0
    assert (runs["tdc"] / "figures" / "states.png").is_file()


def test_figure_labels_and_legends(runs):
    tdc, ac, ekf = (load_run(runs[k]) for k in ("tdc", "actdc", "ekf"))
    shade = "shaded: stochastic disturbance on (D8)"   # case 2's windows (D9)
    figs = run_figures(tdc, [0, 2])
    for name, fig in figs.items():
        _check_axes(fig, name)
    st = figs["states"]
    assert [ax.get_ylabel() for ax in st.axes[:2]] == ["$x$ (m)", "$e_{x}$ (m)"]
    assert st.axes[-1].get_xlabel() == "t (s)"
    leg = _legend(st)
    assert leg[0] == r"desired $\eta_d$" and shade in leg and "ship 0" in leg and "ship 2" in leg
    assert any(x.startswith(f"tdc (tdc): mean over {B} ships, band 5-95%") for x in leg)
    assert [ax.get_ylabel() for ax in figs["inputs"].axes] == [r"$F_x$ (N)", r"$F_y$ (N)", r"$\tau_\psi$ (N m)"]
    assert r"$\Gamma_u$ (m/s$^2$)" == figs["disturbance"].axes[0].get_ylabel()   # paper-eq1 frame (D5)
    assert figs["path_xy"].axes[0].get_xlabel() == "y, east (m)"

    acf = run_figures(ac, [1])
    for name, fig in acf.items():
        _check_axes(fig, name)
    w = _legend(acf["weights"])
    # 30 actor lines in three labelled families (by the output they feed) and the critic's 12
    assert [x for x in w if x.startswith("actor")] == [
        f"actor W_a2: the 10 weights into output $a_{{{a}}}$" for a in ("x", "y", r"\psi")]
    assert "critic W_c2: 12 output weights" in w
    assert len(acf["weights"].axes[0].lines) == 30 and len(acf["weights"].axes[2].lines) == 12
    lg = _legend(acf["learner"])
    assert any(x.startswith("critic signals: mean over 3 ships") for x in lg) and "dotted: ship 1" in lg
    assert [ax.get_ylabel() for ax in acf["learner"].axes] == ["J (-)", "error (-)", "steps (-)", "rate (-)"]
    assert any("actor term U - $u_{TDC}$ (eq. 23)" in x for x in _legend(acf["inputs"]))

    ef = run_figures(ekf, [1])["estimate"]
    _check_axes(ef, "estimate")
    le = _legend(ef)
    assert r"truth $\eta$" in le and any(x.startswith(r"estimate $\hat\eta \pm 2\sigma$") for x in le)
    # the drawn estimation error is eta_hat - eta of ship 1, from the arrays themselves
    a = ekf.arrays
    err_line = ef.axes[1].lines[1]   # after the measurement dots; the zero line last
    np.testing.assert_allclose(err_line.get_ydata(), a["eta_hat"][:, 1, 0] - a["eta"][:, 1, 0], rtol=0, atol=1e-12)


def test_plot_refuses_a_ship_out_of_range(runs, capsys):
    assert main(["plot", str(runs["tdc"]), "--ships", "5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--ships: 5 is out of range; allowed 0 .. 2" in err
    assert main(["plot", str(runs["tdc"]), "--format", "gif"]) == 2
    assert "--format: 'gif' is not allowed" in capsys.readouterr().err


# --------------------------------------------------------------------------
# compare
# --------------------------------------------------------------------------

def _recomputed(folder):
    """D31 per ship straight from trajectory.npz (format 2: the path once)."""
    with np.load(Path(folder) / "trajectory.npz") as z:
        e = z["eta_d"][:, None, :] - z["eta"]
        e[..., 2] = np.remainder(e[..., 2] + math.pi, 2 * math.pi) - math.pi
        return metrics_from_arrays(z["t"], e, z["U"], 0.02 if "dt" not in str(folder) else 0.04, 1.0)


def _rows(path):
    with open(path, newline="") as f:
        return {(r["metric"], r["row"], r["run"]): r for r in csv.DictReader(f)}


def test_compare_paired_differences_equal_a_recomputation(runs, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", str(runs["tdc"]), str(runs["actdc"]), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Paired: the runs share seed 0, 3 ships and episode 0" in printed
    for f in ("compare.md", "compare.csv", "figures/differences.png", "figures/states.png", "figures/path_xy.png",
              "figures/inputs.png"):
        assert (out / f).stat().st_size > 500, f
    rows = _rows(out / "compare.csv")
    a, b = _recomputed(runs["tdc"]), _recomputed(runs["actdc"])
    for name in METRICS:
        d = b[name] - a[name]
        lo, hi = stats.t.interval(0.95, B - 1, loc=d.mean(), scale=d.std(ddof=1) / math.sqrt(B))
        r = rows[(name, "difference", "actdc")]
        assert r["kind"] == "paired difference" and r["against"] == "tdc" and r["n"] == str(B)
        scale = max(abs(a[name]).max(), 1e-12)
        assert float(r["mean"]) == pytest.approx(d.mean(), rel=1e-9, abs=1e-12 * scale), name
        assert (float(r["ci_low"]), float(r["ci_high"])) == pytest.approx((lo, hi), rel=1e-7, abs=1e-12 * scale)
        assert r["n_lower"] == str(int(np.sum(d < 0)))
        s = rows[(name, "run", "tdc")]
        assert float(s["mean"]) == pytest.approx(a[name].mean(), rel=1e-9, abs=1e-12 * scale)
    md = (out / "compare.md").read_text()
    assert "| metric | tdc | actdc | actdc - tdc (paired) | actdc lower on |" in md
    assert "![" in md and "figures/differences.png" in md
    fig = compare_figs_legend(runs)
    assert "actdc - tdc: mean paired difference, 95% interval" in fig and "0: no difference" in fig


def compare_figs_legend(runs):
    from acship.analysis.compare import comparison_figures

    figs = comparison_figures(compare_runs([runs["tdc"], runs["actdc"]]))
    for name, (_, fig) in figs.items():
        assert F.label_overlaps(fig) == [], name
    fig = figs["differences"][1]
    assert len(fig.axes[0].get_yticklabels()) == len(MAIN_METRICS)
    return _legend(fig)


def test_compare_other_seed_is_unpaired_and_says_so(runs):
    comp = compare_runs([runs["tdc"], runs["seed1"]])
    assert not comp.paired and comp.statement.startswith("Unpaired: seed1 has seed 1, tdc seed 0")
    a, b = _recomputed(runs["tdc"]), _recomputed(runs["seed1"])
    for name in ("rmse_x_after", "effort_all"):
        d = comp.table[name]["diffs"][0]
        assert d["paired"] is False and d["mean"] == pytest.approx(b[name].mean() - a[name].mean(), rel=1e-9)
        va, vb = a[name].var(ddof=1) / B, b[name].var(ddof=1) / B
        dof = (va + vb) ** 2 / (va ** 2 / (B - 1) + vb ** 2 / (B - 1))
        half = stats.t.ppf(0.975, math.floor(dof)) * math.sqrt(va + vb)
        assert (d["ci_low"], d["ci_high"]) == pytest.approx((d["mean"] - half, d["mean"] + half), rel=1e-7)


def test_compare_refuses_another_time_grid(runs, capsys):
    assert main(["compare", str(runs["tdc"]), str(runs["dt"]), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sim.dt (tdc 0.02 s, dt 0.04 s)" in err and "--unpaired" in err
    assert main(["compare", str(runs["tdc"]), str(runs["dt"]), "--unpaired", "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "Unpaired: --unpaired was asked for" in out and "They also differ in sim.dt" in out
    assert (runs["tdc"].parent / "compare_tdc_dt" / "compare.md").is_file()   # default: beside RUN_A


def test_one_ship_summary_has_no_nan_interval():
    s = {"mean": 0.5, "std": float("nan"), "ci_low": float("nan"), "ci_high": float("nan"), "n": 1}
    from acship.analysis.compare import fmt_summary

    assert fmt_summary(s) == "0.5 (n = 1: no interval)"
    d = welch_difference([1.0], [0.5])
    assert d["mean"] == 0.5 and math.isnan(d["ci_low"])


def test_second_format_keeps_the_first_formats_layout(runs, tmp_path):
    """figures.save solves the constrained layout once, on the first format, and keeps it for the
    others: the axes sit where a fresh constrained-layout save puts them (checked on a PNG written
    after the freeze against one written by an independent figure with the layout engine on)."""
    import matplotlib.image as mpimg
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    data = load_run(runs["tdc"])
    figs = [F.path_xy([F.Series("a", data, "tab:blue")], [0], title="t") for _ in range(2)]
    F.save(figs[0], tmp_path / "both", "f", ("png", "pdf"))
    assert not isinstance(figs[0].get_layout_engine(), ConstrainedLayoutEngine)   # frozen after the PNG
    F.save(figs[0], tmp_path / "again", "f", ("png",))        # after the freeze
    F.save(figs[1], tmp_path / "fresh", "f", ("png",))        # layout solved by its own save
    assert (tmp_path / "both" / "f.pdf").stat().st_size > 0
    a = mpimg.imread(tmp_path / "again" / "f.png")
    b = mpimg.imread(tmp_path / "fresh" / "f.png")
    assert a.shape == b.shape and np.array_equal(a, b)
    boxes = [[tuple(np.round(ax.get_position().bounds, 12)) for ax in f.axes] for f in figs]
    assert boxes[0] == boxes[1]
