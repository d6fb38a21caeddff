"""Study 4a: pick the best TDC of each case's grid sweep and write it as a run config.

Reads OUT/a_case{1,2}/results.csv (the sweeps of a_tdc_grid_case{1,2}.toml on the tuning seed 0),
keeps the cells whose mean effort (h sum ||U||^2, D31) is no more than the paper TDC's
(Kp = Kd = 2, Mbar = the preset's, D12) and none of whose ships diverged, and takes the one with
the lowest mean position RMSE after 5 s (D31).  Writes research/learning/best_tdc_case{1,2}.toml
(base = the case's TDC preset plus the chosen kp, kd, mbar), research/learning/rl_best_case{1,2}.toml
(the learning config rl_case{1,2}.toml with the same gains, for study 4c) and results/a/grid_case{1,2}.csv
(the Pareto front of error against effort, and the choice).

    python research/learning/tune_tdc.py /tmp/learning
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PRESET_MBAR = {1: [1.0, 1.0, 1.0], 2: [0.5, 0.4, 0.6]}   # D12


def read(path):
    cells = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            c = cells.setdefault(r["cell"], {"kp": float(r["controller.kp"]), "kd": float(r["controller.kd"]),
                                             "f": float(r["mbar_f"])})
            c[r["metric"]] = float(r["mean"]) if r["status"] == "ok" else float("nan")
    return list(cells.values())


#: the grid's per-ship metrics kept in results/a/per_ship_case{1,2}.csv (the columns of grid_case*.csv)
GRID_METRICS = ("rmse_pos_after", "rmse_psi_after", "effort_all", "tv_all", "diverged_frac")


def write_grid_per_ship(sweep_csv: Path, path: Path) -> Path:
    """results/a/per_ship_case<c>.csv: every grid cell's ships (kp, kd, mbar_f, ship, one column per
    :data:`GRID_METRICS`), from the sweep's per_ship.csv, rounded to 7 significant digits (the
    committed file stays small; every mean of grid_case*.csv, printed to 5-6 digits, is recomputed
    from it); empty for a diverged ship."""
    acc: dict = {}
    with open(sweep_csv, newline="") as f:
        for r in csv.DictReader(f):
            if r["metric"] in GRID_METRICS:
                key = (float(r["controller.kp"]), float(r["controller.kd"]), float(r["mbar_f"]), int(r["ship"]))
                acc.setdefault(key, {})[r["metric"]] = "" if r["value"] == "" else f"{float(r['value']):.7g}"
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["kp", "kd", "mbar_f", "ship", *GRID_METRICS])
        for key in sorted(acc):
            w.writerow([*key, *(acc[key].get(m, "") for m in GRID_METRICS)])
    return path


def main(root):
    out = HERE / "results" / "a"
    out.mkdir(parents=True, exist_ok=True)
    for case in (1, 2):
        ps = Path(root) / f"a_case{case}" / "per_ship.csv"
        if ps.is_file():
            write_grid_per_ship(ps, out / f"per_ship_case{case}.csv")
        cells = read(Path(root) / f"a_case{case}" / "results.csv")
        paper = next(c for c in cells if c["kp"] == 2 and c["kd"] == 2 and c["f"] == 1)
        ok = [c for c in cells if c["diverged_frac"] == 0 and c["effort_all"] <= paper["effort_all"]]
        best = min(ok, key=lambda c: c["rmse_pos_after"])
        front = [c for c in cells if c["diverged_frac"] == 0 and not any(
            o["rmse_pos_after"] < c["rmse_pos_after"] and o["effort_all"] < c["effort_all"] for o in cells
            if o["diverged_frac"] == 0)]
        with open(out / f"grid_case{case}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["kp", "kd", "mbar_f", "rmse_pos_after", "rmse_psi_after", "effort_all", "tv_all",
                        "diverged_frac", "pareto", "within_paper_effort", "chosen", "paper"])
            for c in sorted(cells, key=lambda c: (c["kp"], c["kd"], c["f"])):
                w.writerow([c["kp"], c["kd"], c["f"], f"{c['rmse_pos_after']:.5g}", f"{c['rmse_psi_after']:.5g}",
                            f"{c['effort_all']:.6g}", f"{c['tv_all']:.6g}", c["diverged_frac"], int(c in front),
                            int(c in ok), int(c is best), int(c is paper)])
        mbar = [round(best["f"] * m, 6) for m in PRESET_MBAR[case]]
        (HERE / f"best_tdc_case{case}.toml").write_text(
            f"# Study 4a: the best TDC of a_tdc_grid_case{case}.toml (tuning seed 0, 16 ships), written by\n"
            f"# tune_tdc.py: lowest position RMSE after 5 s at no more effort than the paper TDC\n"
            f"# (paper: rmse_pos_after {paper['rmse_pos_after']:.4g} m, effort {paper['effort_all']:.5g};"
            f" chosen: {best['rmse_pos_after']:.4g} m, {best['effort_all']:.5g}).\n"
            f'base = "../configs/case{case}_tdc.toml"\nname = "best_tdc_case{case}"\n\n[controller]\n'
            f"kp = [{best['kp']}, {best['kp']}, {best['kp']}]\nkd = [{best['kd']}, {best['kd']}, {best['kd']}]\n"
            f"mbar = {mbar}   # {best['f']} x the preset's (D12)\n")
        (HERE / f"rl_best_case{case}.toml").write_text(
            f"# Study 4c: the learning config of case {case} (rl_case{case}.toml) with the best TDC of study 4a\n"
            f"# (best_tdc_case{case}.toml), written by tune_tdc.py; the residual policies 'on the best TDC'\n"
            f"# train on it (c_train_rl.sh; rl_mixed_best.toml mixes both cases' files).\n"
            f'base = "rl_case{case}.toml"\nname = "rl_best_case{case}"\n\n[controller]\n'
            f"kp = [{best['kp']}, {best['kp']}, {best['kp']}]\nkd = [{best['kd']}, {best['kd']}, {best['kd']}]\n"
            f"mbar = {mbar}   # {best['f']} x the preset's (D12)\n")
        print(f"case{case}: paper {paper['rmse_pos_after']:.4g} m / {paper['effort_all']:.5g}; best kp {best['kp']} "
              f"kd {best['kd']} f {best['f']}: {best['rmse_pos_after']:.4g} m / {best['effort_all']:.5g}; "
              f"{len(ok)} cells within the paper's effort, {len(front)} on the Pareto front")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/tmp/learning")
