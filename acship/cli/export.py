"""``acship export RUN --format csv``: a saved run's trajectories and per-ship metrics as CSV files.

Three files in ``--out`` (default ``RUN/export``), long format (one row per ship and sample):

    states.csv   t, ship, then every recorded state array at the state times t_k (eta as x, y,
                 psi; nu as u, v, r; eta_d as x_d, y_d, psi_d; an observer's arrays as name_i)
    inputs.csv   t, ship, then every recorded per-step array at the input times (U as U_X, U_Y,
                 U_N; Gamma as gamma_X ...; a controller's outputs as name_i or name)
    metrics.csv  ship, diverged_step, then every per-ship metric of metrics.json (D31)

Reading a run never needs its plugins (:func:`acship.load_run`).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..io.atomic import atomic_write_text

#: column suffixes of the 3-vectors the project records (D4: inputs in X, Y, N)
_NAMES = {"eta": ("x", "y", "psi"), "nu": ("u", "v", "r"), "eta_d": ("x_d", "y_d", "psi_d"),
          "eta_hat": ("x_hat", "y_hat", "psi_hat"), "nu_hat": ("u_hat", "v_hat", "r_hat")}
_INPUT_AXES = ("X", "Y", "N")


def _columns(name: str, arr: np.ndarray, kind: str) -> tuple[list[str], np.ndarray]:
    """(column names, values (S, B, C)) of one recorded array (S, B, ...)."""
    S, B = arr.shape[:2]
    flat = np.asarray(arr, dtype=np.float64).reshape(S, B, -1)
    c = flat.shape[2]
    if c == 1:
        return [name], flat
    if c == 3 and name in _NAMES:
        return list(_NAMES[name]), flat
    if c == 3 and kind == "input":
        return [f"{name}_{a}" for a in _INPUT_AXES], flat
    return [f"{name}_{i}" for i in range(c)], flat


def _table(t: np.ndarray, arrays: dict, B: int, kind: str) -> str:
    header, blocks = ["t", "ship"], []
    for name, arr in arrays.items():
        cols, flat = _columns(name, arr, kind)
        header += cols
        blocks.append(flat)
    S = len(t)
    data = np.concatenate([np.broadcast_to(t[:, None, None], (S, B, 1)),
                           np.broadcast_to(np.arange(B, dtype=np.float64)[None, :, None], (S, B, 1)), *blocks], -1)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in data.reshape(S * B, -1):
        w.writerow([repr(float(row[0])), int(row[1])] + ["" if not np.isfinite(v) else repr(float(v)) for v in row[2:]])
    return buf.getvalue()


def export_run(run: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write states.csv, inputs.csv and metrics.csv of the run folder ``run`` into ``out``."""
    from ..io.saved import load_run

    data = load_run(run)
    out = Path(out) if out is not None else Path(run) / "export"
    B, t_s, t_u = data.batch, data.t_state, data.t_step
    states = {k: v for k, v in data.arrays.items() if isinstance(v, np.ndarray) and v.ndim >= 2
              and v.shape[:2] == (len(t_s), B) and not k.endswith("_t")}
    inputs = {k: v for k, v in data.arrays.items() if isinstance(v, np.ndarray) and v.ndim >= 2
              and v.shape[:2] == (len(t_u), B) and k not in states and not k.endswith("_t")}
    files = [out / "states.csv", out / "inputs.csv", out / "metrics.csv"]
    atomic_write_text(files[0], _table(t_s, states, B, "state"))
    atomic_write_text(files[1], _table(t_u, inputs, B, "input"))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(data.per_ship)
    w.writerow(["ship", "diverged_step", *names])
    div = np.asarray(data.arrays.get("diverged_step", np.full(B, -1)))
    for b in range(B):
        w.writerow([b, int(div[b]) if div.size == B else ""]
                   + ["" if not np.isfinite(data.per_ship[m][b]) else repr(float(data.per_ship[m][b])) for m in names])
    atomic_write_text(files[2], buf.getvalue())
    return files


def cmd_export(args) -> int:
    """``acship export``: a saved run's arrays as CSV files; exit status."""
    if args.format != "csv":
        raise ConfigError(f"--format: {args.format!r} is not allowed; allowed values: 'csv'")
    files = export_run(args.run, args.out)
    print(f"acship export: {', '.join(f.name for f in files)} -> {files[0].parent}")
    return 0
