"""The arrays of a run folder's ``trajectory.npz``: what is stored, and how every version reads back.

Format version 2 (``format_version`` = 2 in trajectory.npz and metrics.json):

- per-ship arrays as (S, B, ...), S the recorded samples (state arrays: T+1 at record.every = 1,
  input arrays: T), B the ships; floats in ``record.dtype`` (``auto``: the run's dtype);
- ``eta_d`` once, as (S, 3): the reference path is the same for every ship (the runner evaluates
  it once, a (1, 3) :class:`~acship.control.base.Reference` per step, D10);
- a field equal, bit for bit, to another is not stored, and ``same_as`` says so: a TDC run's
  ``u_tdc`` is its ``U`` (eq. 17 is the whole input; eq. 23 adds nothing without an actor), listed
  as ``"u_tdc=U"``.  Together these were 29% of a TDC trajectory file in version 1.

Format version 1 (before; no ``format_version`` key): ``eta_d`` stored per ship, (S, B, 3);
``u_tdc`` stored even where it equals ``U``; floats in the run's dtype.

:func:`unpack` returns one shape whatever the version, the in-memory one of
:class:`~acship.engine.runner.RunResult`: ``eta_d`` (S, B, 3) as a read-only broadcast view of
the (S, 3) path (no copy), and an omitted field as the very array it equals.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError

FORMAT_VERSION = 2
#: (field, the field it may equal): a field equal to its partner bit for bit is left out of the file
ALIASES = (("u_tdc", "U"),)
#: one-dimensional arrays (time grids, indices) keep their dtype; per-ship float arrays take record.dtype
DTYPES = {"float32": np.float32, "float64": np.float64}


def _same_for_every_ship(a: np.ndarray) -> bool:
    if a.ndim != 3 or a.shape[1] == 0:
        return False
    if a.strides[1] == 0:  # a broadcast view: one path by construction
        return True
    return bool(np.array_equal(a, np.broadcast_to(a[:, :1], a.shape), equal_nan=True))


def pack(arrays: dict, dtype: str = "auto") -> dict:
    """The arrays as trajectory.npz stores them (format version 2, see the module docstring)."""
    if dtype not in ("auto", *DTYPES):
        raise ConfigError(f"record.dtype: {dtype!r} is not allowed; allowed values: 'auto', 'float32', 'float64'")
    same = []
    for name, other in ALIASES:
        a, b = arrays.get(name), arrays.get(other)
        if a is not None and b is not None and np.shape(a) == np.shape(b) and \
                np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True):
            same.append(f"{name}={other}")
    left_out = {s.split("=", 1)[0] for s in same}
    out = {}
    for k, v in arrays.items():
        if k in left_out:
            continue
        a = np.asarray(v)
        if k == "eta_d" and _same_for_every_ship(a):
            a = a[:, 0]
        if dtype != "auto" and a.dtype.kind == "f" and a.ndim >= 2:
            a = a.astype(DTYPES[dtype])
        out[k] = np.ascontiguousarray(a)
    out["format_version"] = np.int64(FORMAT_VERSION)
    if same:
        out["same_as"] = np.array(same)
    return out


def unpack(stored: dict, where: str = "trajectory.npz") -> tuple[dict, int]:
    """(arrays in the one documented shape, format version) from a trajectory.npz's arrays."""
    arrays = dict(stored)
    version = int(arrays.pop("format_version", 1))
    if version > FORMAT_VERSION:
        raise ConfigError(f"{where}: format_version {version} is newer than this acship reads "
                          f"(1 .. {FORMAT_VERSION}); update acship")
    for pair in np.asarray(arrays.pop("same_as", []), dtype=str).ravel():
        name, other = pair.split("=", 1)
        if other not in arrays:
            raise ConfigError(f"{where}: same_as names {other!r}, which the file does not hold")
        arrays[name] = arrays[other]
    eta_d = arrays.get("eta_d")
    if eta_d is not None and eta_d.ndim == 2:
        ref = arrays.get("eta")
        ships = ref.shape[1] if ref is not None and ref.ndim == 3 else 1
        arrays["eta_d"] = np.broadcast_to(eta_d[:, None, :], (eta_d.shape[0], ships, eta_d.shape[1]))
    return arrays, version
