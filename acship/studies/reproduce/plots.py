"""Figures of ``acship reproduce``: the counterparts of the paper's Figs. 5-16.

Every function takes the two saved runs of one case (``{"tdc": RunData, "actdc": RunData}``,
see :mod:`acship.studies.reproduce.report`) and writes PNG and PDF.  The drawing is the one of
``acship plot`` and ``acship compare`` (:mod:`acship.viz.figures`,
:mod:`acship.viz.figures_signals`): TDC red, AC-TDC blue; time axes shade the
disturbance windows (D8, D9); bands are the 5-95% range over ships at each time.
Figures that need the actor-critic's arrays (W_a2_t, W_c2_t, J, n_critic_steps,
n_actor_steps) are skipped, with a note, when a run lacks them.
"""

from __future__ import annotations

from pathlib import Path

from ...viz import figures as F
from ...viz import figures_signals as FS
from ...viz.figures import cross_track_band, gamma_units, nan_percentile, representative_ship  # noqa: F401
from .report import LABEL

COLOR = {"tdc": "tab:red", "actdc": "tab:blue", "desired": "black"}
FORMATS = ("png", "pdf")


def _series(runs: dict) -> list[F.Series]:
    return [F.Series(LABEL[c], runs[c], COLOR[c]) for c in ("tdc", "actdc")]


def _save(fig, fig_dir: Path, name: str) -> Path:
    return F.save(fig, fig_dir, name, FORMATS)


def plot_disturbance(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 5, 11: Gamma over time for one ship (the stochastic part is the same for both
    controllers, common random numbers; the deterministic part of eq. 53 depends on each ship's nu)."""
    cfg = runs["tdc"].cfg
    fig = F.disturbance(_series(runs), [ship], title=f"{case}: disturbance on ship {ship} "
                        f"(frame {cfg.disturbance.frame}, D5)")
    return _save(fig, fig_dir, "disturbance")


def plot_path_xy(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 6a, 12a: x-y path, desired against both controllers."""
    return _save(F.path_xy(_series(runs), [ship], title=f"{case}: x-y path (x north, y east)"), fig_dir, "path_xy")


def plot_states(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 6b-d, 12b-d: x, y, psi and their errors over time, mean and 5-95% band over ships."""
    fig = F.states(_series(runs), title=f"{case}: position, heading and tracking errors "
                   r"($e = \eta_d - \eta$, yaw wrapped)")
    return _save(fig, fig_dir, "states")


def plot_inputs(case: str, runs: dict, ship: int, fig_dir: Path) -> Path:
    """Figs. 7, 13: U = [Fx, Fy, tau_psi] (inertial frame, D4) for one ship, and the actor's
    share U - u_TDC of AC-TDC (eq. 23)."""
    return _save(F.inputs(_series(runs), [ship], title=f"{case}: control inputs"), fig_dir, "inputs")


def plot_weights(case: str, runs: dict, ship: int, fig_dir: Path, zoom: float = 10.0) -> Path | None:
    """Figs. 8-10, 14-16: actor and critic output weights of the first recorded ship over time:
    the whole run, and their change over the last ``zoom`` seconds."""
    r = runs["actdc"]
    rec = [s for s in r.cfg.record.ships if s < r.cfg.batch]
    fig = FS.weights(F.Series(LABEL["actdc"], r, COLOR["actdc"]), rec[0] if rec else 0, zoom,
                     title=f"{case}: AC-TDC output weights over time (D20, D21)")
    return None if fig is None else _save(fig, fig_dir, "weights")


def plot_learner(case: str, runs: dict, ship: int, fig_dir: Path) -> Path | None:
    """Figs. 8, 14 (learner signals): J, e_c, e_a, the inner-loop steps used (D26) and the learning
    rates, mean and 5-95% band over ships and the representative ship."""
    fig = FS.learner(F.Series(LABEL["actdc"], runs["actdc"], COLOR["actdc"]), ship,
                     title=f"{case}: AC-TDC learner signals")
    return None if fig is None else _save(fig, fig_dir, "learner")


def plot_summary(case: str, table: dict, t_after: float, fig_dir: Path) -> Path:
    """The report's opening figure of a case: per main D31 metric the paired difference AC-TDC
    minus TDC, as % of TDC's mean, with its 95% interval, the zero line marked."""
    from ...analysis.tables import DIFF, MAIN_METRICS, metric_label

    rows = [(metric_label(m, t_after), table[m][DIFF], table[m]["tdc"]["mean"]) for m in MAIN_METRICS if m in table]
    fig = FS.differences({LABEL["actdc"]: rows}, LABEL["tdc"], title=f"{case}: AC-TDC against TDC, paired by ship")
    return _save(fig, fig_dir, "summary")


FIGURES = (
    ("disturbance", "Disturbance over time (paper Figs. 5, 11)", plot_disturbance),
    ("path_xy", "x-y path, desired against TDC and AC-TDC (Figs. 6, 12)", plot_path_xy),
    ("states", "x, y, psi and their errors over time (Figs. 6, 12)", plot_states),
    ("inputs", "Control inputs U (Figs. 7, 13)", plot_inputs),
    ("weights", "Actor and critic output weights, with zoom (Figs. 8-10, 14-16)", plot_weights),
    ("learner", "Critic output J, errors, inner-loop steps and learning rates (Figs. 8, 14)", plot_learner),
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
