"""TensorBoard logging of a run and of training episodes.

:class:`RunLogger` is handed to the runner (``simulate(cfg, log=...)``), which calls
``step(k, e, U, info)`` once per control step.  For the ship ``cfg.log.ship`` it writes,
every ``cfg.log.every`` steps, namespaced scalars (STYLE.md, after CleanRL)::

    tracking/e_x, tracking/e_y, tracking/e_psi         e(t_k) = eta_d - eta, yaw wrapped (D31)
    control/U_x .. control/U_psi                       U of eq. 23 (the applied input)
    control/u_tdc_x .., control/u_ac_x ..              the two terms of eq. 23 (D17)
    disturbance/gamma_x .., disturbance/gamma_tilde_x ..  Gamma of eq. 3, 4, 53 and its stochastic part (D7, D8)
    learner/J, learner/e_c, learner/e_a                critic output and errors (eq. 32-38, 41-48, D23)
    learner/n_critic_steps, learner/n_actor_steps      inner steps used (D26)
    learner/rho_c, learner/rho_a                       learning rates (D28)
    weights/W_a2/j_k, weights/W_c2/j_0                 every output weight (paper Figs. 8-10, 14-16)

Every controller gets the tracking, control and disturbance tags (the runner hands Gamma in
``info``), so TDC and AC-TDC runs overlay in one ``tensorboard --logdir``; a controller adds its
own through ``Controller.tensorboard_scalars``.  :func:`log_recorded` writes the same tags from
a finished run's recorded arrays (the sweep driver, which gets the results of worker processes).

And, every ``hist_every`` steps and at the last step, histograms of each weight matrix over
all ships (``weights_hist/W_a2`` ...).  ``final(result)`` adds the run's hyperparameters
(hparams plugin) with its final metrics (``final/rmse_x_all`` ...).  Ships other than the
selected one appear only in the histograms.

Cost (the runner calls ``step`` 1500 times an episode): one step's values are gathered
into one tensor and moved to the host once; they go out as *one* event holding every
tag of the step, from a Summary proto built once per layout.  Measured on the 2-core
dev box for the ~60 tags of an AC-TDC step: ``SummaryWriter.add_scalar`` per tag cost
about 10 s of CPU an episode (1500 steps); this path costs about 1 s.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import torch

from ..config.load import config_to_toml
from ..errors import ConfigError
from ..io.atomic import sigint_deferred

AXES = ("x", "y", "psi")
# info keys holding a (B, 3) vector, logged under control/<key>_<axis>
VECTOR_KEYS = ("u_tdc", "u_ac")
# info keys holding a (B,) per-ship scalar, logged under learner/<key>
LEARNER_KEYS = ("J", "e_c", "e_a", "n_critic_steps", "n_actor_steps", "rho_c", "rho_a")
# what the runner adds to every controller's info: Gamma and its stochastic part (eq. 3, 4; D8)
DISTURBANCE_SCALARS = {"gamma": "disturbance", "gamma_tilde": "disturbance"}
# the built-in controllers' per-step outputs (info key -> namespace), when the caller names none
DEFAULT_SCALARS = {**{k: "control" for k in VECTOR_KEYS}, **{k: "learner" for k in LEARNER_KEYS}}
# namespaces in tag order; a (B, 3) output of the vector ones gets _x, _y, _psi tags
NAMESPACES = ("control", "disturbance", "learner")
VECTOR_NAMESPACES = ("control/", "disturbance/")
# final metrics from result.aggregate[name]["mean"] (D31), plus n_diverged
FINAL_METRICS = tuple(f"rmse_{ax}_{w}" for w in ("all", "after") for ax in AXES) + ("effort_all",)


# --------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------

class _ScalarRow:
    """One event's worth of scalars under fixed tags: the Summary proto is built once and
    only its values are set per step (five times cheaper than building it afresh)."""

    def __init__(self, tags):
        from tensorboard.compat.proto.summary_pb2 import Summary

        self.tags = list(tags)
        self.summary = Summary(value=[Summary.Value(tag=t, simple_value=0.0) for t in self.tags])
        self._values = list(self.summary.value)

    def write(self, writer, values, step: int) -> None:
        if len(values) != len(self._values):
            raise ValueError(f"{len(values)} values for {len(self._values)} tags")
        for slot, v in zip(self._values, values):
            slot.simple_value = v
        if self._values:
            writer._get_file_writer().add_summary(self.summary, step)


def close_writer(writer) -> None:
    """``writer.close()`` (flush, then join tensorboard's writer thread) with a Ctrl-C that arrives
    meanwhile held back until it has finished (:func:`acship.io.atomic.sigint_deferred`): an
    interrupted close would leave the thread writing into a temporary folder the caller is about
    to remove (a traceback from that thread)."""
    with sigint_deferred():
        writer.close()


def _open_writer(logdir: Path):
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(logdir), max_queue=100, flush_secs=30)


def _write_scalars(writer, tags, values, step: int) -> None:
    """Scalars as one event (one record, one checksum)."""
    _ScalarRow(tags).write(writer, values, step)


def _flatten(prefix: str, obj, out: dict) -> None:
    for f in dataclasses.fields(obj):
        key = f"{prefix}.{f.name}"
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            _flatten(key, v, out)
        elif isinstance(v, bool):
            out[key] = "true" if v else "false"  # torch would store a bool as the number 0/1
        elif isinstance(v, (int, float, str)):
            out[key] = v
        elif (isinstance(v, list) and f.metadata.get("length") == len(AXES)
              and all(isinstance(x, (int, float)) for x in v)):
            for ax, x in zip(AXES, v):  # per-axis gains: one number each, so they can be plotted
                out[f"{key}_{ax}"] = float(x)
        else:
            out[key] = str(v)  # hidden sizes and the like: categorical


def hparams_from_config(cfg) -> dict:
    """The run's hyperparameters for the hparams plugin: the controller's and learner's
    fields flattened to ``controller.kp_x``, ``controller.learner.rule`` ... (numbers or
    strings), with the run's name, seed and batch."""
    out = {"name": cfg.name, "seed": cfg.seed, "batch": cfg.batch}
    _flatten("controller", cfg.controller, out)
    return out


def final_metrics(result) -> dict:
    """``final/<name>``: result.aggregate[name]["mean"] for :data:`FINAL_METRICS`
    (those present) and ``final/n_diverged`` = len(result.diverged)."""
    agg = result.aggregate
    out = {f"final/{n}": float(agg[n]["mean"]) for n in FINAL_METRICS if n in agg}
    out["final/n_diverged"] = float(len(result.diverged))
    return out


def _per_ship_tags(prefix: str, shape: tuple) -> list[str]:
    """Tags of one ship's slice of a (B, *shape) tensor."""
    if len(shape) == 0 or shape == (1,):
        return [prefix]
    if shape == (len(AXES),) and prefix.startswith(VECTOR_NAMESPACES):
        return [f"{prefix}_{ax}" for ax in AXES]
    if len(shape) == 2:
        return [f"{prefix}/{j}_{k}" for j in range(shape[0]) for k in range(shape[1])]
    return [f"{prefix}/{i}" for i in range(math.prod(shape))]


def scalar_tags(per_namespace, weights=()) -> list[str]:
    """The per-step tags of one step: tracking/, control/U, then each namespace's outputs
    (``per_namespace``: for each of :data:`NAMESPACES`, ((name, per-ship shape), ...)), then weights/."""
    tags = [f"tracking/e_{ax}" for ax in AXES] + [f"control/U_{ax}" for ax in AXES]
    for space, group in zip(NAMESPACES, per_namespace):
        for name, shape in group:
            tags += _per_ship_tags(f"{space}/{name}", shape)
    for name, shape in weights:
        tags += _per_ship_tags(f"weights/{name}", shape)
    return tags


# --------------------------------------------------------------------------
# Loggers
# --------------------------------------------------------------------------

class RunLogger:
    """TensorBoard events of one run under ``logdir`` (see the module docstring).

    ``step(k, e, U, info)``: e (B, 3) tracking error at t_k, U (B, 3), info the
    controller's per-ship tensors for the step: ``u_tdc`` (B, 3); for AC-TDC also
    ``u_ac`` (B, 3), ``J``, ``e_c``, ``e_a``, ``n_critic_steps``, ``n_actor_steps``,
    ``rho_c``, ``rho_a`` (B,) and ``weights``, a dict of (B, n_in, n_out) tensors whose
    every entry is logged as a scalar for the selected ship (put only the output
    layers there: W_a2 is 30 tags, W_a1 would be 120).  Missing keys are skipped.

    ``close()`` flushes and closes the writer; ``final(result)`` (before or after
    ``close``) writes the hyperparameters and final metrics, opening a second event
    file in the same folder when the first is closed (TensorBoard reads both as one run).
    ``step_offset`` is added to k (to lay episodes end to end in one folder).
    """

    def __init__(self, logdir: str | Path, cfg, hist_every: int = 50, hist_bins: int = 30,
                 step_offset: int = 0, scalars: dict | None = None):
        if not 0 <= cfg.log.ship < cfg.batch:
            raise ConfigError(f"log.ship: {cfg.log.ship!r} is out of range; allowed 0 .. {cfg.batch - 1} "
                              f"(batch = {cfg.batch})")
        if hist_every < 1:
            raise ValueError(f"hist_every: expected an integer >= 1, got {hist_every!r}")
        self.logdir = Path(logdir)
        self.cfg = cfg
        self.ship = cfg.log.ship
        self.every = cfg.log.every
        self.hist_every = hist_every
        self.hist_bins = hist_bins
        self.step_offset = step_offset
        # the controller's declared per-step outputs (Controller.tensorboard_scalars); None: the built-ins'
        self.scalars = {**(DEFAULT_SCALARS if scalars is None else scalars), **DISTURBANCE_SCALARS}
        self.last_step = cfg.steps - 1
        self._layout = None
        self._row: _ScalarRow | None = None
        self.writer = _open_writer(self.logdir)
        self.writer.add_text("run/config", "```toml\n" + config_to_toml(cfg) + "\n```", step_offset)
        self._closed = False

    def _tags_for(self, layout) -> list[str]:
        *per_ns, weights = layout
        return scalar_tags(per_ns, weights)

    @torch.no_grad()
    def step(self, k: int, e: torch.Tensor, U: torch.Tensor, info: dict) -> None:
        """Log step k's scalars (tracking error e, input U, the controller's info) and weight histograms."""
        if self._closed:
            raise RuntimeError("RunLogger.step after close()")
        weights = info.get("weights") or {}
        scalars = k % self.every == 0
        hist = bool(weights) and (k % self.hist_every == 0 or k == self.last_step)
        if not (scalars or hist):
            return
        step = self.step_offset + k
        if scalars:
            names = [[n for n, ns in self.scalars.items() if ns == space and n in info] for space in NAMESPACES]
            layout = (*(tuple((n, tuple(info[n].shape[1:])) for n in group) for group in names),
                      tuple((n, tuple(w.shape[1:])) for n, w in weights.items()))
            if layout != self._layout:
                self._layout, self._row = layout, _ScalarRow(self._tags_for(layout))
            s = self.ship
            parts = [e[s], U[s]]
            for group in names:
                parts += [info[n][s].reshape(-1) for n in group]
            parts += [w[s].reshape(-1) for w in weights.values()]
            values = torch.cat(parts).cpu().tolist()  # the step's one host sync
            self._row.write(self.writer, values, step)
        if hist:
            for name, w in weights.items():
                v = w.detach().reshape(-1).cpu().numpy()
                v = v[np.isfinite(v)]  # a diverged ship's weights may be NaN
                if v.size:
                    self.writer.add_histogram(f"weights_hist/{name}", v, step, bins=self.hist_bins)

    def close(self) -> None:
        """Flush and close the event file (once)."""
        if not self._closed:
            close_writer(self.writer)
            self._closed = True

    def final(self, result) -> None:
        """Hyperparameters (hparams plugin) and final metrics, at step T."""
        from torch.utils.tensorboard.summary import hparams

        hp = hparams_from_config(self.cfg)
        metrics = final_metrics(result)
        step = self.step_offset + self.cfg.steps
        writer = self.writer if not self._closed else _open_writer(self.logdir)
        try:
            fw = writer._get_file_writer()
            for s in hparams(hp, metrics):  # experiment, session start, session end
                fw.add_summary(s, step)
            _write_scalars(writer, list(metrics), list(metrics.values()), step)
        finally:
            if writer is not self.writer:
                close_writer(writer)
            else:
                writer.flush()


class EpisodeLogger:
    """Per-episode curves of ``acship train`` under ``logdir``: ``episode(i, metrics)``
    writes ``episode/<name>`` at step i for each entry of ``metrics``: a number, a
    summary dict (its ``"mean"``, as in ``RunResult.aggregate``) or a per-ship array
    (the mean of its finite values)."""

    def __init__(self, logdir: str | Path):
        self.logdir = Path(logdir)
        self.writer = _open_writer(self.logdir)
        self._closed = False

    @staticmethod
    def _value(name, v) -> float:
        if isinstance(v, dict):
            if "mean" not in v:
                raise TypeError(f"EpisodeLogger.episode: metric {name!r} is a dict without 'mean'")
            v = v["mean"]
        if isinstance(v, bool) or v is None or isinstance(v, str):
            raise TypeError(f"EpisodeLogger.episode: metric {name!r} is {v!r}; expected a number, "
                            "a summary dict with 'mean', or a per-ship array")
        if isinstance(v, torch.Tensor):
            v = v.detach().cpu().numpy()
        a = np.asarray(v, dtype=np.float64)
        if a.ndim == 0:
            return float(a)
        a = a[np.isfinite(a)]
        return float(a.mean()) if a.size else float("nan")

    def episode(self, i: int, metrics: dict) -> None:
        """Log episode ``i``'s metrics under ``episode/``."""
        if self._closed:
            raise RuntimeError("EpisodeLogger.episode after close()")
        tags = [f"episode/{n}" for n in metrics]
        values = [self._value(n, v) for n, v in metrics.items()]
        _write_scalars(self.writer, tags, values, i)

    def close(self) -> None:
        """Flush and close the event file (once)."""
        if not self._closed:
            close_writer(self.writer)
            self._closed = True


def log_recorded(logdir: str | Path, cfg, arrays: dict, scalars: dict | None = None) -> int:
    """RunLogger's per-step tags for ship ``cfg.log.ship``, every ``cfg.log.every`` steps, from a
    finished run's recorded arrays (the sweep driver gets its cells' results from worker
    processes).  The values are those a :class:`RunLogger` in the run would have written at the
    recorded steps (``record.every``); the output weights come from their recorded arrays
    (``W_a2_t`` ..., when the log ship is one of ``record.ships``); histograms are left out.
    ``scalars`` as for :class:`RunLogger`.  Returns the steps written."""
    B = int(np.shape(arrays["U"])[1])
    ship = cfg.log.ship if cfg.log.ship < B else 0  # a sweep cell's batch may be below log.ship
    steps = np.asarray(arrays["input_step_index"])
    at = {int(k): i for i, k in enumerate(np.asarray(arrays["step_index"]))}
    rows = np.array([at[int(k)] for k in steps], dtype=np.int64)  # the state samples at the input steps
    e = np.asarray(arrays["eta_d"], dtype=np.float64)[rows, ship] - np.asarray(arrays["eta"], np.float64)[rows, ship]
    e[:, 2] = np.remainder(e[:, 2] + math.pi, 2.0 * math.pi) - math.pi  # D15, as the runner wraps it
    declared = {**(DEFAULT_SCALARS if scalars is None else scalars), **DISTURBANCE_SCALARS}
    per_ns, columns = [], [e, np.asarray(arrays["U"], dtype=np.float64)[:, ship]]
    for space in NAMESPACES:
        group = []
        for name, ns in declared.items():
            a = arrays.get(name)
            if ns != space or a is None or np.ndim(a) < 2 or np.shape(a)[0] != len(steps):
                continue
            group.append((name, tuple(np.shape(a)[2:])))
            columns.append(np.asarray(a, dtype=np.float64)[:, ship].reshape(len(steps), -1))
        per_ns.append(tuple(group))
    weights = []   # the recorded ships' output weights over time (record.ships), when the log ship is one
    ws = list(np.asarray(arrays.get("weights_ships", []), dtype=np.int64))
    for name in sorted(k for k in arrays if k.startswith("W_") and k.endswith("_t")):
        a = np.asarray(arrays[name])
        if ship in ws and a.ndim >= 3 and a.shape[0] == len(steps):
            w = a[:, ws.index(ship)]
            weights.append((name[:-2], tuple(w.shape[1:])))
            columns.append(np.asarray(w, dtype=np.float64).reshape(len(steps), -1))
    values = np.concatenate(columns, axis=1)
    row = _ScalarRow(scalar_tags(per_ns, weights))
    n = 0
    with sigint_deferred():   # a finished run's replay: short, and never left with its thread running
        writer = _open_writer(Path(logdir))
        try:
            for i, k in enumerate(steps):
                if int(k) % cfg.log.every == 0:
                    row.write(writer, values[i].tolist(), int(k))
                    n += 1
        finally:
            close_writer(writer)
    return n
