"""The learning-at-sea study: does any learner beat the best classical controller on a realistic ship?

One plan, two sizes (``study.toml``): ``quick`` runs every training path and every evaluation once at toy
budgets (CI; it reaches no verdict and says so), ``full`` is the study.  Steps, each rerun-safe (a run whose
output exists is kept):

1. **baseline**: every classical entry of the leaderboard (research/leaderboard/entries.toml, the entries whose
   controller does not learn) on every scenario, on the held-out ships; the best per scenario is the one of
   lowest mean leaderboard cost (docs/TUNING.md), as the leaderboard ranks them.
2. **train**: every learner x {without, with domain randomisation} x training seed on every scenario it is
   planned for: AC-TDC (``acship train``), PPO and SAC residual and direct (``acship rl train``), APG residual and
   direct (``acship apg train``).  A learner trains in the scenario's world less what it cannot know or its
   trainer cannot model (:func:`training_set`); with randomisation it adds ``randomise.kind = "uniform"`` at the
   default ranges (docs/RANDOMISATION.md).
3. **evaluate**: every trained learner on its scenario's held-out ships (seed 1000, episode 10000, the same
   ships and noise as the baseline: paired), through ``simulate`` with the scenario's whole world.
4. **analyse**: per scenario and learner the paired difference to the scenario's best classical controller in
   position RMSE after t_a, effort and input total variation (mean and 95% Student-t interval over ships);
   "beats" = resolved lower position RMSE on every scenario at no resolved higher effort and no resolved higher
   total variation.  ``quick`` writes the tables and no verdict.

Tuning and training use seeds 0, 1, 2 (the leaderboard's tuning used 0 and 1); the evaluation seed 1000 is
used by nothing else.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
SCENARIOS = HERE / "scenarios"
EVAL_SEED = 1000
EVAL_EPISODE = 10_000
#: the training configs of each learner family (their [rl] / [apg] tables and base cases)
RL_CONFIG = ROOT / "research" / "learning" / "rl_case1.toml"
APG_CONFIG = ROOT / "research" / "apg" / "apg_case1.toml"
#: the leaderboard's entries: the classical ones are the baseline (:func:`baseline`)
ENTRIES = ROOT / "research" / "leaderboard" / "entries.toml"
#: AC-TDC on a scenario: its config with the paper's learner (Table 2; D16 own, D17 inverse, the first study's
#: best AC-TDC configs, research/learning/README.md 4b)
ACTDC = ['controller.kind="actdc"']
#: the classical entry the residual learners and AC-TDC start from (the paper's TDC, D12 gains)
BASE_LAW = "tdc-paper"
#: the metrics of the verdict: (key of acship.leaderboard.board.per_ship, label)
VERDICT_METRICS = (("rmse_pos_after", "position RMSE after t_a (m)"), ("effort_all", "effort"),
                   ("tv_all", "input total variation"))


@dataclass
class Mode:
    """The budgets of one size of the study (``study.toml``)."""

    name: str
    ships: int
    duration: float
    t_after: float
    scenarios: list
    train_scenarios: list
    seeds: list
    learners: list
    baseline_entries: list
    actdc_episodes: int
    actdc_ships: int
    rl_steps: dict
    rl_envs: dict
    rl_set: list = field(default_factory=list)
    apg_iterations: int = 1
    apg_set: list = field(default_factory=list)
    verdict: bool = False
    #: the randomisation settings trained: False (none), True (the default ranges)
    dr: list = field(default_factory=lambda: [False, True])
    #: evaluate every training run on every scenario of ``scenarios`` (True), or only on the scenarios whose
    #: training world it is (False)
    transfer: bool = False
    #: the plan's name in the verdict's wording (``full``: the whole study)
    plan: str = ""
    #: evaluate each run on its scenarios in the order of ``scenarios`` and stop at the first where it is
    #: resolved behind that scenario's best classical controller in position RMSE: it cannot beat, so the
    #: verdict is the one the whole evaluation gives; the tables lack the evaluations it did not need
    decide_early: bool = False
    #: runs left out of the plan (cut for compute, and said so in the verdict): ``<learner>-<dr|nodr>`` (every
    #: seed) or a run name ``<learner>-<dr|nodr>-s<seed>`` (:func:`run_name`)
    leave_out: list = field(default_factory=list)

    def planned(self, learner: str, dr: bool, seed: int) -> bool:
        """Whether the run of ``learner``, randomisation ``dr`` and ``seed`` is in the plan (not left out)."""
        name = run_name(learner, dr, seed)
        return name not in self.leave_out and name.rsplit("-", 1)[0] not in self.leave_out


def load_mode(name: str, path: Path = HERE / "study.toml") -> Mode:
    """The ``[mode.NAME]`` table of ``study.toml`` as a :class:`Mode`."""
    data = tomllib.loads(path.read_text())["mode"]
    if name not in data:
        raise SystemExit(f"--plan: {name!r} is not a mode of {path}; allowed: {', '.join(data)}")
    try:
        mode = Mode(name=name, **data[name])
    except TypeError as exc:
        raise SystemExit(f"{path}: [mode.{name}]: {exc}") from None
    if not isinstance(mode.dr, list) or not mode.dr or not all(isinstance(x, bool) for x in mode.dr):
        raise SystemExit(f"{path}: [mode.{name}] dr: expected a non-empty list of true/false (without and with "
                         f"domain randomisation), got {mode.dr!r}")
    known = [e["name"] for e in tomllib.loads(ENTRIES.read_text()).get("entry", [])]
    bad = [e for e in mode.baseline_entries if e not in known]
    if bad:
        raise SystemExit(f"{path}: [mode.{name}] baseline_entries: {bad[0]!r} is not an entry of {ENTRIES}; "
                         f"known: {', '.join(known)}")
    runs = {run_name(lr, d, s) for lr in mode.learners for d in mode.dr for s in mode.seeds}
    bad = [x for x in mode.leave_out if x not in runs and x not in {r.rsplit("-", 1)[0] for r in runs}]
    if bad:
        raise SystemExit(f"{path}: [mode.{name}] leave_out: {bad[0]!r} is not a run (<learner>-<dr|nodr>[-s<seed>]) "
                         f"of the plan's learners, dr and seeds")
    if mode.transfer and len(mode.train_scenarios) != 1:
        raise SystemExit(f"{path}: [mode.{name}] transfer = true evaluates every run on every scenario: it needs "
                         f"exactly one train scenario (got {len(mode.train_scenarios)})")
    return mode


# --------------------------------------------------------------------------- configs
def scenario(name: str):
    """A scenario of research/learning_at_sea/scenarios/ (the leaderboard's format and loader)."""
    from acship.leaderboard.spec import load_scenario

    return load_scenario(name, SCENARIOS)


def window(mode: Mode) -> list:
    """The episode length and metric window of the mode."""
    return [f"sim.duration={mode.duration}", f"metrics.t_after={mode.t_after}"]


#: what a learner's trainer does not model, reset for its training (it meets these at evaluation): the PPO/SAC
#: environment (acship.rl.core.ShipBatch) observes the true state and refuses sensors; the APG rollout
#: (acship.apg.rollout) steps ideal actuators in the paper's sea; AC-TDC trains on the runner, which models all
UNMODELLED = {
    "actdc": [],
    "ppo": ["sensors={}", "estimator={}"],
    "sac": ["sensors={}", "estimator={}"],
    "apg": ['actuators.kind="ideal"', "actuators.params={}", 'sea.kind="paper"', "sea.params={}"],
}
#: the true ship's shift is never trained on: a learner is given the nominal model, and meets the shift
NOMINAL = ['randomise.kind="none"', "randomise.params={}"]
DR = ['randomise.kind="uniform"', "randomise.params={}"]


def training_set(sc, learner: str, dr: bool = False) -> list:
    """The overrides a learner trains under, after the scenario's own: the shift reset (:data:`NOMINAL`), what
    its trainer does not model reset (:data:`UNMODELLED`), and with ``dr`` the default randomisation."""
    return [*sc.set, *NOMINAL, *UNMODELLED[learner.split("-")[0]], *(DR if dr else [])]


def learning_config(sc, learner: str, folder: Path) -> Path:
    """The training config file of a PPO/SAC or APG learner on a scenario: ``base =`` the scenario's config and
    the ``[rl]`` / ``[apg]`` table of research/learning/rl_case1.toml / research/apg/apg_case1.toml."""
    import tomli_w

    src = APG_CONFIG if learner.startswith("apg") else RL_CONFIG
    table = "apg" if learner.startswith("apg") else "rl"
    data = {"base": str(Path(sc.base).resolve()), "name": f"{sc.name}-{learner}",
            table: tomllib.loads(src.read_text())[table]}
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{sc.name}-{table}.toml"
    text = tomli_w.dumps(data)
    if not path.exists() or path.read_text() != text:     # two parts of a plan run at once read it: write it whole
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    return path


def training_world(mode: Mode, learner: str, sc, dr: bool, seed: int, folder: Path) -> dict:
    """The resolved training config of one run, as the trainer reads it: the run config (every key, less
    ``name`` and ``description``, which differ between scenarios that train alike), the learner, the seed, the
    randomisation and the budget.  Two scenarios whose runs have equal worlds share one training run."""
    from acship.config.load import config_to_dict

    sets = [*training_set(sc, learner, dr), *window(mode)]
    if learner == "actdc":
        import acship

        cfg = acship.load_config(sc.base, [*ACTDC, *sets, f"batch={mode.actdc_ships}", f"seed={seed}"])
        table = {"episodes": mode.actdc_episodes, "ships": mode.actdc_ships}
    elif learner.startswith(("ppo", "sac")):
        from acship.rl.configs import load_learning_config

        algo = learner.split("-")[0]
        cfg, rl = load_learning_config(learning_config(sc, learner, folder), [*sets, *mode.rl_set], seed=seed)
        table = {"rl": rl, "steps": mode.rl_steps[algo], "envs": mode.rl_envs[algo]}
    elif learner.startswith("apg"):
        from acship.apg.train import load_training_config

        kind = learner.split("-")[1]
        cfg, st = load_training_config(learning_config(sc, learner, folder),
                                       [*sets, f'apg.env.mode="{kind}"', *mode.apg_set], seed=seed,
                                       iterations=mode.apg_iterations)
        table = {"apg": st.to_dict(), "iterations": mode.apg_iterations}
    else:
        raise SystemExit(f"study.toml: learner {learner!r} is not one of actdc, ppo-*, sac-*, apg-*")
    run = config_to_dict(cfg)
    for k in ("name", "description"):
        run.pop(k, None)
    return {"learner": learner, "seed": seed, "dr": bool(dr), "trainer": table, "run": run}


def training_key(world: dict) -> str:
    """The hash of a training world (:func:`training_world`): sha256 of its canonical JSON, 12 hex digits.  Empty
    tables are left out of the hash (:func:`_drop_empty`): an empty table is the config's default, so a world
    keeps its key when the config gains a new table whose default is empty."""
    import hashlib

    text = json.dumps(_drop_empty(world), sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _drop_empty(d):
    """``d`` with its empty tables (``{}``) left out, at every depth; a table emptied that way is left out too."""
    if isinstance(d, dict):
        out = {k: _drop_empty(v) for k, v in d.items()}
        return {k: v for k, v in out.items() if v != {}}
    return d


def run_name(learner: str, dr: bool, seed: int) -> str:
    """``<learner>-<dr|nodr>-s<seed>``."""
    return f"{learner}-{'dr' if dr else 'nodr'}-s{seed}"


# --------------------------------------------------------------------------- steps
def baseline(mode: Mode, out: Path, log, only=None) -> dict:
    """Step 1: the classical entries on every scenario (``only``: on these); {scenario: {entry: per-ship
    values}}.  Every classical entry of research/leaderboard/entries.toml (:func:`classical`; or, where the
    mode names them, ``baseline_entries``) runs on every scenario of the study: an entry's ``scenarios = [...]``
    list names the leaderboard's scenarios (where the board runs it), not the study's, which are its own, so the
    study does not read it (the board runs MPC on the ideal cases only for its cost, not because it cannot run
    on the others)."""
    from acship.control.base import CONTROLLERS
    from acship.leaderboard.board import build_config
    from acship.leaderboard.spec import load_entries

    entries = [e for e in load_entries(ENTRIES)
               if not mode.baseline_entries or e.name in mode.baseline_entries]
    res = {}
    for sc_name in (mode.scenarios if only is None else only):
        sc = scenario(sc_name)
        sc.set = [*sc.set, *window(mode)]
        res[sc_name] = {}
        for e in entries:
            e.plugins = [str(ROOT / p) for p in e.plugins]
            e.tuned = {k: str(ROOT / v) for k, v in e.tuned.items()}
            if e.plugins:
                from acship.config.plugins import load_plugins

                load_plugins(e.plugins)
            if not classical(e, CONTROLLERS):
                continue
            cfg, _ = build_config(sc, e, mode.ships, EVAL_SEED)
            res[sc_name][e.name] = evaluate(cfg, out / "eval" / sc_name / e.name, log)
    return res


def classical(entry, controllers) -> bool:
    """Whether a leaderboard entry is a classical controller: its controller does not learn, and it runs no trained
    policy or checkpoint (``controller.kind = "policy"``, ``[entry.weights]`` or ``[entry.case_set]``: the RL and
    AC-TDC learners of the board, which are this study's learners, not its baseline)."""
    if entry.kind == "policy" or entry.weights or entry.case_set:
        return False
    return not controllers.get(entry.kind).learns


def evaluate(cfg, folder: Path, log, controller=None, cached_only: bool = False) -> dict | None:
    """One held-out run (seed 1000, episode 10000); its per-ship values, cached in ``folder/values.json``
    (``cached_only``: the cached values of this config, or None where there are none)."""
    from acship.config.load import config_to_toml
    from acship.engine.runner import simulate
    from acship.leaderboard.board import per_ship

    f = folder / "values.json"
    if f.exists() and (folder / "config.toml").exists() and _comparable(tomllib.loads(
            (folder / "config.toml").read_text())) == _comparable(tomllib.loads(config_to_toml(cfg))):
        return {k: np.asarray(v, dtype=float) for k, v in json.loads(f.read_text())["values"].items()}
    if cached_only:
        return None
    if f.exists():
        log(f"re-evaluating {folder}: its config.toml is not this run's config (an entry or its gains changed)")
    t0 = time.perf_counter()
    res = simulate(cfg, controller=controller, episode=EVAL_EPISODE)
    wall = time.perf_counter() - t0
    vals = per_ship(res)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.toml").write_text(config_to_toml(cfg))
    f.write_text(json.dumps({"wall_s": wall, "ship_steps": cfg.batch * cfg.steps,
                             "values": {k: np.asarray(v, dtype=float).tolist() for k, v in vals.items()}}))
    log(f"evaluated {folder.relative_to(folder.parents[2])}: {wall:.1f} s")
    return vals


def _comparable(d):
    """A resolved config as compared for the evaluation cache: empty tables dropped, ``name`` dropped, plugin
    files by their file name (the same plugin in another checkout)."""
    if isinstance(d, dict):
        out = {k: _comparable(v) for k, v in d.items() if k not in ("name", "meta")}
        if isinstance(out.get("plugins"), list):
            out["plugins"] = [Path(str(x)).name for x in out["plugins"]]
        return {k: v for k, v in out.items() if v != {}}
    return d


def train(mode: Mode, learner: str, sc, dr: bool, seed: int, folder: Path, log) -> dict:
    """Step 2: one training run into ``folder``; returns {"wall_s", "ship_steps", "policy"} (cached)."""
    done = folder / "study_train.json"
    if done.exists():
        return json.loads(done.read_text())
    sets = [*training_set(sc, learner, dr), *window(mode)]
    t0, c0 = time.perf_counter(), time.process_time()
    if learner == "actdc":
        from acship.cli import main

        sets = [*ACTDC, *sets]
        argv = ["train", sc.base, "--episodes", str(mode.actdc_episodes),
                "--out", str(folder), "--no-progress", "--force", "--set", f"batch={mode.actdc_ships}",
                "--set", f"seed={seed}"]
        for s in sets:
            argv += ["--set", s]
        if main(argv) != 0:
            raise RuntimeError(f"acship train failed for {folder}")
        steps = mode.actdc_episodes * mode.actdc_ships * _steps(mode)
        policy = str(folder / "checkpoints" / "final.pt")
    elif learner.startswith(("ppo", "sac")):
        from acship.rl.train import train as rl_train

        algo, kind = learner.split("-")
        n = mode.rl_steps[algo]
        config = learning_config(sc, learner, folder.parent / "configs")
        rl_train(config, folder, algo=algo, mode=kind, steps=n, envs=mode.rl_envs[algo], seed=seed,
                 overrides=[*sets, *mode.rl_set], force=True, progress=False)
        steps, policy = n, str(folder / "policy.toml")
    elif learner.startswith("apg"):
        from acship.apg.train import train as apg_train

        kind = learner.split("-")[1]
        config = learning_config(sc, learner, folder.parent / "configs")
        apg_train(config, folder, iterations=mode.apg_iterations, seed=seed, force=True,
                  overrides=[*sets, f'apg.env.mode="{kind}"', *mode.apg_set])
        cfg_apg = tomllib.loads((folder / "config.toml").read_text())
        steps = mode.apg_iterations * int(cfg_apg["apg"]["ships"]) * _steps(mode)
        policy = str(folder / "policy.toml")
    else:
        raise SystemExit(f"study.toml: learner {learner!r} is not one of actdc, ppo-*, sac-*, apg-*")
    info = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "ship_steps": int(steps),
            "policy": policy, "trained_on": sc.name}
    done.write_text(json.dumps(info))
    log(f"trained {folder.name} on {sc.name}: {info['wall_s']:.1f} s, {steps} ship-steps")
    return info


def _steps(mode: Mode) -> int:
    return int(round(mode.duration / 0.02))


def evaluate_learner(mode: Mode, learner: str, sc, info: dict, folder: Path, log, cached_only: bool = False):
    """Step 3: a trained learner on the scenario's held-out ships, in the scenario's whole world (``cached_only``:
    its cached values, or None; :func:`evaluate`)."""
    import acship
    from acship.training.episodes import controller_from_checkpoint, load_checkpoint

    over = [*sc.set, *window(mode), "record.trajectories=false"]
    if learner == "actdc":
        cfg = acship.load_config(sc.base, [*ACTDC, *over], batch=mode.ships, seed=EVAL_SEED)
        ctl = controller_from_checkpoint(cfg, load_checkpoint(info["policy"]), frozen=True)
        return evaluate(cfg, folder, log, controller=ctl, cached_only=cached_only)
    # the scenario's own config (its whole world, the shift included) with the trained policy as its controller:
    # never the training config, which has the trainer's resets and the randomisation
    from acship.config.load import load_raw

    raw = load_raw(sc.base)
    raw["controller"] = load_raw(info["policy"])["controller"]
    cfg = acship.load_config(raw, over, batch=mode.ships, seed=EVAL_SEED)
    return evaluate(cfg, folder, log, cached_only=cached_only)


# --------------------------------------------------------------------------- analysis
def paired(a: np.ndarray, b: np.ndarray) -> dict:
    """Mean of a - b over ships and its 95% Student-t interval (NaN ships dropped in pairs)."""
    from scipy import stats

    d = np.asarray(a, float) - np.asarray(b, float)
    d = d[np.isfinite(d)]
    n = d.size
    if n < 2:
        return {"mean": float(d.mean()) if n else math.nan, "lo": math.nan, "hi": math.nan, "n": n}
    m, se = float(d.mean()), float(d.std(ddof=1) / math.sqrt(n))
    q = float(stats.t.ppf(0.975, n - 1))
    return {"mean": m, "lo": m - q * se, "hi": m + q * se, "n": n}


def best_classical(base: dict) -> str:
    """The entry of lowest mean leaderboard cost (the leaderboard's rank 1)."""
    return min(base, key=lambda e: float(np.nanmean(base[e]["cost"])))


def _fmt(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.4g}"


def _mean_ci(x) -> str:
    """Mean [95% Student-t interval] of the finite values of x."""
    p = paired(np.asarray(x, float), np.zeros(len(x)))
    return f"{_fmt(p['mean'])} [{_fmt(p['lo'])}, {_fmt(p['hi'])}]"


def tables(mode: Mode, base: dict, learned: dict, compute: dict) -> str:
    """The markdown tables: per scenario each learner's paired differences to the best classical controller,
    and the compute of every training run.  No verdict column unless ``mode.verdict``."""
    lines = [f"# Learning at sea: tables ({mode.name} mode)", ""]
    if not mode.verdict:
        lines += ["**Quick mode: toy budgets that exercise every path. These numbers answer nothing; no verdict "
                  "is drawn from them.**", ""]
    for sc_name in mode.scenarios:
        if not base.get(sc_name):
            continue
        best = best_classical(base[sc_name])
        lines += [f"## {sc_name}", "", f"{mode.ships} held-out ships, seed {EVAL_SEED}, episode {EVAL_EPISODE}; "
                  "mean [95% interval] over ships.", "",
                  "| classical controller | cost | " + " | ".join(lbl for _, lbl in VERDICT_METRICS) + " |",
                  "|---|---|" + "---|" * len(VERDICT_METRICS)]
        for name, vals in sorted(base[sc_name].items(), key=lambda kv: float(np.nanmean(kv[1]["cost"]))):
            cells = [_mean_ci(vals[k]) for k in ("cost", *(k for k, _ in VERDICT_METRICS))]
            lines.append(f"| {name}{' (best)' if name == best else ''} | " + " | ".join(cells) + " |")
        lines.append("")
        if not learned.get(sc_name):
            lines += ["No learner was trained on this scenario in this mode.", ""]
            continue
        lines += [f"Learners against the best classical controller, **{best}** (lowest mean cost): each cell the "
                  f"mean of (learner - {best}) per ship [95% interval]; negative is lower.", "",
                  "| learner | " + " | ".join(lbl for _, lbl in VERDICT_METRICS) + " |",
                  "|---|" + "---|" * len(VERDICT_METRICS)]
        for name, vals in sorted(learned.get(sc_name, {}).items()):
            cells = []
            for key, _ in VERDICT_METRICS:
                p = paired(vals[key], base[sc_name][best][key])
                cells.append(f"{_fmt(p['mean'])} [{_fmt(p['lo'])}, {_fmt(p['hi'])}]")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")
        if BASE_LAW in base[sc_name] and best != BASE_LAW:
            ref = base[sc_name][BASE_LAW]
            lines += [f"Against **{BASE_LAW}**, the law the residuals and AC-TDC start from (D12 gains): position "
                      f"RMSE after t_a, mean of (learner - {BASE_LAW}) per ship [95% interval], and in % of "
                      f"{BASE_LAW}'s mean.", "", "| learner | position RMSE after t_a (m) | % |", "|---|---|---|"]
            for name, vals in sorted(learned.get(sc_name, {}).items()):
                p = paired(vals["rmse_pos_after"], ref["rmse_pos_after"])
                rel = 100 * p["mean"] / float(np.nanmean(ref["rmse_pos_after"]))
                lines.append(f"| {name} | {_fmt(p['mean'])} [{_fmt(p['lo'])}, {_fmt(p['hi'])}] | {rel:+.2f} |")
            lines.append("")
        pairs = [(n, n.replace("-dr-", "-nodr-")) for n in sorted(learned[sc_name])
                 if "-dr-" in n and n.replace("-dr-", "-nodr-") in learned[sc_name]]
        if pairs:
            lines += ["With against without randomisation, the same learner and training seed: mean of (dr - nodr) "
                      "per ship [95% interval]; negative is lower with randomisation.", "",
                      "| learner, seed | " + " | ".join(lbl for _, lbl in VERDICT_METRICS) + " |",
                      "|---|" + "---|" * len(VERDICT_METRICS)]
            for dr_name, nodr_name in pairs:
                cells = []
                for key, _ in VERDICT_METRICS:
                    p = paired(learned[sc_name][dr_name][key], learned[sc_name][nodr_name][key])
                    cells.append(f"{_fmt(p['mean'])} [{_fmt(p['lo'])}, {_fmt(p['hi'])}]")
                lines.append(f"| {dr_name.replace('-dr-', '-')} | " + " | ".join(cells) + " |")
            lines.append("")
    lines += ["## Compute", "", "One row per training run (its training world's key); the scenarios that map to it "
              "share it.", "",
              "| run | key | training world of | training ship-steps | training wall (s) | training CPU (s) |",
              "|---|---|---|---|---|---|"]
    for (name, key), c in sorted(compute.items()):
        cpu = c.get("cpu_s")
        lines.append(f"| {name} | {key} | {', '.join(c.get('scenarios', []))} | {c['ship_steps']} | "
                     f"{c['wall_s']:.1f} | {'' if cpu is None else f'{cpu:.1f}'} |")
    learners = sorted({name.rsplit("-", 1)[0] for name, _ in compute})      # <learner>-<dr|nodr>
    if learners:
        lines += ["", "Per learner and randomisation (its training runs together):", "",
                  "| learner | training runs | ship-steps a run | wall a run (s) | CPU a run (s) | "
                  "ship-steps per CPU second |", "|---|---|---|---|---|---|"]
        for learner in learners:
            cs = [c for (name, _), c in compute.items() if name.rsplit("-", 1)[0] == learner]
            steps = float(np.mean([c["ship_steps"] for c in cs]))
            wall = float(np.mean([c["wall_s"] for c in cs]))
            cpus = [c["cpu_s"] for c in cs if c.get("cpu_s") is not None]
            cpu = float(np.mean(cpus)) if cpus else math.nan
            lines.append(f"| {learner} | {len(cs)} | {steps:.4g} | {wall:.1f} | {_fmt(cpu)} | "
                         f"{_fmt(steps / cpu) if cpus else 'nan'} |")
    return "\n".join(lines) + "\n"


def evaluation_compute(out: Path, mode: Mode, base: dict, learned: dict) -> str:
    """The wall seconds of the evaluations this run's tables use (each ``values.json``), per learner and for
    the classical entries together, as a Markdown table."""
    walls: dict = {}
    for role, res in (("classical", base), ("learner", learned)):
        for sc_name, runs in res.items():
            for name in runs:
                hits = ([out / "eval" / sc_name / name] if role == "classical"
                        else list((out / "eval" / sc_name).glob(f"{name}-*")))
                for f in hits:
                    if (f / "values.json").exists():
                        who = "classical entries" if role == "classical" else name.rsplit("-", 2)[0]
                        w = walls.setdefault((who, sc_name), [0, 0.0])
                        w[0] += 1
                        w[1] += json.loads((f / "values.json").read_text())["wall_s"]
    if not walls:
        return ""
    lines = ["", f"Evaluations ({mode.ships} ships x {_steps(mode)} steps each): wall seconds, all runs together.",
             "", "| who | " + " | ".join(mode.scenarios) + " | total |", "|---|" + "---|" * (len(mode.scenarios) + 1)]
    for who in sorted({w for w, _ in walls}):
        cells = [walls.get((who, s), [0, 0.0]) for s in mode.scenarios]
        lines.append(f"| {who} | " + " | ".join(f"{c[1]:.0f} ({c[0]})" for c in cells)
                     + f" | {sum(c[1] for c in cells):.0f} |")
    return "\n".join(lines) + "\n"


def verdict_text(mode: Mode, runs: dict, base: dict, learned: dict) -> str:
    """The verdict in words, worded as the plan's: which learner runs beat the best classical controller on every
    scenario, and for each learner the scenarios where it is resolved behind in position RMSE."""
    scope = ("among the learners of the whole study" if mode.name == "full" else
             f"among the learners run in the {mode.name} plan ({', '.join(mode.learners)}; "
             f"{'with and without' if len(mode.dr) > 1 else 'with' if mode.dr[0] else 'without'} randomisation, "
             f"seeds {', '.join(map(str, mode.seeds))}"
             f"{'; left out: ' + ', '.join(mode.leave_out) if mode.leave_out else ''})")
    winners = sorted(n for n, ok in runs.items() if ok)
    head = (f"{scope}, {', '.join(winners)} beat{'s' if len(winners) == 1 else ''} the best classical controller on "
            "every scenario" if winners else f"{scope}, no learner beats the best classical controller on every "
            "scenario")
    behind = []
    for learner in mode.learners:
        lost = []
        for s in mode.scenarios:
            if s not in base:          # decide_early: no run reached this scenario
                continue
            best = best_classical(base[s])
            n = sum(paired(v["rmse_pos_after"], base[s][best]["rmse_pos_after"])["lo"] > 0
                    for name, v in learned.get(s, {}).items() if name.startswith(learner + "-"))
            if n:
                runs = sum(mode.planned(learner, d, seed) for d in mode.dr for seed in mode.seeds)
                lost.append(f"{s} ({n} of {runs} runs)")
        if lost:
            behind.append(f"{learner} is resolved behind in position on {', '.join(lost)}, so it cannot beat")
    return head + (": " + "; ".join(behind) if behind else "") + "."


def behind(base: dict, learned: dict, s: str, name: str) -> bool:
    """Whether run ``name`` is resolved behind scenario ``s``'s best classical controller in position RMSE
    (the lower end of the paired 95% interval of learner - best above 0): it cannot beat."""
    best = best_classical(base[s])
    return paired(learned[s][name]["rmse_pos_after"], base[s][best]["rmse_pos_after"])["lo"] > 0


def verdict(mode: Mode, base: dict, learned: dict) -> dict:
    """{learner run: True/False}: resolved lower position RMSE on every scenario at no resolved higher effort
    and total variation, against each scenario's best classical controller.  A run resolved behind in position
    on a scenario is False whatever the others (with ``decide_early`` it was not evaluated further); a run
    evaluated on some scenarios only and behind on none is left out.  Modes with a verdict only."""
    if not mode.verdict:
        raise RuntimeError("a quick run reaches no verdict")
    names = set().union(*(set(learned.get(s, {})) for s in mode.scenarios)) if mode.scenarios else set()
    out = {}
    for name in sorted(names):
        seen = [s for s in mode.scenarios if name in learned.get(s, {})]
        if any(behind(base, learned, s, name) for s in seen):
            out[name] = False
            continue
        if len(seen) < len(mode.scenarios):
            continue
        ok = True
        for s in mode.scenarios:
            best = best_classical(base[s])
            pos = paired(learned[s][name]["rmse_pos_after"], base[s][best]["rmse_pos_after"])
            eff = paired(learned[s][name]["effort_all"], base[s][best]["effort_all"])
            tv = paired(learned[s][name]["tv_all"], base[s][best]["tv_all"])
            ok &= pos["hi"] < 0 and not eff["lo"] > 0 and not tv["lo"] > 0
        out[name] = bool(ok)
    return out


# --------------------------------------------------------------------------- the study
def plan(mode: Mode, out: Path) -> list:
    """Step 2's plan: one entry per (train scenario, learner, randomisation, seed), each with its training
    world's key (:func:`training_key`), the run folder it shares with every entry of that key
    (``OUT/train/<run>-<key>``) and the scenarios it is evaluated on (its own, or with ``transfer`` all); the
    runs of ``leave_out`` are not in it."""
    rows = []
    for sc_name in mode.train_scenarios:
        sc = scenario(sc_name)
        for learner in mode.learners:
            for dr in mode.dr:
                for seed in mode.seeds:
                    if not mode.planned(learner, dr, seed):
                        continue
                    name = run_name(learner, dr, seed)
                    key = training_key(training_world(mode, learner, sc, dr, seed, out / "train" / "configs"))
                    rows.append({"scenario": sc_name, "learner": learner, "dr": dr, "seed": seed, "name": name,
                                 "key": key, "folder": out / "train" / f"{name}-{key}",
                                 "evaluate_on": list(mode.scenarios) if mode.transfer else [sc_name]})
    return rows


def run(mode_name: str, out: Path, log=None, baseline_only: bool = False, learners=None, train_scenarios=None,
        seeds=None, train_only: bool = False, evaluate_all: bool = False, dr=None) -> dict:
    """The study at ``mode_name``'s budgets into ``out``; returns what ran, and the verdict when the mode has one
    and its whole plan ran.  ``baseline_only`` runs step 1 alone; ``learners`` / ``train_scenarios`` restrict step 2
    to those, ``seeds`` the training seeds, ``dr`` the randomisation settings (False, True); ``train_only`` trains
    and evaluates nothing (a partial run: its tables, never a verdict); ``evaluate_all`` evaluates every run on
    every scenario even where ``decide_early`` would stop (the same verdict, whole tables).  A training run is
    keyed by its training world (:func:`training_key`) and runs once, however many scenarios map to it; it is
    evaluated on each of them."""
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    mode = load_mode(mode_name)
    mode.decide_early = mode.decide_early and not evaluate_all     # every evaluation: the same verdict, full tables
    partial = (baseline_only or train_only or learners is not None or train_scenarios is not None
               or seeds is not None or dr is not None)
    onoff = {False: "off", True: "on"}
    for given, allowed, what, flag, show in (
            (learners, mode.learners, "learner", "--learners", lambda x: x),
            (train_scenarios, mode.train_scenarios, "scenario", "--scenarios", lambda x: x),
            (seeds, mode.seeds, "seed", "--seeds", lambda x: x),
            (dr, mode.dr, "randomisation setting", "--dr", lambda x: onoff.get(x, str(x)))):
        bad = [x for x in (given or []) if x not in allowed]
        if bad:
            raise SystemExit(f"{flag}: {show(bad[0])!r} is not a {what} of mode {mode.name!r}; allowed: "
                             f"{', '.join(str(show(a)) for a in allowed)}")
    mode.learners = list(learners) if learners is not None else mode.learners
    mode.train_scenarios = list(train_scenarios) if train_scenarios is not None else mode.train_scenarios
    mode.seeds = list(seeds) if seeds is not None else mode.seeds
    mode.dr = list(dr) if dr is not None else mode.dr
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = [] if baseline_only else plan(mode, out)
    lazy = mode.decide_early and not baseline_only
    base = {} if train_only or lazy else baseline(mode, out, log)
    learned, compute, trained, skipped = {}, {}, {}, []
    for r in rows:
        if r["key"] not in trained:      # the first scenario of a training world trains it; the others reuse it
            trained[r["key"]] = train(mode, r["learner"], scenario(r["scenario"]), r["dr"], r["seed"], r["folder"],
                                      log)
        info = trained[r["key"]]
        compute[r["name"], r["key"]] = {**info, "scenarios": sorted({*compute.get((r["name"], r["key"]), {})
                                                                     .get("scenarios", []), r["scenario"]})}
        if train_only:
            continue
        for i, s in enumerate(r["evaluate_on"]):
            if r["name"] in learned.get(s, {}):
                continue
            if s not in base:                    # decide_early: a scenario's baseline when a run first needs it
                base.update(baseline(mode, out, log, only=[s]))
            folder = out / "eval" / s / f"{r['name']}-{r['key']}"
            learned.setdefault(s, {})[r["name"]] = evaluate_learner(mode, r["learner"], scenario(s), info, folder,
                                                                    log)
            if mode.decide_early and behind(base, learned, s, r["name"]):
                skipped += [f"{x}/{r['name']}" for x in r["evaluate_on"][i + 1:]]
                log(f"{r['name']} is resolved behind on {s}: it cannot beat; not evaluated on "
                    f"{', '.join(r['evaluate_on'][i + 1:]) or 'anything else'}")
                break
    if mode.decide_early and not train_only:
        # evaluations past the first scenario a run is behind on, already on disk (an --evaluate-all run of these
        # runs): shown in the tables with that scenario's baseline; they cannot change the verdict (it is behind)
        for r in rows:
            for s in r["evaluate_on"]:
                folder = out / "eval" / s / f"{r['name']}-{r['key']}"
                if r["name"] in learned.get(s, {}) or not (folder / "values.json").exists():
                    continue
                if s not in base:
                    base.update(baseline(mode, out, log, only=[s]))
                vals = evaluate_learner(mode, r["learner"], scenario(s), trained[r["key"]], folder, log,
                                        cached_only=True)
                if vals is not None:
                    learned.setdefault(s, {})[r["name"]] = vals
                    if f"{s}/{r['name']}" in skipped:
                        skipped.remove(f"{s}/{r['name']}")
    summary = {"mode": mode.name, "wall_s": time.perf_counter() - t0, "scenarios": mode.scenarios,
               "trained": sorted(f"{r['scenario']}/{r['name']}" for r in rows),
               "training_runs": sorted(f"{n}-{k}" for n, k in compute), "partial": partial,
               "not_evaluated": sorted(skipped)}
    if not train_only:
        text = tables(mode, base, learned, compute) + evaluation_compute(out, mode, base, learned)
        if skipped:
            text += ("\nNot evaluated, because already resolved behind the best classical controller in position on "
                     "an earlier scenario (it cannot beat; `decide_early`): " + ", ".join(sorted(skipped)) + ".\n")
        if partial and mode.verdict:
            what = ("the baseline alone" if baseline_only else
                    f"learners {', '.join(mode.learners)} on {', '.join(mode.train_scenarios)}, training seeds "
                    f"{', '.join(map(str, mode.seeds))}")
            text = text.replace("\n\n", f"\n\n**A partial run ({what}): no verdict is drawn from it.**\n\n", 1)
        (out / "tables.md").write_text(text)
        summary["tables"] = str(out / "tables.md")
        write_per_ship(out / "per_ship.csv", base, learned)
        write_compute(out / "compute.csv", compute)
        if mode.verdict and not partial:
            summary["verdict"] = verdict(mode, base, learned)
            summary["verdict_text"] = verdict_text(mode, summary["verdict"], base, learned)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "environment.json").write_text(json.dumps(environment(mode), indent=1) + "\n")
    return summary


# --------------------------------------------------------------------------- results
#: the per-ship metrics kept in per_ship.csv: the verdict's three and the leaderboard cost that picks the best
PER_SHIP_METRICS = ("cost", *(k for k, _ in VERDICT_METRICS))


def write_per_ship(path: Path, base: dict, learned: dict) -> None:
    """``per_ship.csv``: scenario, controller, role (classical / learner), ship, metric, value; one row per
    held-out ship and metric of every evaluation (the tables are recomputed from it)."""
    import csv

    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["scenario", "controller", "role", "ship", "metric", "value"])
        for role, res in (("classical", base), ("learner", learned)):
            for sc_name in sorted(res):
                for name in sorted(res[sc_name]):
                    for metric in PER_SHIP_METRICS:
                        for i, v in enumerate(np.asarray(res[sc_name][name][metric], float)):
                            w.writerow([sc_name, name, role, i, metric, repr(float(v))])


def read_per_ship(path: Path) -> tuple[dict, dict]:
    """(classical, learner) values of a ``per_ship.csv``: {scenario: {controller: {metric: (ships,)}}}."""
    import csv

    out = {"classical": {}, "learner": {}}
    for r in csv.DictReader(path.open()):
        d = out[r["role"]].setdefault(r["scenario"], {}).setdefault(r["controller"], {}).setdefault(r["metric"], {})
        d[int(r["ship"])] = float(r["value"])
    for res in out.values():
        for sc in res.values():
            for name, metrics in sc.items():
                sc[name] = {m: np.array([v[i] for i in sorted(v)]) for m, v in metrics.items()}
    return out["classical"], out["learner"]


def write_compute(path: Path, compute: dict) -> None:
    """``compute.csv``: one row per training run (its training world's key), its ship-steps, wall and CPU s."""
    import csv

    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", "key", "training_world_of", "ship_steps", "wall_s", "cpu_s"])
        for (name, key), c in sorted(compute.items()):
            w.writerow([name, key, " ".join(c.get("scenarios", [])), c["ship_steps"], f"{c['wall_s']:.1f}",
                        "" if c.get("cpu_s") is None else f"{c['cpu_s']:.1f}"])


def environment(mode: Mode) -> dict:
    """What produced the results: versions, CPU, torch threads, the plan."""
    import torch

    from acship._version import environment as versions

    return {"environment": versions(), "torch_threads": torch.get_num_threads(), "plan": mode.name,
            "command": f"python scripts/learning_at_sea.py --plan {mode.name} --out OUT"}


def publish(out: Path, dest: Path = HERE / "results", readme: Path = HERE / "README.md") -> list:
    """Copy a run's tables.md, per_ship.csv, compute.csv, summary.json and environment.json into ``dest`` (the
    committed results) and fill the README's generated blocks from them (:func:`fill_readme`); returns the
    files written."""
    import shutil

    dest.mkdir(parents=True, exist_ok=True)
    done = []
    for name in ("tables.md", "per_ship.csv", "compute.csv", "summary.json", "environment.json"):
        if (out / name).exists():
            shutil.copyfile(out / name, dest / name)
            done.append(dest / name)
    summary = json.loads((out / "summary.json").read_text())
    if "verdict_text" in summary and (out / "tables.md").exists():
        body = (out / "tables.md").read_text().split("\n", 1)[1].replace("\n## ", "\n### ")
        env = json.loads((out / "environment.json").read_text())["environment"]
        fill_readme(readme, {
            f"{summary['mode']}-verdict": f"**Verdict of the {summary['mode']} plan: {summary['verdict_text']}**",
            f"{summary['mode']}-tables": body.strip(),
            f"{summary['mode']}-environment": (f"acship {env.get('acship')} at {env.get('acship_commit', '')[:12]}, "
                                               + ", ".join(f"{k} {v}" for k, v in env.get("packages", {}).items())
                                               + f"; {env.get('cpu')}, {env.get('cpus')} CPUs; "
                                               f"{summary['wall_s']:.0f} s of wall time for the last invocation")})
        done.append(readme)
    return done


def fill_readme(readme: Path, blocks: dict) -> None:
    """Replace the text between ``<!-- begin: KEY -->`` and ``<!-- end: KEY -->`` of ``readme`` for each KEY of
    ``blocks`` (a key without its markers is left out)."""
    text = readme.read_text()
    for key, body in blocks.items():
        a, b = f"<!-- begin: {key} -->", f"<!-- end: {key} -->"
        if a in text and b in text:
            head, rest = text.split(a, 1)
            text = head + a + "\n" + body + "\n" + b + rest.split(b, 1)[1]
    readme.write_text(text)
