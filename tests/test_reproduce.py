"""`acship reproduce`: the quick run end to end, the pairing, the paired 95% interval."""

import math
import re

import numpy as np
import pytest

from acship.cli import main
from acship.engine.metrics import metrics_from_arrays, summarize
from acship.studies.reproduce import plots, report
from acship.studies.reproduce import study as reproduce

CASES = ("case1", "case2")
CTRLS = ("tdc", "actdc")
# Student-t 0.975 quantiles from a printed table (e.g. NIST/SEMATECH e-Handbook, Table 1.4.2.3.2)
T975 = {3: 3.182446305284263, 4: 2.776445105197799}


QUICK_STDOUT = []


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("repro") / "run"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["reproduce", "--quick", "--out", str(out), "--no-progress"])
    QUICK_STDOUT.append(buf.getvalue())
    assert rc == 0
    return out


# --------------------------------------------------------------------------
# --quick end to end
# --------------------------------------------------------------------------

def test_quick_writes_every_figure_and_table(quick_run):
    for name in ("metrics.csv", "metrics.md", "report.md", "reproduce.json"):
        assert (quick_run / name).stat().st_size > 100, name
    text = (quick_run / "report.md").read_text()
    for case in CASES:
        for name, _, _ in plots.FIGURES:
            for ext in ("png", "pdf"):
                f = quick_run / case / "figures" / f"{name}.{ext}"
                assert f.stat().st_size > 5000, f
            assert f"{case}/figures/{name}.png" in text
        for ctrl in CTRLS:
            assert (quick_run / case / ctrl / "trajectory.npz").exists()
        # every run writes TensorBoard events (TDC too) and AC-TDC its weights
        for ctrl in CTRLS:
            assert list((quick_run / case / ctrl / "tensorboard").rglob("events.out.tfevents.*"))
        assert (quick_run / case / "actdc" / "weights_final.npz").exists()
    assert "skipped" not in text  # the AC arrays are there, so no figure is skipped


def test_quick_is_the_default_path_with_small_sizes(quick_run):
    for case in CASES:
        runs = {c: report.load_run(quick_run / case / c) for c in CTRLS}
        for c in CTRLS:
            cfg = runs[c].cfg
            assert cfg.batch == reproduce.QUICK_SHIPS == 4
            assert cfg.seed == 0
            assert cfg.sim.duration == reproduce.QUICK_DURATION
            assert runs[c].arrays["eta"].shape == (cfg.steps + 1, 4, 3)
        assert runs["tdc"].cfg.controller.kind == "tdc"
        assert runs["actdc"].cfg.controller.kind == "actdc"
        assert runs["actdc"].cfg.log.tensorboard
        # apart from the controller and logging, the two runs of a case are the same experiment
        a, b = runs["tdc"].cfg, runs["actdc"].cfg
        assert (a.sim, a.disturbance, a.path, a.plant, a.initial) == (b.sim, b.disturbance, b.path, b.plant,
                                                                     b.initial)
        assert a.controller.mbar == b.controller.mbar


def _recomputed(run):
    """D31 per ship from the saved trajectory, independently of the runner's streamed values."""
    a = run.arrays
    e = a["eta_d"] - a["eta"]
    e[..., 2] = np.remainder(e[..., 2] + math.pi, 2 * math.pi) - math.pi  # D15: [-pi, pi)
    return metrics_from_arrays(a["t"], e, a["U"], run.cfg.sim.dt, run.cfg.metrics.t_after)


def test_metrics_csv_equals_recomputation_from_trajectories(quick_run):
    table = report.read_metrics_csv(quick_run / "metrics.csv")
    checked = 0
    for case in CASES:
        runs = {c: report.load_run(quick_run / case / c) for c in CTRLS}
        per = {c: _recomputed(runs[c]) for c in CTRLS}
        assert set(per["tdc"]) == set(report.METRICS)  # the table holds every D31 metric
        for name in report.METRICS:
            scale = max(abs(np.mean(per["tdc"][name])), 1e-12)
            for c in CTRLS:
                s = summarize(per[c][name])
                row = table[(case, name, c)]
                for k in ("mean", "std", "ci_low", "ci_high"):
                    assert row[k] == pytest.approx(s[k], rel=1e-9, abs=1e-9 * scale), (case, name, c, k)
                assert row["n"] == 4
            d = per["actdc"][name] - per["tdc"][name]
            s = summarize(d)
            row = table[(case, name, report.DIFF)]
            for k in ("mean", "std", "ci_low", "ci_high"):
                assert row[k] == pytest.approx(s[k], rel=1e-7, abs=1e-9 * scale), (case, name, k)
            assert row["n_better"] == int(np.sum(d < 0))
            assert row["share_better"] == pytest.approx(np.mean(d < 0))
            checked += 1
    assert checked == 2 * len(report.METRICS) == 44


def test_report_sentences_follow_the_table(quick_run):
    """The full run's verdict logic on the quick run's folders: each claim's verdict is the one the
    csv's intervals imply (a --quick report itself states none, see the next test)."""
    table = report.read_metrics_csv(quick_run / "metrics.csv")
    runs_by_case = {case: {c: report.load_run(quick_run / case / c) for c in CTRLS} for case in CASES}
    tables = {case: report.case_table(runs) for case, runs in runs_by_case.items()}
    text, claims = report.claims_section(tables, runs_by_case)
    text += report.overview_lines(tables, runs_by_case)
    assert len(claims) == len(report.CLAIMS)
    for c in claims:
        for m, v in c["metrics"].items():
            row = table[(c["case"], m, report.DIFF)]
            expect = "lower" if row["ci_high"] < 0 else "higher" if row["ci_low"] > 0 else "unresolved"
            assert v == expect
        assert c["verdict"] == report.claim_verdict(list(c["metrics"].values()))
        assert f"Verdict: **{c['verdict']}**" in text
    for case in CASES:  # the overview counts the csv's resolved differences
        vs = [("lower" if r["ci_high"] < 0 else "higher" if r["ci_low"] > 0 else "unresolved")
              for m in report.MAIN_METRICS for r in [table[(case, m, report.DIFF)]]]
        assert (f"- {case}: of 11 main metrics, AC-TDC is resolved lower on {vs.count('lower')}, resolved higher "
                f"on {vs.count('higher')}, unresolved on {vs.count('unresolved')}") in text


#: words of a verdict (reproduce's claims, the weights' settling, bench's targets): never in --quick output
VERDICT_WORDS = re.compile(r"\b(supported|contradicted|unresolved|resolved(?! config)|verdicts?:|settles|met|missed|"
                           r"mixed)\b", re.IGNORECASE)


def test_quick_output_states_no_verdict(quick_run):
    """Issue 12, item 5: a --quick run's printed summary, report.md and reproduce.json say it is a
    smoke test and judge nothing."""
    import json

    facts = json.loads((quick_run / "reproduce.json").read_text())
    assert [c["verdict"] for c in facts["claims"]] == [report.QUICK_VERDICT] * len(report.CLAIMS)
    assert all(c["metrics"] == {} for c in facts["claims"])
    text = (quick_run / "report.md").read_text()
    assert "smoke test" in text and "not results" in text
    prose = "\n".join(line for line in text.splitlines() if not line.startswith("|"))  # tables: numbers only
    assert not VERDICT_WORDS.search(prose), VERDICT_WORDS.search(prose)
    printed = QUICK_STDOUT[0]
    assert "smoke test" in printed and printed.count("not judged") == len(report.CLAIMS)
    assert not VERDICT_WORDS.search(printed), printed
    # the report opens with one summary figure per case
    head = text.split("## Metrics")[0]
    for case in CASES:
        assert f"({case}/figures/summary.png)" in head
        assert (quick_run / case / "figures" / "summary.png").stat().st_size > 5000


def test_existing_output_needs_force(quick_run, capsys):
    assert main(["reproduce", "--quick", "--out", str(quick_run), "--no-progress"]) == 2
    assert "--force" in capsys.readouterr().err


def test_bad_ship_count_is_refused(tmp_path, capsys):
    assert main(["reproduce", "--ships", "1", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "--ships" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# --------------------------------------------------------------------------
# Pairing: common random numbers
# --------------------------------------------------------------------------

def test_both_controllers_see_the_same_stochastic_forcing(quick_run):
    for case in CASES:
        tdc, ac = (report.load_run(quick_run / case / c) for c in CTRLS)
        gt_t, gt_a = tdc.arrays["gamma_tilde"], ac.arrays["gamma_tilde"]
        assert gt_t.shape == gt_a.shape == (tdc.cfg.steps, 4, 3)
        np.testing.assert_array_equal(gt_t, gt_a)  # ship by ship, bit for bit
        # ... and the ships are distinct Monte Carlo samples, not one noise copied
        for b in range(1, 4):
            assert not np.allclose(gt_t[:, 0], gt_t[:, b])
    # the forcing has the D8 size: std Delta / sqrt(h) inside case 1's first window [6, 12) s
    run = report.load_run(quick_run / "case1" / "tdc")
    h = run.cfg.sim.dt
    k0, k1 = round(6.0 / h), round(12.0 / h)
    inside = run.arrays["gamma_tilde"][k0:k1]
    assert inside.std() == pytest.approx(0.3 / math.sqrt(h), rel=0.06)  # 3600 samples: se ~1.2%
    assert np.all(run.arrays["gamma_tilde"][:k0] == 0)  # no stochastic part before 6 s (D9)


# --------------------------------------------------------------------------
# Statistics against hand-computed values
# --------------------------------------------------------------------------

def test_paired_interval_hand_example():
    treated = [1.0, 2.0, 4.0, 3.0, float("nan")]
    baseline = [2.0, 2.5, 3.0, 4.5, 1.0]
    # d = [-1, -0.5, 1, -1.5] (ship 4 is dropped: NaN); mean -0.5; sum of squared deviations
    # 0.25 + 0 + 2.25 + 1 = 3.5, s = sqrt(3.5 / 3); half width t(0.975, 3) s / sqrt(4)
    s = math.sqrt(3.5 / 3)
    half = T975[3] * s / 2
    d = report.paired_difference(treated, baseline)
    assert d["n"] == 4
    assert d["mean"] == pytest.approx(-0.5, abs=1e-15)
    assert d["std"] == pytest.approx(s, rel=1e-14)
    assert d["ci_low"] == pytest.approx(-0.5 - half, rel=1e-12)
    assert d["ci_high"] == pytest.approx(-0.5 + half, rel=1e-12)
    assert d["ci_low"] == pytest.approx(-2.218717, abs=1e-6)
    assert d["n_better"] == 3 and d["share_better"] == 0.75
    assert report.verdict(d) == "unresolved"


def test_interval_below_zero_is_lower_and_above_is_higher():
    # d = [-1, -1.2, -0.8, -1]: mean -1, s = sqrt(0.08 / 3), half = t(0.975, 3) s / 2 = 0.259846
    d = report.paired_difference([0.0, -0.2, 0.2, 0.0], [1.0, 1.0, 1.0, 1.0])
    assert d["ci_high"] == pytest.approx(-1 + T975[3] * math.sqrt(0.08 / 3) / 2, rel=1e-12)
    assert d["ci_high"] == pytest.approx(-0.740154, abs=1e-6)
    assert report.verdict(d) == "lower"
    assert report.verdict(report.paired_difference([1.0, 1.0, 1.0, 1.0], [0.0, -0.2, 0.2, 0.0])) == "higher"
    assert report.verdict(report.paired_difference([1.0], [0.0])) == "n/a"  # one pair: no interval


def test_summary_interval_hand_example():
    # 1..5: mean 3, s = sqrt(2.5), half = t(0.975, 4) sqrt(2.5) / sqrt(5)
    s = summarize([1.0, 2.0, 3.0, 4.0, 5.0])
    half = T975[4] * math.sqrt(2.5) / math.sqrt(5)
    assert (s["ci_low"], s["ci_high"]) == (pytest.approx(3 - half, rel=1e-12), pytest.approx(3 + half, rel=1e-12))
    assert s["ci_high"] == pytest.approx(4.963243, abs=1e-6)


def test_paired_difference_rejects_unequal_lengths():
    with pytest.raises(ValueError, match="one value per ship"):
        report.paired_difference([1.0, 2.0], [1.0])


@pytest.mark.parametrize("verdicts, expect", [
    (["lower", "lower"], "supported"),
    (["lower", "unresolved"], "partly supported"),
    (["unresolved", "unresolved"], "not supported (no difference"),
    (["higher", "unresolved"], "not supported (AC-TDC higher"),
    (["higher", "higher"], "contradicted"),
    (["lower", "higher"], "mixed"),
    (["n/a"], "not testable"),
])
def test_claim_verdict_rules(verdicts, expect):
    assert report.claim_verdict(verdicts).startswith(expect)


def test_sentence_follows_the_sign_of_the_difference():
    base = summarize([1.0, 1.1, 0.9, 1.0])
    for treated, word in (([0.0, 0.1, -0.1, 0.05], "AC-TDC is lower"), ([2.0, 2.1, 1.9, 2.05], "AC-TDC is higher"),
                          ([0.0, 2.2, -0.1, 2.0], "no difference is resolved")):
        row = {"tdc": base, report.DIFF: report.paired_difference(treated, [1.0, 1.1, 0.9, 1.0])}
        assert word in report.describe_difference("rmse_x_after", row, 5.0)


# --------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------

def test_nan_percentile_matches_numpy():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(40, 7))
    x[3, 2] = np.nan
    x[5, :] = np.nan
    x[6, :6] = np.nan
    with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
        ref = [np.nanpercentile(x, q, axis=1) for q in (5, 50, 95)]
    for q, r in zip((5, 50, 95), ref):
        np.testing.assert_allclose(plots.nan_percentile(x, q), r, rtol=1e-14, equal_nan=True)
    # hand value: 5th percentile of 0..9 with linear interpolation = 0.45
    assert plots.nan_percentile(np.arange(10.0)[None, :], 5)[0] == pytest.approx(0.45)


def test_representative_ship_is_the_median_by_position_rmse():
    class R:
        def __init__(self, x, y):
            self.per_ship = {"rmse_x_after": np.array(x), "rmse_y_after": np.array(y)}

    # position RMSE per ship (both controllers averaged): ship 0: 5, 1: 1, 2: nan, 3: 3, 4: 10
    runs = {"tdc": R([3.0, 0.6, np.nan, 1.8, 6.0], [4.0, 0.8, 1.0, 2.4, 8.0]),
            "actdc": R([3.0, 0.6, 1.0, 1.8, 6.0], [4.0, 0.8, 1.0, 2.4, 8.0])}
    assert reproduce.representative_ship(runs) == 3   # sorted finite: 1, 3, 5, 10 -> lower median 3


def test_cross_track_band_on_a_circle():
    # ships on circles of radius 5 + d_b around the desired circle of radius 5: their cross-track
    # offsets are d_b, so the band edges lie on radii 5 + q5(d) and 5 + q95(d) (linear interpolation)
    th = np.linspace(0, 2 * np.pi, 400)
    pd = 5 * np.stack([np.cos(th), np.sin(th)], -1)
    d = np.array([-0.2, 0.0, 0.1, 0.4])
    p = (5 + d)[None, :, None] * np.stack([np.cos(th), np.sin(th)], -1)[:, None, :]
    lo, hi = plots.cross_track_band(pd, p)
    lo, hi = lo[1:-1], hi[1:-1]  # np.gradient is one-sided at the ends; inside, central differences of a
    # uniformly sampled circle are exactly tangent
    radii = sorted([np.linalg.norm(lo, axis=-1).mean(), np.linalg.norm(hi, axis=-1).mean()])
    q5, q95 = -0.2 + 0.15 * 0.2, 0.1 + 0.85 * 0.3   # positions 0.15 and 2.85 of the sorted d
    assert radii == [pytest.approx(5 + q5, abs=1e-9), pytest.approx(5 + q95, abs=1e-9)]
    for edge in (lo, hi):
        r = np.linalg.norm(edge, axis=-1)
        assert r.max() - r.min() < 1e-9   # a circle, not a smear


def test_figures_without_actor_critic_arrays_are_skipped_with_a_note(quick_run):
    import dataclasses

    runs = {c: report.load_run(quick_run / "case1" / c) for c in CTRLS}
    ac = {k: v for k, v in runs["actdc"].arrays.items()
          if k not in ("W_a2_t", "W_c2_t", "J", "n_critic_steps", "n_actor_steps")}
    runs["actdc"] = dataclasses.replace(runs["actdc"], arrays=ac)
    assert plots.plot_weights("case1", runs, 0, quick_run / "unused") is None
    assert plots.plot_learner("case1", runs, 0, quick_run / "unused") is None
    assert not (quick_run / "unused").exists()
    assert "not tested" in report.weights_sentences({"case1": runs})
