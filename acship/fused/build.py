"""Compile the fused kernel (csrc/fused.cpp) at first use and load it with ctypes.

The shared library is cached under ``$ACSHIP_CACHE/fused/<key>/`` (default
``~/.cache/acship/fused/<key>/``), where the key hashes the source, the
compiler flags, the compiler's version, the ABI version (acship/fused/abi.py)
and, because the build uses ``-march=native``, the CPU's model and
instruction-set flags: a cache shared between machines never hands one CPU
another's instructions.  A build compiles to a temporary name in that folder
and renames it into place, so two processes building at once both end up
loading a whole file.  Beside the library, ``fused.so.json`` records its size
and SHA-256 (written atomically before the library is renamed into place); a
cached library is loaded only when it matches its record, and is rebuilt, with
one :class:`FusedCacheWarning` line, when it does not (a truncated or damaged
file would crash the process inside the dynamic loader).  The loaded library's
argument lists are checked against acship/fused/abi.py (:func:`acship.fused.abi.check`).

The compiler runs in its own process group under a small watchdog that ends the
group when the acship process ends, however it ends (Ctrl-C, SIGTERM, SIGKILL),
so no ``g++``/``cc1plus`` outlives a run; temporaries a killed build left
behind (``.fused.*.so.tmp``) are removed by the next build once they are an
hour old.  Where the cache folder cannot be written, one warning names it and
``ACSHIP_CACHE``, and the library is kept in a per-user folder under the system
temporary directory instead (``acship-<uid>/``), so later runs load it rather
than compile again.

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
import json
import os
import shutil
import stat
import subprocess
import tempfile
import threading
import time
import warnings
from pathlib import Path

from ..logs import get_logger
from .abi import ABI_VERSION, AbiMismatch
from .abi import check as check_abi
from .compiler import run_compiler
from .flags import build_flags, compiler_tag, cpu_signature, openmp_choice, requested_isa

SOURCE = Path(__file__).resolve().parent / "csrc" / "fused.cpp"
LIB_NAME = "fused.so"
RECORD_NAME = LIB_NAME + ".json"   #: size and SHA-256 of the library beside it
STALE_SECONDS = 3600               #: a build temporary older than this is a killed build's leftover

_lock = threading.Lock()
_loaded: dict[str, ctypes.CDLL] = {}   # library path -> loaded library
LOG = get_logger("acship.fused")


class FusedUnavailableWarning(RuntimeWarning):
    """The fused kernel cannot be used in this process; the eager path runs instead."""


class FusedCacheWarning(RuntimeWarning):
    """The kernel cache held a damaged library (rebuilt) or cannot be written (kept elsewhere)."""


def cache_root() -> Path:
    """The kernel cache folder: ``$ACSHIP_CACHE`` or ``~/.cache/acship``."""
    return Path(os.environ.get("ACSHIP_CACHE") or Path.home() / ".cache" / "acship").expanduser()


def compiler() -> str | None:
    """$CXX, else g++ on the PATH."""
    cxx = os.environ.get("CXX") or "g++"
    return shutil.which(cxx)


@functools.lru_cache(maxsize=None)
def compiler_version(cxx: str) -> str:
    """The first line of ``cxx --version`` (``unknown`` when it cannot run)."""
    try:
        out = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (out.strip().splitlines() or ["unknown"])[0]


def build_key(cxx: str, flags: tuple[str, ...], version: str) -> str:
    """The cache key of a build: the source, flags, compiler version and ABI (and the CPU for -march=native)."""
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


def _warn_cache(text: str) -> None:
    warnings.warn(f"acship.fused: {text}", FusedCacheWarning, stacklevel=3)


# ------------------------------------------------------------------ the library's record (size, SHA-256)
def _digest(path: Path) -> tuple[int, str]:
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
            size += len(chunk)
    return size, h.hexdigest()


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=".fused.", suffix=".json.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)           # readable where the cache is shared, as the library is
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_record(lib_path: Path, record_path: Path | None = None) -> None:
    """Record ``lib_path``'s size and SHA-256 in ``fused.so.json`` beside it, atomically."""
    size, sha = _digest(lib_path)
    _write_atomic(record_path or lib_path.with_name(RECORD_NAME), json.dumps({"size": size, "sha256": sha}) + "\n")


def verify(lib_path: Path) -> str | None:
    """None when ``lib_path`` matches its record, else what is wrong (for the warning line)."""
    try:
        record = json.loads(lib_path.with_name(RECORD_NAME).read_text())
        want_size, want_sha = int(record["size"]), str(record["sha256"])
    except FileNotFoundError:
        return f"has no record ({RECORD_NAME})"
    except (OSError, ValueError, KeyError, TypeError):
        return f"has an unreadable record ({RECORD_NAME})"
    try:
        size = lib_path.stat().st_size
        if size != want_size:
            return f"is {size} bytes where its record says {want_size}"
        if _digest(lib_path)[1] != want_sha:
            return "does not match its record's SHA-256"
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    return None


def sweep_stale(root: Path, max_age: float = STALE_SECONDS) -> list[Path]:
    """Remove build temporaries (``.fused.*.tmp``) older than ``max_age`` seconds in ``root``'s key
    folders (``root`` is a cache's ``fused/`` folder): the leftovers of builds that were killed."""
    removed = []
    now = time.time()
    for tmp in root.glob("*/.fused.*.tmp"):
        try:
            if now - tmp.stat().st_mtime > max_age:
                tmp.unlink()
                removed.append(tmp)
        except OSError:
            pass
    return removed


def compile_library(out_dir: Path, cxx: str, flags: tuple[str, ...]) -> tuple[Path | None, str, float]:
    """Compile into ``out_dir/fused.so`` atomically, with its record.  Returns (path or None, compiler
    message, seconds); raises OSError when ``out_dir`` cannot be written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / LIB_NAME
    fd, tmp = tempfile.mkstemp(prefix=".fused.", suffix=".so.tmp", dir=out_dir)
    os.close(fd)
    t0 = time.perf_counter()
    try:
        rc, err = run_compiler([cxx, *flags, f"-DACSHIP_ABI_VERSION={ABI_VERSION}", "-o", tmp, str(SOURCE)])
        seconds = time.perf_counter() - t0
        if rc != 0:
            msg = (err.strip().splitlines() or [f"exit status {rc}"])[-1]
            return None, msg, seconds
        write_record(Path(tmp), out_dir / RECORD_NAME)   # the record first: a library in place always has one
        os.replace(tmp, final)
        return final, "", seconds
    except subprocess.SubprocessError as exc:
        return None, str(exc), time.perf_counter() - t0
    except OSError as exc:
        if not out_dir.is_dir() or not os.access(out_dir, os.W_OK):
            raise
        return None, str(exc), time.perf_counter() - t0
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    check_abi(lib, str(path))                  # AbiMismatch (an OSError) names the first entry that differs
    i64, vp = ctypes.c_int64, ctypes.c_void_p
    for suffix in ("", "_f32"):                 # the float64 and the float32 instantiation
        for name in ("fused_run", "fused_env_step"):
            run = getattr(lib, name + suffix)
            run.argtypes = [vp, vp, vp]
            run.restype = ctypes.c_int
        getattr(lib, "fused_block_width" + suffix).restype = ctypes.c_int
        tanh = getattr(lib, "fused_tanh" + suffix)
        tanh.argtypes = [i64, vp, vp]
        tanh.restype = None
    for name in ("fused_block_doubles", "fused_block_floats"):
        getattr(lib, name).argtypes = [i64, i64]
        getattr(lib, name).restype = i64
    lib.fused_isa.restype = ctypes.c_char_p
    lib.fused_openmp.restype = ctypes.c_int
    lib.fused_default_threads.restype = i64
    for name in ("fused_fma_loop", "fused_muladd_loop"):
        getattr(lib, name).argtypes = [i64]
        getattr(lib, name).restype = ctypes.c_double
    return lib


def fallback_root() -> Path:
    """The per-user cache used where $ACSHIP_CACHE cannot be written: ``<tmp>/acship-<uid>``, created
    private; OSError when it exists but is not this user's private folder."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    root = Path(tempfile.gettempdir()) / f"acship-{uid}"
    root.mkdir(mode=0o700, exist_ok=True)
    st = root.lstat()
    if not stat.S_ISDIR(st.st_mode) or (hasattr(os, "getuid") and st.st_uid != uid) or st.st_mode & 0o022:
        raise PermissionError(f"{root} is not a private folder of this user")
    return root


def _obtain(folder: Path, cxx: str, flags: tuple[str, ...]) -> tuple[Path | None, bool, float, str]:
    """(library path or None, compiled now, seconds, compiler message): the verified cached library in
    ``folder``, else a fresh build there (OSError when ``folder`` cannot be written)."""
    path = folder / LIB_NAME
    if path.is_file():
        why = verify(path)
        if why is None:
            return path, False, 0.0, ""
        _warn_cache(f"the cached kernel {path} {why}; rebuilding it")
    if folder.parent.is_dir():
        sweep_stale(folder.parent)      # the cache's fused/ folder: killed builds' leftovers
    built, msg, seconds = compile_library(folder, cxx, flags)
    return built, True, seconds, msg


_unwritable_warned = False


def build() -> ctypes.CDLL | None:
    """The loaded kernel library, compiled on first use; None (and one warning) if it cannot be had.

    The library object carries ``acship_build_info``: its path, key, flags, compiler, vector path,
    whether its threads are OpenMP's, whether this call compiled it and how long that took.  A
    vector path (``$ACSHIP_FUSED_ISA``) this CPU cannot run raises ConfigError.
    """
    global _unwritable_warned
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
            if str(folder / LIB_NAME) in _loaded:
                return _loaded[str(folder / LIB_NAME)]
            scratch = None
            try:
                path, compiled, seconds, msg = _obtain(folder, cxx, flags)
            except OSError as exc:      # the cache cannot be written: the per-user fallback, else a scratch folder
                try:
                    other = fallback_root() / "fused" / key
                except OSError:
                    scratch = tempfile.TemporaryDirectory(prefix="acship-fused-")
                    other = Path(scratch.name)
                if not _unwritable_warned:
                    _unwritable_warned = True
                    _warn_cache(f"the kernel cache {cache_root()} cannot be written ({exc.strerror or exc}); "
                                f"the kernel is kept in {other} instead (set ACSHIP_CACHE to a writable folder)")
                try:
                    path, compiled, seconds, msg = _obtain(other, cxx, flags)
                except OSError as exc2:
                    path, compiled, seconds, msg = None, False, 0.0, f"{other}: {exc2}"
            try:
                if path is None:
                    errors.append(f"{' '.join(flags)}: {msg}")
                    continue
                try:
                    lib = _load(path)
                except AbiMismatch as exc:
                    _warn(f"the kernel library does not match its table: {exc}")
                    return None
                except (OSError, AttributeError) as exc:
                    errors.append(f"loading {path}: {exc}")
                    continue
            finally:
                if scratch is not None:   # loaded libraries stay mapped; nothing is left in the temp dir
                    scratch.cleanup()
            openmp = bool(lib.fused_openmp())
            lib.acship_build_info = {"path": str(path), "key": key, "flags": list(flags), "compiler": cxx,
                                     "compiler_version": version, "compiled_now": compiled,
                                     "compile_seconds": seconds, "isa": lib.fused_isa().decode(),
                                     "openmp": openmp, "default_threads": int(lib.fused_default_threads())}
            if not openmp:                          # once: the library is loaded once per process
                _say_no_openmp(cxx, version)
            _loaded[str(folder / LIB_NAME)] = lib   # also when it was kept in a fallback folder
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
