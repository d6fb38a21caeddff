"""``acship tune CONFIG --space SPACE.toml --budget N --out DIR``: thin; the tuners are acship.tuning."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from ..errors import ConfigError


def add_parser(sp, sub, examples, plugin, quiet) -> None:
    """The ``tune`` sub-command's parser."""
    p = sub(sp, "tune", "tune a controller's parameters over a search space on tuning ships (docs/TUNING.md)",
            examples("acship tune research/configs/case1_tdc.toml --space research/leaderboard/spaces/tdc.toml "
                     "--budget 200 --out runs/tune_tdc",
                     "acship tune research/configs/case1_tdc.toml --space research/leaderboard/spaces/tdc.toml "
                     "--budget 20 --method gradient --out runs/tune_tdc_grad"))
    p.add_argument("config", help="TOML config of the controller to tune (e.g. research/configs/case1_tdc.toml)")
    p.add_argument("--space", required=True, help="search space TOML: parameters, cost, tuning seeds (required)")
    p.add_argument("--budget", type=int, required=True, help="trials (Optuna) or steps (gradient); each spends "
                   "the space's tuning.ships ship-episodes (required)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder: study.db, tuned.toml, tuning.json "
                   "(required; an Optuna study there is resumed)")
    p.add_argument("--method", choices=("optuna", "gradient"), default="optuna", help="the tuner")
    p.add_argument("--lr", type=float, default=0.1, help="Adam's step on theta (gradient)")
    p.add_argument("--duration", type=float, default=None,
                   help="episode length of the gradient steps in s (default: the config's sim.duration)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field before tuning (repeatable; default: none)")
    plugin(p)
    quiet(p)


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)   # as open() would make it, not mkstemp's 0600
    os.replace(tmp, path)


def cmd_tune(args) -> int:
    """``acship tune``: search a controller's gains over a space and write the best config; exit status."""
    import sys

    from ..config import load_config
    from ..config.load import config_to_dict, config_to_toml
    from ..tuning import apply_values, load_space

    if args.budget is None or args.budget < 1:
        raise ConfigError(f"--budget: expected an integer >= 1, got {args.budget}")
    if args.method == "optuna":
        from ..tuning.optuna_tuner import require_optuna

        require_optuna()
    if args.lr <= 0 or (args.duration is not None and args.duration <= 0):
        raise ConfigError("--lr and --duration must be > 0")
    cfg = load_config(args.config, args.set, plugins=args.plugin)
    space = load_space(args.space, cfg)
    if args.method == "gradient":
        from ..tuning.gradient import check_gradient_space

        check_gradient_space(space)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a file; expected a folder")
    cfg_dict = config_to_dict(cfg)
    out.mkdir(parents=True, exist_ok=True)
    def progress(line: str) -> None:
        print(f"\rtune: {line}", end="", file=sys.stderr, flush=True)

    progress = progress if not args.no_progress and sys.stderr.isatty() else None
    if args.method == "optuna":
        from ..tuning.optuna_tuner import tune_optuna

        summary = tune_optuna(cfg_dict, space, args.budget, out, progress=progress)
    else:
        from ..tuning.gradient import tune_gradient

        summary = tune_gradient(cfg_dict, space, args.budget, lr=args.lr, duration=args.duration, progress=progress)
    if progress is not None:
        print(file=sys.stderr)
    tuned = load_config(apply_values(cfg_dict, space, summary["best_params"]))
    overrides = []
    tuned_dict = config_to_dict(tuned)
    for key in dict.fromkeys(p.key for p in space.params):
        node = tuned_dict
        for part in key.split("."):
            node = node[part]
        overrides.append(f"{key}={json.dumps(node)}")
    summary.update({"config": str(args.config), "space": str(args.space), "controller": cfg.controller.kind,
                    "tuning_seeds": space.seeds, "ships": space.ships, "cost": space.cost,
                    "overrides": overrides, "plugins": list(args.plugin)})
    _write_atomic(out / "tuning.json", json.dumps(summary, indent=2, default=float) + "\n")
    meta = {"tuned_by": summary["method"], "best_value": summary["best_value"], "space": str(args.space),
            "tuning_seeds": space.seeds, "ship_episodes": summary["ship_episodes"]}
    _write_atomic(out / "tuned.toml", config_to_toml(tuned, extra=meta))
    unit = "steps" if summary["method"] == "gradient" else "trials"
    print(f"tune: {summary['method']} best cost {summary['best_value']:.5g} after {summary['trials']} {unit} "
          f"({summary['ship_episodes']} ship-episodes, {summary['wall_s']:.1f} s): "
          + ", ".join(f"{k} = {v:.5g}" for k, v in summary["best_params"].items()))
    print(f"tune: wrote {out / 'tuned.toml'} and {out / 'tuning.json'}")
    return 0
