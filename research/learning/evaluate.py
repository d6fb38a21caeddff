"""Held-out evaluation of study 4: every controller on the same ships and noise.

Every run here: 32 ships, seed 1000 (never used for tuning or training: the grids of 4a ran on seed 0,
`acship train` on seed 0's episodes 0..19, RL training on seed 0 through its own env resets), episode
10000 (the noise stream `acship evaluate` uses, EVAL_EPISODE_OFFSET), full 30 s.  Ship b therefore sees
the same disturbance noise under every controller (common random numbers, D8 streams), so every pair
of runs is a paired comparison.  Conditions: case1, case2, and each case shifted (Delta x 2, the
eq. 53 part x 2, M x 1.2 via plant.inertia_scale, D1/D7/D8).

    python research/learning/evaluate.py tdc b rl d --out /tmp/learning/eval \
        [--b /tmp/learning/b] [--rl /tmp/learning/rl] [--d-cases 2 1]

Writes OUT/<condition>/<controller>/{config.toml, metrics.json} (and times.csv); a run whose
metrics.json exists is kept (rerun-safe).  analyse.py reads these folders.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import acship
from acship.engine.folders import write_run
from acship.engine.runner import simulate
from acship.training.episodes import EVAL_EPISODE_OFFSET, controller_from_checkpoint, load_checkpoint

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
SEED, SHIPS, EPISODE = 1000, 32, EVAL_EPISODE_OFFSET
SHIFT = ["disturbance.delta_scale=2", "disturbance.deterministic_scale=2", "plant.inertia_scale=1.2"]
CONDITIONS = {"case1": (1, []), "case2": (2, []), "case1-shifted": (1, SHIFT), "case2-shifted": (2, SHIFT)}
PLUGIN = str(HERE / "tracking_target.py")


def tdc_file(kind: str, case: int) -> Path:
    return HERE / f"best_tdc_case{case}.toml" if kind == "best" else ROOT / f"research/configs/case{case}_tdc.toml"


def run(out: Path, name: str, cond: str, path, overrides=(), checkpoint=None, frozen=True, plugins=None):
    folder = out / cond / name
    if (folder / "metrics.json").exists():
        return
    case, shift = CONDITIONS[cond]
    cfg = acship.load_config(str(path), overrides=[*shift, *overrides, "record.trajectories=false"],
                             plugins=plugins, batch=SHIPS, seed=SEED)
    controller = None
    if checkpoint is not None:
        controller = controller_from_checkpoint(cfg, load_checkpoint(checkpoint), frozen)
    t0 = time.perf_counter()
    res = simulate(cfg, controller=controller, episode=EPISODE)
    wall = time.perf_counter() - t0
    write_run(folder, res, {"episode": EPISODE, "condition": cond, "controller": name, "eval_wall_s": wall})
    with open(out / "times.csv", "a") as f:
        f.write(f"{cond},{name},{wall:.1f}\n")
    print(f"{cond}/{name}: {wall:.1f} s, RMSE x after 5 s {res.aggregate['rmse_x_after']['mean']:.4g}",
          file=sys.stderr, flush=True)


def group_tdc(out, args):
    for cond, (case, _) in CONDITIONS.items():
        for kind in ("paper", "best"):
            run(out, f"tdc-{kind}", cond, tdc_file(kind, case))


def group_b(out, args):
    """AC-TDC after acship train, on its case nominal and shifted: frozen (first, cheapest), then still
    learning, then the same config from its initial weights (one online episode, the paper's setting)."""
    trained = sorted(p for p in Path(args.b).glob("case*_*_*") if (p / "checkpoints/final.pt").exists())
    jobs = []
    for p in trained:
        case, tde, gain = p.name.split("_")
        c = int(case[-1])
        sets = [f"controller.tde_recursion={tde}", f"controller.learner.gain={gain}"]
        cfgf = ROOT / f"research/configs/case{c}_actdc.toml"
        ck = p / "checkpoints/final.pt"
        for cond in (f"case{c}", f"case{c}-shifted"):
            jobs += [(0, f"actdc-{tde}-{gain}-trained-frozen", cond, cfgf, sets, ck, True),
                     (1, f"actdc-{tde}-{gain}-trained-learning", cond, cfgf, sets, ck, False),
                     (2, f"actdc-{tde}-{gain}-fresh", cond, cfgf, sets, None, False)]
    for _, name, cond, cfgf, sets, ck, frozen in sorted(jobs, key=lambda j: j[0]):
        run(out, name, cond, cfgf, sets, checkpoint=ck, frozen=frozen)


def group_rl(out, args):
    """Every policy (<algo>_<paper|best|direct>_<case1|case2|mixed>_s<seed>) on every condition, its
    residual on that condition's case's TDC (paper, or the best of 4a for that case; a mixed-trained
    policy therefore runs on each case's own gains, as it was trained)."""
    runs = sorted(p for p in Path(args.rl).glob("*_*_*_s*") if (p / "model_final.zip").exists())
    for cond, (case, _) in CONDITIONS.items():
        for p in runs:
            algo, tdc, _, _ = p.name.split("_")
            params = f'controller.params={{checkpoint = "{(p / "model_final.zip").resolve()}"}}'
            run(out, p.name, cond, tdc_file("best" if tdc == "best" else "paper", case),
                ["controller.kind=policy", params])


def group_d(out, args):
    """The 4d variant from its initial weights (one online episode), D16 applied x D17 mbar, case 2;
    its pair is group b's actdc-applied-mbar-fresh (same config but the critic target)."""
    sets = ["controller.tde_recursion=applied", "controller.learner.gain=mbar",
            "controller.learner.critic_target=hdp-tracking"]
    for c in args.d_cases:
        run(out, "actdc-applied-mbar-tracking-fresh", f"case{c}", ROOT / f"research/configs/case{c}_actdc.toml",
            sets, plugins=[PLUGIN])
        # its pair (group b runs it too, when case c's applied/mbar config was trained)
        run(out, "actdc-applied-mbar-fresh", f"case{c}", ROOT / f"research/configs/case{c}_actdc.toml", sets[:2])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("groups", nargs="+", choices=["tdc", "b", "rl", "d"])
    ap.add_argument("--out", default="/tmp/learning/eval")
    ap.add_argument("--b", default="/tmp/learning/b")
    ap.add_argument("--rl", default="/tmp/learning/rl")
    ap.add_argument("--d-cases", type=int, nargs="+", default=[2, 1])
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for g in args.groups:
        t0 = time.perf_counter()
        {"tdc": group_tdc, "b": group_b, "rl": group_rl, "d": group_d}[g](out, args)
        print(f"group {g}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
