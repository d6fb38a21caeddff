"""``acship sweep SWEEP.toml --out DIR``: an ablation grid of batched runs.

A sweep file names a base config, a grid (cartesian product) and/or a list of
cells of config overrides, and the ships per cell.  A cell is ONE batched run
(``batch = ships``, :func:`acship.runner.simulate`); ship b of every cell draws
the same random streams (same seed, per-ship streams of acship.seeding), so
cells are compared on common random numbers.  The format is documented in
``docs/SWEEP.md``.

Layout of ``--out``::

    sweep.toml          copy of the sweep file
    plan.json           the expanded cells (id, label, columns, overrides)
    results.csv         tidy: one row per cell and metric
    errors.json         failed cells with their error and traceback
    plots/*.png         chosen by the grid's shape (acship.sweep_plots)
    tensorboard/<cell>/ hparams view: each cell's columns and final metrics
    cells/<cell>/       write_run's files, then done.json (written last)

Crash safety: every file goes through acship.io (temporary name, then
rename); a cell's ``done.json`` is written after all its other files, so a
cell folder without it is half-written and ``--resume`` reruns it.  Only the
driver process writes; workers (processes or Ray tasks) return results.

Worker processes die with their driver: they ignore SIGINT (Ctrl-C
to the terminal's process group reaches the driver alone, so no worker prints
a traceback), and each exits as soon as its parent is gone (Linux's parent-death
signal, and a watchdog thread that polls the parent). On an interrupt the
driver records every cell that has finished, kills the workers and exits at
once; ``--resume`` reruns the rest.  A sweep whose every cell is invalid is bad
input: a ConfigError before anything is written.
"""

from __future__ import annotations

import copy
import os
import sys
import traceback
from pathlib import Path

from ..config import ConfigError, config_from_dict
from ..io.atomic import atomic_write_json, atomic_write_text, out_lock
from .sweep_results import (  # noqa: F401  (the API tests and scripts use as acship.sweeps.sweep.*)
    SweepWriter,
    _columns_of,
    _payload,
    _ship_values,
    cell_rows,
    cell_summary,
    derived_metrics,
    prepare_sweep_out,
)
from .sweep_spec import Cell, Sweep, load_sweep  # noqa: F401


def run_cell(payload: dict) -> dict:
    """Validate and simulate one cell; never raises for a bad cell (the error is returned).

    payload: {"cell_id", "raw" (merged raw config), "threads"}.  Returns
    {"cell_id", "status": "ok" | "failed", "result" (RunResult) | "error", "traceback"}.
    """
    from ..control.base import CONTROLLERS
    from ..engine import runner
    from ..engine.build import torch_threads

    try:
        with torch_threads(int(payload.get("threads", 1))):
            cfg = config_from_dict(copy.deepcopy(payload["raw"]))
            # progress inside the cell (steps, ships, elapsed, remaining) when run in the driver
            result = runner.simulate(cfg, progress=bool(payload.get("progress", False)))
        result.per_ship.update(derived_metrics(result.per_ship, result.arrays))
        result.per_ship.update(CONTROLLERS.get(cfg.controller.kind).derived_metrics(cfg, result.arrays))
        return {"cell_id": payload["cell_id"], "status": "ok", "result": result}
    except Exception as exc:  # a failing cell is recorded and the sweep goes on
        msg = str(exc).splitlines()[0] if str(exc) else ""
        return {"cell_id": payload["cell_id"], "status": "failed",
                "error": f"{type(exc).__name__}: {msg}", "traceback": traceback.format_exc()}


def _plan_json(sweep: Sweep) -> dict:
    from .._version import environment

    return {"environment": environment(), "name": sweep.name, "description": sweep.description,
            "ships": sweep.ships, "seed": sweep.seed,
            "metrics": sweep.metrics, "columns": sweep.columns,
            "cells": [{"cell_id": c.cell_id, "index": c.index, "label": c.label, "base": str(c.base),
                       "axes": c.axes, "overrides": c.overrides, "spec_hash": c.spec_hash}
                      for c in sweep.cells]}


def _log(msg: str, bar=None) -> None:
    """A line on stderr that keeps the progress bars whole (tqdm.write while one shows)."""
    if bar is not None and not bar.disable:
        bar.write(msg, file=sys.stderr)
    else:
        print(msg, file=sys.stderr, flush=True)


_TRACEBACKS: dict[str, str] = {}   # cell id -> the traceback of its pre-validation error (errors.json)


def _pre_validate(c: Cell) -> str | None:
    try:
        config_from_dict(copy.deepcopy(c.raw))
    except ConfigError as exc:
        _TRACEBACKS[c.cell_id] = traceback.format_exc()
        return f"ConfigError: {str(exc).splitlines()[0]}"
    return None


def run_sweep(sweep: Sweep, out: str | Path, backend: str = "local", jobs: int = 1, address: str | None = None,
              resume: bool = False, force: bool = False, plots: bool = True, progress: bool = True) -> dict:
    """Run (or finish) a sweep into ``out``; returns {"ran", "skipped", "failed", "rows"}.

    ``progress``: a bar over the cells and, for cells run in this process, one over the running
    cell's steps, on stderr when it is a terminal (tqdm's ``disable=None``); the per-cell lines
    go to stderr too.  ``progress=False`` (``--quiet``): neither, only failures and warnings."""
    out = Path(out)
    if backend not in ("local", "ray"):
        raise ConfigError(f"--backend: {backend!r} is not allowed; allowed values: 'local', 'ray'")
    if jobs < 1:
        raise ConfigError(f"--jobs: expected an integer >= 1, got {jobs}")
    if backend == "ray" and address:
        ray_reachable(address)   # before anything is written: an unreachable cluster leaves no plan.json
    from ..engine.folders import check_out

    check_out(out)
    with out_lock(out):   # held for the whole sweep: a second driver into the folder is refused
        return _run_sweep_locked(sweep, out, backend, jobs, address, resume, force, plots, progress)


def write_per_ship(out: Path, sweep: Sweep, records: dict) -> Path:
    """per_ship.csv: every finished cell's per-ship values of the sweep's metrics (cell, its
    columns, metric, ship, value), small enough to commit, so that every table of the sweep can
    be recomputed without running it again."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["cell", *sweep.columns, "metric", "ship", "value"])
    for c in sweep.cells:
        rec = records.get(c.cell_id)
        if rec is None or rec.get("status") != "ok":
            continue
        cols = [rec.get("columns", {}).get(k, "") for k in sweep.columns]
        for m, vals in rec.get("per_ship", {}).items():
            for b, v in enumerate(vals):
                w.writerow([c.cell_id, *cols, m, b, "" if v is None or v != v else repr(float(v))])
    atomic_write_text(out / "per_ship.csv", buf.getvalue())
    return out / "per_ship.csv"


def drop_other_plans(out: Path, ids: set[str]) -> int:
    """Remove ``cells/<id>`` and ``tensorboard/<id>`` of cells that are not in this plan (a resume
    with other --ships or --set values): the folder then holds one sweep's cells only."""
    import shutil

    n = 0
    for sub in ("cells", "tensorboard"):
        root = out / sub
        if not root.is_dir():
            continue
        for d in root.iterdir():
            if d.is_dir() and not d.name.startswith(".") and d.name not in ids:
                shutil.rmtree(d, ignore_errors=True)
                n += sub == "cells"
    return n


def ray_reachable(address: str, timeout: float = 5.0) -> None:
    """A ConfigError naming ``--address`` when nothing answers at its host:port within ``timeout``
    seconds (Ray itself retries for minutes); 'auto' and addresses without a port are Ray's to find."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if address == "auto" or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        why = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or type(exc).__name__)
        raise ConfigError(f"--address {address!r}: no Ray cluster answers there ({why} within {timeout:g} s); "
                          "start one (ray start --head) or leave --address out for a local Ray") from None


def _run_sweep_locked(sweep, out, backend, jobs, address, resume, force, plots, progress) -> dict:
    from ..logs import Ticker

    ticker = Ticker("checking the cells", on=progress)
    errors = {}
    for i, c in enumerate(sweep.cells):
        ticker.tick(i, len(sweep.cells))
        errors[c.cell_id] = _pre_validate(c)
    if sweep.cells and all(errors.values()):  # nothing would run: bad input, not a sweep result
        first = sweep.cells[0]
        raise ConfigError(f"every cell of the sweep is invalid; cell {first.cell_id}: {errors[first.cell_id]}")
    from ..io.atomic import run_kind

    if run_kind(out) not in (None, "sweep"):
        raise ConfigError(f"--out {str(out)!r} holds a {run_kind(out)} run, not a sweep; choose another folder")
    prepare_sweep_out(out, resume, force)
    if resume:
        dropped = drop_other_plans(out, {c.cell_id for c in sweep.cells})
        if dropped and progress:
            _log(f"acship sweep: {dropped} cell(s) of an earlier plan removed (their config is not in this one: "
                 "changed --ships or --set)")
    atomic_write_text(out / "sweep.toml", sweep.raw_text)
    atomic_write_json(out / "plan.json", _plan_json(sweep))
    wr = SweepWriter(out, sweep)

    todo: list[Cell] = []
    skipped = 0
    for c in sweep.cells:
        rec = wr.finished(c) if resume else None
        if rec is not None:
            wr.records[c.cell_id] = rec
            skipped += 1
            continue
        err = errors[c.cell_id]
        if err is not None:  # an invalid override: recorded, never dispatched
            wr.record_failed(c, err, _TRACEBACKS.pop(c.cell_id, ""))
            _log(f"acship sweep: cell {c.cell_id} failed: {err}")
            continue
        todo.append(c)
    if skipped and progress:
        _log(f"acship sweep: {skipped} finished cell(s) kept (--resume)")
    by_id = {c.cell_id: c for c in todo}
    n_total, n_done = len(todo), 0

    from ..logs import progress_bar

    bar = progress_bar(total=n_total, desc=f"acship sweep {sweep.name}", unit="cell", enabled=progress)

    def on_result(res: dict) -> None:
        nonlocal n_done
        c = by_id[res["cell_id"]]
        n_done += 1
        if res["status"] == "ok":
            rec = wr.record_ok(c, res["result"])
            if progress:
                _log(f"acship sweep: [{n_done}/{n_total}] {c.cell_id} ok ({rec['wall_time']:.2f} s, "
                     f"{rec['diverged']} diverged)", bar)
        else:
            wr.record_failed(c, res["error"], res.get("traceback", ""))
            _log(f"acship sweep: [{n_done}/{n_total}] {c.cell_id} failed: {res['error']}", bar)
        wr.write_tables()  # a live table after every cell
        bar.update(1)

    payloads = [_payload(c, sweep) for c in todo]
    if jobs > 1 or backend == "ray":
        payloads = _slow_first(payloads)
    try:
        if backend == "ray":
            _run_ray(payloads, on_result, jobs, address)
        elif jobs > 1 and len(payloads) > 1:
            _run_pool(payloads, on_result, jobs)
        else:
            for p in payloads:
                bar.set_postfix_str(f"{p['cell_id']}, {sweep.ships} ships")
                on_result(run_cell({**p, "progress": progress and not bar.disable}))
    except BaseException:  # interrupted: the table lists every cell whose done-marker is written
        for c in sweep.cells:
            if c.cell_id not in wr.records and (rec := wr.finished(c)) is not None:
                wr.records[c.cell_id] = rec
        wr.write_tables()
        raise
    finally:
        bar.close()

    rows = wr.write_tables(final=True)
    write_per_ship(out, sweep, wr.records)
    if plots:
        from .sweep_plots import plot_sweep

        try:
            plot_sweep(sweep, rows, out / "plots")
        except Exception as exc:  # a plot must not lose a finished sweep's table
            _log(f"acship sweep: plots skipped ({type(exc).__name__}: {exc})")
    failed = sum(1 for r in wr.records.values() if r["status"] != "ok")
    return {"ran": n_total, "skipped": skipped, "failed": failed, "rows": rows}


def _slow_first(payloads: list[dict]) -> list[dict]:
    """Dispatch order for parallel backends: the cells the fused kernel cannot run (the eager
    runner, 100-1000x slower) first, so that one of them does not start last and leave the other
    workers idle (longest first, with the kernel's support as the estimate); otherwise the sweep's
    order.  Results do not depend on the order (each cell is its own function of its config)."""
    from ..engine.backend import runs_eagerly

    def eager(p: dict) -> bool:
        try:
            cfg = config_from_dict(copy.deepcopy(p["raw"]))
        except ConfigError:
            return False
        return runs_eagerly(cfg)

    flags = [eager(p) for p in payloads]
    return [p for p, f in zip(payloads, flags) if f] + [p for p, f in zip(payloads, flags) if not f]


def _run_pool(payloads: list[dict], on_result, jobs: int) -> None:
    """N spawned processes (spawn: no fork of a process that holds torch threads)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from .workers import ignoring_sigint, stop_workers, worker_init

    ex = ProcessPoolExecutor(max_workers=min(jobs, len(payloads)), mp_context=mp.get_context("spawn"),
                             initializer=worker_init, initargs=(os.getpid(),))
    pending: dict = {}
    try:
        with ignoring_sigint():  # the workers start during submit and inherit SIG_IGN from birth
            pending = {ex.submit(run_cell, p): p for p in payloads}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                p = pending.pop(f)
                on_result(_pool_result(f, p))
    except BaseException:
        # keep every cell that has finished, then stop at once (no wait for running cells)
        for f in [f for f in pending if f.done() and not f.cancelled()]:
            on_result(_pool_result(f, pending.pop(f)))
        stop_workers(ex)
        raise
    ex.shutdown(wait=True)


def _pool_result(f, p: dict) -> dict:
    try:
        return f.result()
    except Exception as exc:  # the worker itself died (e.g. out of memory)
        return {"cell_id": p["cell_id"], "status": "failed", "error": f"{type(exc).__name__}: worker died ({exc})"}


def _run_ray(payloads: list[dict], on_result, jobs: int, address: str | None) -> None:
    """Cells as Ray tasks: a local Ray instance by default, an existing cluster with ``address``."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs the ray extra: pip install 'acship[ray]' "
                           "(or pip install 'ray[default]>=2.9')") from None
    started = False
    if not ray.is_initialized():
        if address:
            pkg = str(Path(__file__).resolve().parent)
            ray.init(address=address, runtime_env={"py_modules": [pkg]}, log_to_driver=True)
        else:
            ray.init(num_cpus=jobs if jobs > 1 else (os.cpu_count() or 1), include_dashboard=False,
                     log_to_driver=True)
        started = True
    task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
    refs = {}
    try:
        for p in payloads:
            gpu = 1 if p["raw"].get("device") == "cuda" else 0
            refs[task.options(num_gpus=gpu).remote(p)] = p
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for r in done:
                p = refs.pop(r)
                try:
                    res = ray.get(r)
                except Exception as exc:  # the task's worker died
                    res = {"cell_id": p["cell_id"], "status": "failed",
                           "error": f"{type(exc).__name__}: Ray task failed ({str(exc).splitlines()[0]})"}
                on_result(res)
    except BaseException:
        for r in refs:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
