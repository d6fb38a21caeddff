"""The measurement-robustness study (D30, D31).

For each preset (TDC and AC-TDC on both cases) and each observer (raw noisy
sensors, sensors plus the EKF, or ``ekf-mismatch``: the EKF on its nominal model
while the true ship is 25 % heavier, :data:`MISMATCH`), one batched run holds every noise level:
ships [j N, (j + 1) N) measure with sigma_p = levels[j] and
sigma_psi = levels[j] / 0.05 * 1 deg (D30's pair scaled alike), through the
observer's per-ship ``noise_scale``.

Common random numbers: ship j N + i of every level draws the disturbance
(D8) and the standardised sensor noise of ship i, so the levels differ only
in the noise scale, and every comparison (between levels, observers and
controllers) is paired ship by ship.  The AC-TDC's initial weights (D21) are
the one stream not shared across levels: they follow the ship index.  The
disturbance is shared by handing the runner a disturbance factory that
draws N ships and repeats them (:func:`repeated_disturbance`).

Per ship (D31, all samples t_0..t_T unless noted): position RMSE
sqrt(RMSE_x^2 + RMSE_y^2), the same over t >= t_after, heading RMSE, control
effort, total variation of U, and the RMSE of the position the controller
was given (z or eta_hat) against the truth.  Across the N ships of a level:
mean and 95% Student-t interval (acship.metrics.summarize) of the ships that
did not diverge, and the count of those that did.
"""

from __future__ import annotations

import csv
import sys
import time
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from ...config import ConfigError, load_config
from ...config import preset_path as packaged_preset
from ...config.fields import build_section, opt
from ...engine.metrics import summarize
from ...engine.runner import simulate
from ...estimation.observers import build_sensor_observer
from ...plant.cybership2 import ShipParams
from ...plant.disturbance import Disturbance

#: the true ship of the mismatch case: 25 % heavier than nominal (a loaded ship, D1's inertia_scale),
#: while the EKF keeps its own nominal model ([estimator.model])
MISMATCH = ("plant.inertia_scale=1.25",)
OBSERVERS = {
    "raw": ["sensors.enabled=true"],
    "ekf": ["sensors.enabled=true", 'estimator.kind="ekf"'],
    "ekf-mismatch": ["sensors.enabled=true", 'estimator.kind="ekf"', *MISMATCH],
}
REFERENCE_SIGMA_P = 0.05      # D30: sigma_p = 0.05 m goes with sigma_psi = 1 deg
REFERENCE_SIGMA_PSI_DEG = 1.0


def _observers(path: str, v, meta) -> list:
    if not isinstance(v, list):
        raise ConfigError(f"{path}: expected a list, got {v!r}")
    for o in v:
        if o not in OBSERVERS:
            raise ConfigError(f"{path}: {o!r} is not allowed; allowed values: " + ", ".join(repr(k) for k in OBSERVERS))
    return list(v)


def _levels(path: str, v, meta) -> list:
    if not isinstance(v, list) or not v or any(isinstance(s, bool) or not isinstance(s, (int, float)) or s < 0
                                               for s in v):
        raise ConfigError(f"{path}: expected a non-empty list of numbers >= 0, got {v!r}")
    return list(v)


@dataclass
class StudySpec:
    """research/robustness/study.toml: every key a field spec (:func:`acship.config.fields.opt`)."""

    presets: list = opt(["case1_tdc", "case1_actdc", "case2_tdc", "case2_actdc"],
                        "Presets (or TOML files) studied: TDC and AC-TDC on both cases.", "")
    observers: list = opt(["raw", "ekf"], "What the controller sees: 'raw' sensors, 'ekf', or 'ekf-mismatch' (the "
                          "EKF on its nominal model while the ship is 25 % heavier).", "D30", check=_observers)
    sigma_p: list = opt([0.0, 0.01, 0.02, 0.05, 0.1], "Position noise levels sigma_p (m); sigma_psi scales alike "
                        "(0.05 m with 1 deg).", "D30", check=_levels)
    ships: int = opt(10, "Ships per noise level (a 95% interval needs two).", "D31", lo=2)
    seed: int = opt(0, "Seed of every run.", "", lo=0)
    set: list = opt([], "Extra KEY=VALUE overrides for every run.", "")

    @classmethod
    def load(cls, path) -> "StudySpec":
        """The spec of a study file, each key checked against its field spec (one-line ConfigError)."""
        data = tomllib.loads(Path(path).read_text())
        allowed = [f.name for f in fields(cls)]
        for k in data:
            if k not in allowed:
                raise ConfigError(f"unknown key {k!r} in {path}; allowed keys: {', '.join(sorted(allowed))}")
        return build_section(cls, data)


def preset_path(name: str) -> Path:
    """A packaged preset by name (``case1_tdc``), or a TOML file by path."""
    p = Path(name)
    return p if p.suffix == ".toml" else packaged_preset(name)


def _seen_position_error(arrays: dict, observer: str) -> np.ndarray:
    """(B,) RMSE over time of the position the controller was given (z or eta_hat) against eta."""
    seen = arrays["eta_hat"] if observer.startswith("ekf") else arrays["z"]
    d = seen[..., 0:2] - arrays["eta"][..., 0:2]
    return np.sqrt(np.mean(np.sum(d * d, -1), 0))


def repeated_disturbance(repeats: int):
    """A disturbance factory for :class:`acship.runner.Simulation`: draws B / repeats ships and
    repeats them ``repeats`` times along the batch (ship j N + i gets ship i's D8 stream)."""

    class Repeated(Disturbance):
        def __init__(self, cfg, steps, h, batch, seed, dtype, device, episode=0):
            if batch % repeats:
                raise ValueError(f"batch {batch} is not a multiple of {repeats}")
            super().__init__(cfg, steps, h, batch // repeats, seed, dtype, device, episode)
            self.stochastic = self.stochastic.repeat(1, repeats, 1)

    return Repeated


def run_cell(preset: str, observer: str, levels, ships: int, seed: int = 0, extra=(), device=None,
             progress: bool = False, per_ship: list | None = None):
    """One batched run of a preset and an observer over every level; returns (rows, wall_s).
    ``per_ship``: a list that receives the run's per-ship records (:func:`per_ship_records`)."""
    L = len(levels)
    ov = OBSERVERS[observer] + [f"sensors.sigma_p={REFERENCE_SIGMA_P}",
                                f"sensors.sigma_psi_deg={REFERENCE_SIGMA_PSI_DEG}", *extra]
    cfg = load_config(preset_path(preset), ov, batch=L * ships, seed=seed, device=device)
    cfg.name = f"{Path(preset).stem}-{observer}"
    scale = torch.tensor(levels, dtype=torch.float64).repeat_interleave(ships) / REFERENCE_SIGMA_P
    params = ShipParams.from_config(cfg.plant, torch.float64, cfg.device)
    streams = torch.arange(L * ships) % ships
    obs = build_sensor_observer(cfg, params, noise_scale=scale, noise_streams=streams)
    t0 = time.perf_counter()
    r = simulate(cfg, observer=obs, progress=progress, disturbance=repeated_disturbance(L))
    wall = time.perf_counter() - t0
    g = r.arrays["gamma_tilde"]
    if L > 1 and not r.diverged and not np.array_equal(g[:, :ships], g[:, ships:2 * ships]):
        raise RuntimeError("robustness: the noise levels do not share the disturbance (runner changed?)")
    ps = r.per_ship
    per = {
        "pos_rmse_m": np.hypot(ps["rmse_x_all"], ps["rmse_y_all"]),
        "pos_rmse_after_m": np.hypot(ps["rmse_x_after"], ps["rmse_y_after"]),
        "psi_rmse_deg": np.degrees(ps["rmse_psi_all"]),
        "psi_rmse_after_deg": np.degrees(ps["rmse_psi_after"]),
        "effort": ps["effort_all"],
        "tv": ps["tv_all"],
        "seen_pos_err_m": _seen_position_error(r.arrays, observer),
    }
    diverged = np.zeros(L * ships, dtype=bool)
    for d in r.diverged:
        diverged[d["ship"]] = True
    case, controller = _labels(cfg, preset)
    labels = {"case": case, "controller": controller, "observer": observer}
    if per_ship is not None:
        per_ship.extend(per_ship_records(labels, levels, ships, per, diverged, cfg.metrics.t_after))
    return level_rows(labels, levels, ships, per, diverged, cfg.metrics.t_after, wall), wall


#: the per-ship metrics of a cell (:func:`run_cell`), in the order of per_ship.csv
PER_SHIP_METRICS = ("pos_rmse_m", "pos_rmse_after_m", "psi_rmse_deg", "psi_rmse_after_deg", "effort", "tv",
                    "seen_pos_err_m")


def level_rows(labels: dict, levels, ships: int, per: dict, diverged, t_after: float, wall: float) -> list[dict]:
    """The table rows of one (preset, observer) run: one per noise level, from its per-ship values.

    ``per``: metric -> (L N,) values, ship j N + i being ship i of level j; ``diverged``: (L N,) bool.
    Per level: mean and 95% Student-t interval (acship.engine.metrics.summarize) over the ships that
    did not diverge, and the paired change of the t >= t_after RMSEs against the first level (ship i
    against ship i, a ship diverged in either left out)."""
    diverged = np.asarray(diverged, dtype=bool)
    rows = []
    for j, lev in enumerate(levels):
        sl = slice(j * ships, (j + 1) * ships)
        row = {**labels, "sigma_p_m": float(lev),
               "sigma_psi_deg": float(lev) / REFERENCE_SIGMA_P * REFERENCE_SIGMA_PSI_DEG,
               "ships": ships, "diverged": int(diverged[sl].sum()), "t_after_s": t_after}
        for name, v in per.items():
            vals = np.where(diverged[sl], np.nan, v[sl])
            s = summarize(vals)
            row[name] = s["mean"]
            if name in ("pos_rmse_m", "psi_rmse_deg", "pos_rmse_after_m", "psi_rmse_after_deg"):
                row[f"{name}_lo"], row[f"{name}_hi"] = s["ci_low"], s["ci_high"]
            if name == "tv":
                row["tv_lo"], row["tv_hi"] = s["ci_low"], s["ci_high"]
        # paired change of the t >= t_after position RMSE against the first level (same ships, same noise draws)
        ref = slice(0, ships)
        d = per["pos_rmse_after_m"][sl] - per["pos_rmse_after_m"][ref]
        d = np.where(diverged[sl] | diverged[ref], np.nan, d)
        s = summarize(d)
        row["d_pos_rmse_after_m"], row["d_pos_rmse_after_m_lo"], row["d_pos_rmse_after_m_hi"] = \
            s["mean"], s["ci_low"], s["ci_high"]
        d = per["psi_rmse_after_deg"][sl] - per["psi_rmse_after_deg"][ref]
        d = np.where(diverged[sl] | diverged[ref], np.nan, d)
        s = summarize(d)
        row["d_psi_rmse_after_deg"], row["d_psi_rmse_after_deg_lo"], row["d_psi_rmse_after_deg_hi"] = \
            s["mean"], s["ci_low"], s["ci_high"]
        row["run_wall_s"] = wall
        rows.append(row)
    return rows


PER_SHIP_COLUMNS = ["case", "controller", "observer", "sigma_p_m", "sigma_psi_deg", "t_after_s", "ship",
                    "diverged", "metric", "value"]


def per_ship_records(labels: dict, levels, ships: int, per: dict, diverged, t_after: float) -> list[dict]:
    """Tidy per-ship records of one run (one per level, ship and metric; ``ship`` is i in 0..N-1,
    the same ship and draws at every level), the rows of per_ship.csv."""
    out = []
    for j, lev in enumerate(levels):
        for i in range(ships):
            b = j * ships + i
            for name in PER_SHIP_METRICS:
                out.append({**labels, "sigma_p_m": float(lev),
                            "sigma_psi_deg": float(lev) / REFERENCE_SIGMA_P * REFERENCE_SIGMA_PSI_DEG,
                            "t_after_s": float(t_after), "ship": i, "diverged": int(bool(diverged[b])),
                            "metric": name, "value": float(per[name][b])})
    return out


def write_per_ship(records, path) -> Path:
    """per_ship.csv: every ship's value of every metric (full float precision, ``repr``), so that
    every row of results.csv can be recomputed without running the study (:func:`rows_from_per_ship`)."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=PER_SHIP_COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in records:
            w.writerow({k: (repr(r[k]) if isinstance(r[k], float) else r[k]) for k in PER_SHIP_COLUMNS})
    return path


def rows_from_per_ship(path, timings=None) -> list[dict]:
    """The rows of results.csv recomputed from per_ship.csv (:func:`level_rows` on the committed
    per-ship values), in the file's order of runs and levels.  ``timings``: timings.json's
    ``runs`` list, for ``run_wall_s`` (NaN without it; the per-ship file holds no times)."""
    runs: dict[tuple, dict] = {}
    with Path(path).open(newline="") as f:
        for r in csv.DictReader(f):
            key = (r["case"], r["controller"], r["observer"])
            run = runs.setdefault(key, {"levels": [], "vals": {}, "div": {}, "t_after": float(r["t_after_s"])})
            lev = float(r["sigma_p_m"])
            if lev not in run["levels"]:
                run["levels"].append(lev)
            ship = int(r["ship"])
            run["vals"].setdefault(r["metric"], {})[(lev, ship)] = float(r["value"])
            run["div"][(lev, ship)] = bool(int(r["diverged"]))
    walls = {}
    for t in timings or []:
        walls[(Path(t["preset"]).stem, t["observer"])] = t["wall_s"]
    rows = []
    for (case, controller, observer), run in runs.items():
        levels = run["levels"]
        ships = 1 + max(s for _, s in run["div"])
        order = [(lev, i) for lev in levels for i in range(ships)]
        per = {m: np.array([v[k] for k in order]) for m, v in run["vals"].items()}
        per = {m: per[m] for m in PER_SHIP_METRICS if m in per}
        diverged = np.array([run["div"][k] for k in order])
        wall = walls.get((f"{case}_{controller}", observer), float("nan"))
        rows.extend(level_rows({"case": case, "controller": controller, "observer": observer}, levels, ships,
                               per, diverged, run["t_after"], wall))
    return rows


def _labels(cfg, preset: str) -> tuple[str, str]:
    stem = Path(preset).stem
    case = stem.split("_")[0] if stem.startswith("case") else stem
    return case, cfg.controller.kind


def run_study(spec: StudySpec, device=None, progress: bool = False, log=sys.stderr, per_ship: list | None = None):
    """Every (preset, observer) run of ``spec``; returns (rows, timings, total_s).  ``per_ship``: a
    list that receives every run's per-ship records (:func:`per_ship_records`)."""
    rows, timings = [], []
    t0 = time.perf_counter()
    for preset in spec.presets:
        if not preset_path(preset).is_file():
            raise ConfigError(f"presets: {preset!r} not found at {preset_path(preset)}")
        for observer in spec.observers:
            cell, wall = run_cell(preset, observer, spec.sigma_p, spec.ships, spec.seed, spec.set, device,
                                  progress, per_ship)
            rows.extend(cell)
            timings.append({"preset": preset, "observer": observer, "ships": spec.ships * len(spec.sigma_p),
                            "wall_s": wall})
            print(f"robustness: {preset} {observer}: {spec.ships * len(spec.sigma_p)} ships in {wall:.1f} s",
                  file=log)
    return rows, timings, time.perf_counter() - t0


CSV_COLUMNS = ["case", "controller", "observer", "sigma_p_m", "sigma_psi_deg", "ships", "diverged", "t_after_s",
               "pos_rmse_m", "pos_rmse_m_lo", "pos_rmse_m_hi", "pos_rmse_after_m", "pos_rmse_after_m_lo",
               "pos_rmse_after_m_hi", "psi_rmse_deg", "psi_rmse_deg_lo", "psi_rmse_deg_hi",
               "psi_rmse_after_deg", "psi_rmse_after_deg_lo", "psi_rmse_after_deg_hi",
               "d_pos_rmse_after_m", "d_pos_rmse_after_m_lo", "d_pos_rmse_after_m_hi",
               "d_psi_rmse_after_deg", "d_psi_rmse_after_deg_lo", "d_psi_rmse_after_deg_hi",
               "seen_pos_err_m", "effort", "tv", "tv_lo", "tv_hi", "run_wall_s"]


def write_csv(rows, path) -> Path:
    """Write the study's rows to ``path`` as CSV (:data:`CSV_COLUMNS`); the path."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in CSV_COLUMNS})
    return path


# the tables and figures of the rows above (acship.studies.robustness.report)
from .report import (  # noqa: E402, F401
    markdown_table,
    paired_table,
    plot,
    plot_paired,
    read_csv,
    readme_table,
    replace_block,
)
