#!/usr/bin/env python3
"""The measurement-robustness study, one command (thin: the work is in acship.studies.robustness.study).

    .venv/bin/python scripts/robustness.py [--spec research/robustness/study.toml] [--out research/robustness]
                                           [--ships N] [--quick]

Writes results.csv, results.md, per_ship.csv (every ship's metrics), environment.json (versions, CPU,
command), rmse_vs_noise.png, paired_change.png and timings.json under --out.  ``--replot`` recomputes
results.csv and the table and figures from per_ship.csv; ``--readme`` writes the tables of
research/robustness/README.md from the committed per_ship.csv files.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from acship.config import ConfigError  # noqa: E402
from acship.studies.robustness import study as rb  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "research" / "robustness" / "study.toml"))
    ap.add_argument("--out", default=str(ROOT / "research" / "robustness"))
    ap.add_argument("--ships", type=int, default=None, help="ships per noise level (overrides the spec)")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--device", choices=("cpu", "cuda"), default=None)
    ap.add_argument("--quick", action="store_true",
                    help="3 ships, 3 s episodes (metrics after 1 s): a smoke run of the same code")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--replot", action="store_true",
                    help="recompute results.csv, the table and the figures from --out/per_ship.csv "
                         "(from --out/results.csv where there is no per_ship.csv)")
    ap.add_argument("--readme", action="store_true",
                    help="write the tables of research/robustness/README.md from its per_ship.csv files")
    args = ap.parse_args(argv)
    if args.readme:
        try:
            update_readme(ROOT / "research" / "robustness")
        except ConfigError as exc:
            print(f"robustness: {exc}", file=sys.stderr)
            return 2
        return 0
    if args.replot:
        out = Path(args.out)
        if (out / "per_ship.csv").is_file():
            rows = rb.rows_from_per_ship(out / "per_ship.csv", _timings(out))
            rb.write_csv(rows, out / "results.csv")
        else:
            rows = rb.read_csv(out / "results.csv")
        (out / "results.md").write_text(rb.markdown_table(rows))
        rb.plot(rows, out / "rmse_vs_noise.png")
        rb.plot_paired(rows, out / "paired_change.png")
        return 0
    try:
        spec = rb.StudySpec.load(args.spec)
        if args.ships is not None:
            spec.ships = args.ships
        if args.seed is not None:
            spec.seed = args.seed
        if args.quick:
            spec.ships, spec.set = 3, [*spec.set, "sim.duration=3.0", "metrics.t_after=1.0"]
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        env = _environment(args.spec, argv)   # before the run: the commit it starts from
        per_ship: list = []
        rows, timings, total = rb.run_study(spec, args.device, args.progress, per_ship=per_ship)
    except ConfigError as exc:
        print(f"robustness: {exc}", file=sys.stderr)
        return 2
    rb.write_csv(rows, out / "results.csv")
    rb.write_per_ship(per_ship, out / "per_ship.csv")
    (out / "environment.json").write_text(json.dumps(env, indent=1) + "\n")
    (out / "results.md").write_text(rb.markdown_table(rows))
    rb.plot(rows, out / "rmse_vs_noise.png")
    rb.plot_paired(rows, out / "paired_change.png")
    (out / "timings.json").write_text(json.dumps({"runs": timings, "total_s": total,
                                                  "ships_per_level": spec.ships}, indent=1))
    print(f"robustness: {len(rows)} rows in {total:.0f} s -> {out}", file=sys.stderr)
    return 0


def _timings(out: Path):
    p = out / "timings.json"
    return json.loads(p.read_text())["runs"] if p.is_file() else None


def _environment(spec: str, argv) -> dict:
    """What produced the results: versions, CPU, torch threads and the command."""
    import torch

    from acship._version import environment

    args = sys.argv[1:] if argv is None else list(argv)
    try:
        spec = str(Path(spec).resolve().relative_to(ROOT))
    except ValueError:
        pass
    return {"environment": environment(), "torch_threads": torch.get_num_threads(), "spec": spec,
            "command": " ".join(["python scripts/robustness.py", *args])}


def update_readme(folder: Path) -> Path:
    """README.md's generated blocks: ``results`` (per_ship.csv of the study), ``supplement``
    (ekf_q3/per_ship.csv, the levels 0.05 and 0.1 m), ``timings`` (timings.json) and
    ``environment`` (environment.json)."""
    readme = folder / "README.md"
    text = readme.read_text()
    for key, sub in (("results", folder), ("supplement", folder / "ekf_q3")):
        p = sub / "per_ship.csv"
        if not p.is_file():
            raise ConfigError(f"{p}: missing; run the study's command first (README, How to run)")
        rows = rb.rows_from_per_ship(p, _timings(sub))
        body = rb.readme_table(rows) if key == "results" else rb.paired_table(rows)
        text = rb.replace_block(text, key, body)
    runs = _timings(folder) or []
    walls = {(t["preset"], t["observer"]): t["wall_s"] for t in runs}
    presets = list(dict.fromkeys(t["preset"] for t in runs))
    observers = list(dict.fromkeys(t["observer"] for t in runs))
    body = ["| preset | " + " | ".join(f"{o} (s)" for o in observers) + " |",
            "|---|" + "---|" * len(observers)]
    body += [f"| {p} | " + " | ".join(f"{walls[(p, o)]:.1f}" if (p, o) in walls else "-" for o in observers) + " |"
             for p in presets]
    text = rb.replace_block(text, "timings", "\n".join(body) + "\n")
    env = json.loads((folder / "environment.json").read_text())
    e = env["environment"]
    pk = ", ".join(f"{k} {v}" for k, v in e["packages"].items())
    line = (f"Produced by `{env['command']}` with python {e['python']}, acship {e['acship']} "
            f"(commit {e['acship_commit'] or 'none'}), {pk}; {e['cpu']} ({e['cpus']} CPUs), "
            f"{env['torch_threads']} torch thread(s).\n")
    text = rb.replace_block(text, "environment", line)
    readme.write_text(text)
    return readme


if __name__ == "__main__":
    sys.exit(main())
