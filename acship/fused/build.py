"""Compile the fused kernel (csrc/fused.cpp) at first use and load it with ctypes (issue 13).

The shared library is cached under ``$ACSHIP_CACHE/fused/<key>/`` (default
``~/.cache/acship/fused/<key>/``), where the key hashes the source, the
compiler flags, the compiler's version and, because the build uses
``-march=native``, the CPU's model and instruction-set flags: a cache shared
between machines never hands one CPU another's instructions.  A build
compiles to a temporary name in that folder and renames it into place, so two
processes building at once both end up loading a whole file.

The flags (acship/fused/flags.py, docs/KERNEL.md): the vector path ``ACSHIP_FUSED_ISA`` (``native``, the
default: the best this CPU runs; or ``avx512``, ``avx2``, ``portable``), passed to the source
as ``-DACSHIP_ISA``; a path the CPU cannot run is a :class:`acship.errors.ConfigError` naming
the setting and the CPU's instruction sets.  ``-fopenmp`` where a probe program builds and runs
with it (the answer is cached per compiler), else the kernel's std::thread pool, said in one
log line.  ``$CXX`` (else g++) compiles.

:func:`build` returns the loaded library, or None with one warning line
(:class:`FusedUnavailableWarning`) naming why: no compiler, a failed build,
``ACSHIP_FUSED_DISABLE=1`` or ``ACSHIP_FUSED_FORCE_FAIL=1`` (the test hook
for the fallback).  Callers then take the eager fast path.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
import warnings
from pathlib import Path

from ..logs import get_logger
from .flags import build_flags, compiler_tag, cpu_signature, openmp_choice, requested_isa

SOURCE = Path(__file__).resolve().parent / "csrc" / "fused.cpp"
ABI_VERSION = 2   # 2: the float32 instantiation (fused_run_f32, ...)
LIB_NAME = "fused.so"

_lock = threading.Lock()
_loaded: dict[str, ctypes.CDLL] = {}   # library path -> loaded library
LOG = get_logger("acship.fused")


class FusedUnavailableWarning(RuntimeWarning):
    """The fused kernel cannot be used in this process; the eager path runs instead."""


def cache_root() -> Path:
    return Path(os.environ.get("ACSHIP_CACHE") or Path.home() / ".cache" / "acship").expanduser()


def compiler() -> str | None:
    """$CXX, else g++ on the PATH."""
    cxx = os.environ.get("CXX") or "g++"
    return shutil.which(cxx)


@functools.lru_cache(maxsize=None)
def compiler_version(cxx: str) -> str:
    try:
        out = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (out.strip().splitlines() or ["unknown"])[0]


def build_key(cxx: str, flags: tuple[str, ...], version: str) -> str:
    h = hashlib.sha256()
    h.update(SOURCE.read_bytes())
    h.update(repr((flags, version, ABI_VERSION)).encode())
    if any(f.endswith("=native") for f in flags):
        h.update(cpu_signature().encode())
    return h.hexdigest()[:20]


def _why_disabled() -> str | None:
    if os.environ.get("ACSHIP_FUSED_DISABLE", "") not in ("", "0"):
        return "disabled by ACSHIP_FUSED_DISABLE"
    if os.environ.get("ACSHIP_FUSED_FORCE_FAIL", "") not in ("", "0"):
        return "build failure forced by ACSHIP_FUSED_FORCE_FAIL"
    return None


def _warn(why: str) -> None:
    warnings.warn(f"acship.fused: {why}; the eager fast path runs instead", FusedUnavailableWarning, stacklevel=3)


def compile_library(out_dir: Path, cxx: str, flags: tuple[str, ...]) -> tuple[Path | None, str, float]:
    """Compile into ``out_dir/fused.so`` atomically.  Returns (path or None, compiler message, seconds)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / LIB_NAME
    fd, tmp = tempfile.mkstemp(prefix=".fused.", suffix=".so.tmp", dir=out_dir)
    os.close(fd)
    t0 = time.perf_counter()
    try:
        p = subprocess.run([cxx, *flags, "-o", tmp, str(SOURCE)], capture_output=True, text=True, timeout=600)
        seconds = time.perf_counter() - t0
        if p.returncode != 0:
            msg = (p.stderr.strip().splitlines() or [f"exit status {p.returncode}"])[-1]
            return None, msg, seconds
        os.replace(tmp, final)
        return final, "", seconds
    except (OSError, subprocess.SubprocessError) as exc:
        return None, str(exc), time.perf_counter() - t0
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    if lib.fused_abi_version() != ABI_VERSION:
        raise OSError(f"{path}: ABI version {lib.fused_abi_version()}, expected {ABI_VERSION}")
    i64, vp = ctypes.c_int64, ctypes.c_void_p
    for suffix in ("", "_f32"):                 # the float64 and the float32 instantiation
        run = getattr(lib, "fused_run" + suffix)
        run.argtypes = [vp, vp, vp]
        run.restype = ctypes.c_int
        getattr(lib, "fused_block_width" + suffix).restype = ctypes.c_int
        tanh = getattr(lib, "fused_tanh" + suffix)
        tanh.argtypes = [i64, vp, vp]
        tanh.restype = None
    for name in ("fused_block_doubles", "fused_block_floats"):
        getattr(lib, name).argtypes = [i64, i64]
        getattr(lib, name).restype = i64
    for name in ("fused_int_params", "fused_float_params", "fused_pointers"):
        getattr(lib, name).restype = i64
    lib.fused_isa.restype = ctypes.c_char_p
    lib.fused_openmp.restype = ctypes.c_int
    lib.fused_default_threads.restype = i64
    for name in ("fused_fma_loop", "fused_muladd_loop"):
        getattr(lib, name).argtypes = [i64]
        getattr(lib, name).restype = ctypes.c_double
    return lib


def build() -> ctypes.CDLL | None:
    """The loaded kernel library, compiled on first use; None (and one warning) if it cannot be had.

    The library object carries ``acship_build_info``: its path, key, flags, compiler, vector path,
    whether its threads are OpenMP's, whether this call compiled it and how long that took.  A
    vector path (``$ACSHIP_FUSED_ISA``) this CPU cannot run raises ConfigError.
    """
    why = _why_disabled()
    if why:
        _warn(why)
        return None
    requested_isa()                     # a bad ACSHIP_FUSED_ISA is bad input, with or without a compiler
    if not SOURCE.is_file():
        _warn(f"the kernel source {SOURCE} is missing from this installation")
        return None
    cxx = compiler()
    if cxx is None:
        _warn(f"no C++ compiler ({os.environ.get('CXX') or 'g++'} is not on the PATH)")
        return None
    version = compiler_version(cxx)
    candidates = build_flags(cxx, version, cache_root() / "fused")          # ConfigError: a path this CPU cannot run
    with _lock:
        errors = []
        for isa, flags in candidates:
            key = build_key(cxx, flags, version)
            folder = cache_root() / "fused" / key
            path, compiled, seconds = folder / LIB_NAME, False, 0.0
            if str(path) in _loaded:
                return _loaded[str(path)]
            if not path.is_file():
                try:
                    built, msg, seconds = compile_library(folder, cxx, flags)
                except OSError as exc:  # the cache folder cannot be written: build in a temporary one
                    built, msg, seconds = compile_library(Path(tempfile.mkdtemp(prefix="acship-fused-")), cxx, flags)
                    if built is None:
                        msg = f"{msg} (and {folder}: {exc})"
                if built is None:
                    errors.append(f"{' '.join(flags)}: {msg}")
                    continue
                path, compiled = built, True
            try:
                lib = _load(path)
            except (OSError, AttributeError) as exc:
                errors.append(f"loading {path}: {exc}")
                continue
            openmp = bool(lib.fused_openmp())
            lib.acship_build_info = {"path": str(path), "key": key, "flags": list(flags), "compiler": cxx,
                                     "compiler_version": version, "compiled_now": compiled,
                                     "compile_seconds": seconds, "isa": lib.fused_isa().decode(),
                                     "openmp": openmp, "default_threads": int(lib.fused_default_threads())}
            if not openmp:                          # once: the library is loaded once per process
                _say_no_openmp(cxx, version)
            _loaded[str(folder / LIB_NAME)] = lib   # also when it was built in a temporary folder
            return lib
        _warn("the C++ build failed (" + "; ".join(errors) + ")")
        return None


def _say_no_openmp(cxx: str, version: str) -> None:
    """The one line a process logs when its kernel has no OpenMP (docs/KERNEL.md)."""
    why = openmp_choice(cxx, version, cache_root() / "fused")[1]
    LOG.warning(f"acship.fused: built without OpenMP ({Path(cxx).name}: {why or 'not used'}); the kernel runs its "
                "ship blocks on std::thread")


def build_summary(lib) -> str:
    """'avx2 g++ 12.2.0 OpenMP': the vector path, compiler and threading of ``lib`` (None: '-')."""
    info = getattr(lib, "acship_build_info", None) or {}
    if not info:
        return "-"
    threads = "OpenMP" if info.get("openmp") else "std::thread"
    return f"{info['isa']} {compiler_tag(info['compiler'], info['compiler_version'])} {threads}"
