"""``acship apg train``: a policy trained by backpropagating the episode cost through the batched eager plant.

Per iteration i: one episode of ``apg.ships`` ships (disturbance noise of seed ``cfg.seed``, episode i,
D8), cut into windows of H = ``apg.horizon`` control steps.  In each window the policy acts, the step
costs c_k of :mod:`acship.apg.rollout` are summed with their graph, and the policy takes one Adam step on

    L = 1/(H B) sum_ships [ sum_{j<H} gamma^j c_(k+j) + gamma^H V(s_(k+H)) ]      (SHAC, Xu et al. 2022, eq. 5)

with the gradient norm clipped to ``apg.grad_clip``; then the state is detached (short-horizon
truncation).  V is the critic at the window's end (0 at the episode's end, and everywhere with
``apg.critic = false``); it is fitted after each window to the TD(lambda) targets of the window's costs

    G_j = c_j + gamma ((1 - lambda) V(s_(j+1)) + lambda G_(j+1)),   G_H = V(s_H)     (Xu et al. 2022, Sect. 3.3)

OUT/
  config.toml       the resolved run config, the resolved [apg] table and [meta] (seed, versions); last
  checkpoints/      iter_<i>.pt: policy, critic, both Adam states, history (resume continues from the last)
  policy.pt         the trained policy (acship.apg.network's file), policy.toml a run config using it
  history.json      per iteration: cost, rmse_pos, rmse_psi, effort, gradient norms, critic loss, wall time
  tensorboard/      apg/<metric> per iteration

Everything is checked before OUT is touched; files are written atomically under the folder's lock.
"""

from __future__ import annotations

import copy
import math
import re
import time
import tomllib
from pathlib import Path

import tomli_w
import torch

from ..config import apply_overrides, config_from_dict, config_to_dict, load_raw
from ..engine.build import cpu_threads, torch_threads
from ..engine.folders import check_out, fresh_out, run_meta
from ..errors import ConfigError
from ..io.atomic import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    holds_run,
    leftovers,
    move_into_place,
    out_lock,
    removed_if_left_empty,
    temp_dir,
)
from .network import build_critic, build_policy, policy_state, to_bytes
from .options import APGSettings, check_horizon, parse_apg, split_apg_table
from .policy import APGPolicyController
from .rollout import Rollout

TRAIN_FORMAT = "acship-apg-train"
CHECKPOINT_RE = re.compile(r"iter_(\d{4,})\.pt$")


def load_training_config(path, overrides=(), seed: int | None = None, iterations: int | None = None):
    """(run config with batch = apg.ships, checked APGSettings) of a training config file."""
    raw = apply_overrides(load_raw(path), list(overrides))
    raw, table = split_apg_table(raw)
    settings = parse_apg(table, iterations)
    if seed is not None:
        raw["seed"] = seed
    raw["batch"] = settings.ships
    cfg = config_from_dict(raw)
    if cfg.controller.kind != "tdc":
        raise ConfigError(f"controller.kind: {cfg.controller.kind!r}; an APG policy is trained on the base law "
                          "'tdc' (its gains controller.mbar, kp, kd; in direct mode only its errors are used)")
    if cfg.dtype != "float64":
        raise ConfigError("dtype: APG training runs in 'float64' (gradients through long horizons)")
    check_horizon(settings, cfg.steps)
    return cfg, settings


def saved_config(cfg, settings: APGSettings) -> dict:
    """The resolved training config (run config + [apg]) as a TOML table, without [meta]."""
    return {**config_to_dict(cfg), "apg": settings.to_dict()}


class Trainer:
    """The policy, the critic, their optimisers and the history: one :meth:`iteration` per episode."""

    def __init__(self, cfg, settings: APGSettings):
        self.cfg, self.st = cfg, settings
        opts = settings.env
        self.policy = build_policy(opts.obs_dim, settings.hidden, cfg.seed, settings.output_init)
        self.critic = build_critic(opts.obs_dim + 1, settings.critic_hidden, cfg.seed)
        self.opt_p = torch.optim.Adam(self.policy.parameters(), lr=settings.lr)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), lr=settings.critic_lr)
        self.history: list[dict] = []
        self.weights = (settings.w_pos, settings.w_psi, settings.w_effort)

    # ------------------------------------------------------------ state
    def state(self, iteration: int, config_text: str) -> dict:
        """What a checkpoint holds (loadable with torch.load(weights_only=True))."""
        return {"format": TRAIN_FORMAT, "iteration": int(iteration), "policy": self.policy.named_arrays(),
                "critic": self.critic.named_arrays(), "opt_policy": self.opt_p.state_dict(),
                "opt_critic": self.opt_c.state_dict(), "history": copy.deepcopy(self.history),
                "config_toml": config_text}

    def load(self, state: dict) -> None:
        """Restore :meth:`state`'s output."""
        self.policy.load_arrays(state["policy"])
        self.critic.load_arrays(state["critic"])
        self.opt_p.load_state_dict(state["opt_policy"])
        self.opt_c.load_state_dict(state["opt_critic"])
        self.history = list(state["history"])

    # ------------------------------------------------------------ training
    def iteration(self, i: int) -> dict:
        """Train on episode i; returns its metrics (also appended to the history)."""
        st, T, t0 = self.st, self.cfg.steps, time.perf_counter()
        ctrl = APGPolicyController(self.cfg, self.policy, st.env)
        roll = Rollout(self.cfg, ctrl, i, self.weights)
        norms, closs, total, skipped = [], [], 0.0, 0
        while roll.k < T:
            n = min(st.horizon, T - roll.k)
            feats, costs = [], []
            for _ in range(n):
                if st.critic:
                    feats.append(roll.features().detach())
                costs.append(roll.step())
            C = torch.stack(costs)                                           # (n, B)
            disc = st.gamma ** torch.arange(n, dtype=C.dtype)
            ret = (disc[:, None] * C).sum(0)
            terminal = st.critic and roll.k < T
            if st.critic:
                f_end = roll.features()
                if terminal:
                    ret = ret + st.gamma ** n * self.critic(f_end)[:, 0]
            loss = ret.mean() / n
            self.opt_p.zero_grad()
            loss.backward()
            gn = torch.nn.utils.clip_grad_norm_(self.policy.parameters(), st.grad_clip)
            if torch.isfinite(gn):
                self.opt_p.step()
                norms.append(float(gn))
            else:   # a ship's NaN reached the gradient: no step from this window
                skipped += 1
            total += float(C.detach().sum(0).mean())
            if st.critic:
                closs.append(self._fit_critic(torch.stack([*feats, f_end.detach()]), C.detach(), terminal))
            roll.detach()
        m = roll.metrics()
        out = {"iteration": i, "cost": total / T, "rmse_pos": float(m["rmse_pos"].mean()),
               "rmse_psi": float(m["rmse_psi"].mean()), "effort": float(m["effort"].mean()),
               "grad_norm_mean": sum(norms) / max(len(norms), 1), "grad_norm_max": max(norms, default=0.0),
               "critic_loss": sum(closs) / len(closs) if closs else 0.0, "windows_skipped": skipped,
               "n_diverged": int((~roll.alive).sum()), "wall_s": time.perf_counter() - t0}
        self.history.append(out)
        return out

    def _fit_critic(self, F: torch.Tensor, C: torch.Tensor, terminal: bool) -> float:
        """Fit V to the TD(lambda) targets of one window: F (n+1, B, d) features, C (n, B) costs."""
        st, n = self.st, C.shape[0]
        with torch.no_grad():
            V = self.critic(F.reshape(-1, F.shape[-1])).reshape(n + 1, -1)
            G = V[n] if terminal else torch.zeros_like(V[n])
            V = torch.cat([V[:n], G[None]])
            targets = torch.empty_like(C)
            for j in range(n - 1, -1, -1):
                G = C[j] + st.gamma * ((1.0 - st.lam) * V[j + 1] + st.lam * G)
                targets[j] = G
        x, y = F[:n].reshape(-1, F.shape[-1]), targets.reshape(-1, 1)
        for _ in range(st.critic_iterations):
            self.opt_c.zero_grad()
            loss = ((self.critic(x) - y) ** 2).mean()
            loss.backward()
            self.opt_c.step()
        return float(loss.detach())


# ---------------------------------------------------------------------------- the run folder
def _resume_point(out: Path, trainer: Trainer, want: dict) -> int:
    """The first iteration to run from OUT's checkpoints (0: none usable); the trainer holds the last one's
    state.  A checkpoint of another config is a ConfigError naming it."""
    ck = sorted((int(m.group(1)), p) for p in (out / "checkpoints").glob("iter_*.pt")
                if (m := CHECKPOINT_RE.search(p.name)))
    for it, p in reversed(ck):
        try:
            state = torch.load(p, weights_only=True, map_location="cpu")
        except Exception:   # a torn file: try the one before
            continue
        if not isinstance(state, dict) or state.get("format") != TRAIN_FORMAT:
            continue
        saved = _resolved(state["config_toml"])
        if _without_iterations(saved) != _without_iterations(want):
            raise ConfigError(f"--resume: {str(out)!r} was trained with another config (see checkpoints/{p.name}); "
                              "pass the same config and --set values, or --force to start over")
        if it + 1 > want["apg"]["iterations"]:
            raise ConfigError(f"--iterations: {str(out)!r} already holds {it + 1} iteration(s); allowed: "
                              f"--iterations >= {it + 1} with --resume")
        trainer.load(state)
        return it + 1
    return 0


def _resolved(text: str) -> dict:
    """A checkpoint's saved config as today's schema resolves it (``[meta]`` dropped, every key with its default),
    so a checkpoint written before the schema gained a key resumes; text that no longer loads is compared as
    written (and so refused)."""
    saved = tomllib.loads(text)
    saved.pop("meta", None)
    try:
        raw, table = split_apg_table(copy.deepcopy(saved))
        return tomllib.loads(tomli_w.dumps(saved_config(config_from_dict(raw), parse_apg(table))))
    except ConfigError:
        return saved


def _without_iterations(d: dict) -> dict:
    """A resolved config less apg.iterations (a resume may train on for longer)."""
    d = copy.deepcopy(d)
    d.get("apg", {}).pop("iterations", None)
    return d


def train(config, out, iterations: int | None = None, overrides=(), seed: int | None = None,
          resume: bool = False, force: bool = False, progress=None) -> dict:
    """Train an APG policy from ``config`` into ``out`` (module docstring); returns a summary."""
    cfg, st = load_training_config(config, overrides, seed, iterations)
    out = check_out(out)
    want = tomllib.loads(tomli_w.dumps(saved_config(cfg, st)))   # as it reads back from a file
    with torch_threads(cpu_threads(cfg)), removed_if_left_empty(out), out_lock(out):
        if resume and holds_run(out):
            if force:
                raise ConfigError("--resume and --force: pass one (--resume continues the run in --out, "
                                  "--force replaces it)")
            if not (out / "checkpoints").is_dir() or (out / "episodes.json").exists() or \
                    (out / "metrics.json").exists():
                raise ConfigError(f"--resume: --out {str(out)!r} holds no acship apg train run; choose another "
                                  "folder (or --force, without --resume, to replace it)")
            return _train_into(cfg, st, out, want, resume=True, progress=progress)
        with fresh_out(out, force) as stage:
            return _train_into(cfg, st, stage, want, resume=False, progress=progress, shown=out)


def _train_into(cfg, st: APGSettings, out: Path, want: dict, resume: bool, progress, shown=None) -> dict:
    shown = shown or out
    trainer = Trainer(cfg, st)
    meta = run_meta(cfg, {"trained_by": "acship apg train"})
    text = tomli_w.dumps({"meta": meta, **want})
    start = 0
    if resume:
        start = _resume_point(out, trainer, want)
        for p in leftovers(out, below=True):   # a killed run's temporary files and folders
            import shutil

            shutil.rmtree(p) if p.is_dir() else p.unlink()
    t0 = time.perf_counter()
    tb_tmp = temp_dir(out, "tensorboard")
    from ..logging.tblog import EpisodeLogger

    log = EpisodeLogger(tb_tmp)
    try:
        for h in trainer.history:   # the kept iterations' curves, as the uninterrupted run wrote them
            log.episode(h["iteration"], _tb(h))
        for i in range(start, st.iterations):
            m = trainer.iteration(i)
            log.episode(i, _tb(m))
            if (i + 1) % st.checkpoint_every == 0 or i == st.iterations - 1:
                atomic_write_bytes(out / "checkpoints" / f"iter_{i:04d}.pt", to_bytes(trainer.state(i, text)))
            atomic_write_json(out / "history.json", trainer.history)
            if progress is not None:
                progress(f"iteration {i + 1}/{st.iterations}: cost {m['cost']:.5g}, RMSE position "
                         f"{m['rmse_pos']:.4g} m, |dL/dtheta| {m['grad_norm_mean']:.3g} "
                         f"({time.perf_counter() - t0:.0f} s)")
        log.close()
        move_into_place(tb_tmp, out / "tensorboard")
    finally:
        log.close()
        if tb_tmp.exists():
            import shutil

            shutil.rmtree(tb_tmp, ignore_errors=True)
    last = trainer.history[-1]
    pstate = policy_state(trainer.policy, st.hidden, st.env.to_dict(), text, st.iterations - 1)
    atomic_write_bytes(out / "policy.pt", to_bytes(pstate))
    atomic_write_text(out / "policy.toml", policy_config_text(cfg, meta))
    atomic_write_json(out / "history.json", trainer.history)
    atomic_write_text(out / "config.toml", text)          # last: a folder with it holds a whole run
    return {"out": str(shown), "iterations": st.iterations, "start": start, "ships": st.ships,
            "horizon": st.horizon, "last": last, "first": trainer.history[0],
            "ship_steps": st.iterations * st.ships * cfg.steps, "wall_s": time.perf_counter() - t0}


def _tb(m: dict) -> dict:
    return {f"apg_{k}": float(v) for k, v in m.items() if k != "iteration" and isinstance(v, (int, float))
            and math.isfinite(float(v))}


def policy_config_text(cfg, meta: dict) -> str:
    """A run config that runs the trained policy (``acship simulate OUT/policy.toml --out EVAL``)."""
    data = config_to_dict(cfg)
    data["controller"]["kind"] = "apg"
    data["controller"]["params"] = {"checkpoint": "policy.pt"}   # relative to this file
    data["batch"] = 1
    head = ("# The trained APG policy as controller.kind = 'apg' (docs/APG.md); params.checkpoint is\n"
            "# relative to this file.\n")
    return head + tomli_w.dumps({"meta": meta, **data})
