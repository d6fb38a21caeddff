"""The standard figures of one saved run folder (``acship plot RUN``).

Any run folder acship writes (``simulate``, ``evaluate``, ``train``'s ``last_episode``, a
sweep cell, a reproduce run) holds what these need: trajectory.npz, metrics.json and
config.toml.  Which figures a run gets depends on what it recorded: every run the x-y path,
the states and errors, the inputs and the disturbance; an actor-critic run (W_a2_t, J, ...)
also the weights and the learner signals; a run with sensors the measurements, and with an
estimator its estimate and 2-sigma band.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from ..io.saved import RunData, load_run
from . import figures as F
from . import figures_signals as FS

FORMATS = ("png", "pdf", "svg")
#: name, caption, needs: what a run's figure list is made of
CAPTIONS = {
    "path_xy": "x-y path against the reference",
    "states": "x, y, psi and their tracking errors, disturbance windows shaded",
    "inputs": "control inputs U (and the actor's term of eq. 23)",
    "disturbance": "disturbance Gamma: stochastic and deterministic parts",
    "weights": "actor and critic output weights over time",
    "learner": "learner signals: J, e_c, e_a, inner steps, learning rates",
    "estimate": "measurements, estimate and its 2-sigma band",
}


def parse_formats(text: str) -> tuple[str, ...]:
    """'png,pdf' -> ('png', 'pdf'); a one-line error naming --format otherwise."""
    fmts = tuple(x.strip().lower() for x in str(text).split(",") if x.strip())
    bad = [f for f in fmts if f not in FORMATS]
    if not fmts or bad:
        raise ConfigError(f"--format: {(bad or [text])[0]!r} is not allowed; allowed: comma-separated "
                          + ", ".join(FORMATS))
    return fmts


def parse_ships(text: str | None, run: RunData) -> list[int]:
    """'0,3' -> [0, 3]; None: the run's representative ship (median by position RMSE after t_after)."""
    B = run.cfg.batch
    if text is None or str(text).strip() == "":
        return [F.representative_ship([run])]
    try:
        ships = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--ships: {text!r} is not a comma-separated list of ship indices") from None
    bad = [b for b in ships if not 0 <= b < B]
    if not ships or bad:
        raise ConfigError(f"--ships: {(bad or [text])[0]!r} is out of range; allowed 0 .. {B - 1} "
                          f"(the run has {B} ship{'s' if B != 1 else ''})")
    return ships


def run_label(run: RunData) -> str:
    """A run's label in figures: its folder name and controller."""
    return f"{run.folder.name} ({run.cfg.controller.kind})"


def run_figures(run: RunData, ships: list[int], label: str | None = None) -> dict:
    """{name: Figure} of the figures this run's arrays allow (see the module docstring)."""
    s = F.Series(label or run_label(run), run, "tab:blue")
    one = ships[0]
    where = f"ship{'s' if len(ships) > 1 else ''} {', '.join(map(str, ships))}"
    figs = {
        "path_xy": F.path_xy([s], ships, title=f"{s.label}: x-y path (x north, y east), {where}"),
        "states": F.states([s], ships, title=f"{s.label}: position, heading and tracking errors "
                           r"($e = \eta_d - \eta$, yaw wrapped)"),
        "inputs": F.inputs([s], ships, title=f"{s.label}: control inputs (inertial frame, D4), {where}"),
        "disturbance": F.disturbance([s], ships, title=f"{s.label}: disturbance (frame "
                                     f"{run.cfg.disturbance.frame}, D5), {where}"),
        "weights": FS.weights(s, one),
        "learner": FS.learner(s, one),
        "estimate": FS.estimate(s, one),
    }
    return {k: v for k, v in figs.items() if v is not None}


def plot_run(folder: str | Path, out: str | Path | None = None, ships: str | None = None,
             formats=("png",)) -> list[tuple[str, str, Path]]:
    """Write the standard figures of the run in ``folder`` into ``out`` (default FOLDER/figures);
    returns [(name, caption, first file)]."""
    run = load_run(folder)
    ship_list = parse_ships(ships, run)
    out = Path(out) if out is not None else Path(folder) / "figures"
    made = []
    for name, fig in run_figures(run, ship_list).items():
        made.append((name, CAPTIONS[name], F.save(fig, out, name, formats)))
    return made
