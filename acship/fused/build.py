"""Compile the fused kernel (csrc/fused.cpp) at first use and load it with ctypes (issue 13).

The shared library is cached under ``$ACSHIP_CACHE/fused/<key>/`` (default
``~/.cache/acship/fused/<key>/``), where the key hashes the source, the
compiler flags, the compiler's version and, because the build uses
``-march=native``, the CPU's model and instruction-set flags: a cache shared
between machines never hands one CPU another's instructions.  A build
compiles to a temporary name in that folder and renames it into place, so two
processes building at once both end up loading a whole file.

The flags (docs/KERNEL.md): the vector path ``ACSHIP_FUSED_ISA`` (``native``, the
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
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

from ..errors import ConfigError
from ..logs import get_logger

SOURCE = Path(__file__).resolve().parent / "csrc" / "fused.cpp"
#: flags of every build.  -ffp-contract=off: no multiply-add is fused in one place and not
#: another, so every lane (ship) runs exactly the same arithmetic; -fno-math-errno lets sqrt
#: be an instruction (results unchanged).
BASE_FLAGS = ("-O3", "-std=c++17", "-ffp-contract=off", "-fno-math-errno", "-shared", "-fPIC")
#: the threads of a build whose compiler has OpenMP, and of one without (the kernel's std::thread pool)
OPENMP_FLAGS = ("-fopenmp",)
NO_OPENMP_FLAGS = ("-pthread",)
#: tuning for this machine, tried first
NATIVE_FLAGS = ("-march=native",)
#: the vector paths (csrc/fused.cpp ACSHIP_ISA), best first, and what ACSHIP_FUSED_ISA may name
ISA_ENV = "ACSHIP_FUSED_ISA"
ISA_CODES = {"avx512": 3, "avx2": 2, "portable": 1}
ISA_CHOICES = ("native", *ISA_CODES)
#: per path, the target flags tried in turn (the first set the compiler accepts builds): this
#: machine's tuning, else the path's minimum instruction sets
ISA_TARGETS = {
    "avx512": (NATIVE_FLAGS, ("-mavx512f", "-mfma")),
    "avx2": (NATIVE_FLAGS + ("-mno-avx512f",), ("-mavx2", "-mfma")),
    "portable": (NATIVE_FLAGS, ("-mcpu=native",), ()),
}
#: the CPU flags each path needs (/proc/cpuinfo names)
ISA_NEEDS = {"avx512": ("avx512f",), "avx2": ("avx2", "fma"), "portable": ()}
#: a test hook: these instruction-set flags (space separated) stand for the CPU's
CPU_FLAGS_ENV = "ACSHIP_FUSED_CPU_FLAGS"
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


@functools.lru_cache(maxsize=None)
def _cpuinfo() -> tuple[str, list[str] | None]:
    """(model name, instruction-set flags or None where /proc/cpuinfo does not say)."""
    model, flags = "", None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not model and line.startswith(("model name", "Model", "Hardware")):
                    model = line.split(":", 1)[1].strip()
                elif flags is None and line.startswith(("flags", "Features")):
                    flags = line.split(":", 1)[1].split()
                if model and flags is not None:
                    break
    except OSError:
        pass
    if flags is None and sys.platform == "darwin":   # macOS: sysctl (Intel Macs list features there)
        out = _run_quiet(["sysctl", "-n", "machdep.cpu.brand_string"])
        model = model or out.strip()
        feats = _run_quiet(["sysctl", "-n", "machdep.cpu.features", "machdep.cpu.leaf7_features"])
        flags = feats.lower().replace(".", "_").split() or None
    return model or platform.processor() or platform.machine(), flags


def _run_quiet(cmd: list[str]) -> str:
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo, sysctl on macOS, else the platform's word)."""
    return _cpuinfo()[0]


def cpu_flags() -> list[str] | None:
    """The CPU's instruction-set flags, sorted (``$ACSHIP_FUSED_CPU_FLAGS`` in their place), or None
    where the system does not list them."""
    hook = os.environ.get(CPU_FLAGS_ENV)
    flags = hook.split() if hook is not None else _cpuinfo()[1]
    return None if flags is None else sorted(set(flags))


@functools.lru_cache(maxsize=None)
def _native_macros(cxx: str) -> frozenset[str]:
    """The instruction-set macros ``-march=native`` defines (where the system lists no CPU flags)."""
    out = _run_quiet([cxx, "-march=native", "-dM", "-E", "-x", "c++", os.devnull])
    names = {"__AVX512F__": "avx512f", "__AVX2__": "avx2", "__FMA__": "fma"}
    return frozenset(f for m, f in names.items() if f"#define {m} " in out)


def cpu_paths(cxx: str | None = None) -> tuple[str, ...]:
    """The vector paths this CPU runs, best first (``portable`` always)."""
    flags = cpu_flags()
    if flags is None:
        x86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")
        flags = sorted(_native_macros(cxx)) if x86 and cxx else []
    have = set(flags)
    return tuple(p for p in ISA_CODES if set(ISA_NEEDS[p]) <= have)


def _simd_flags(flags: list[str] | None) -> str:
    if flags is None:
        return "not listed by this system"
    simd = [f for f in flags if f.startswith(("sse", "ssse", "avx", "fma", "asimd", "neon", "sve", "amx"))]
    return " ".join(simd) or "none of SSE, AVX, FMA, NEON, SVE"


def requested_isa() -> str:
    """``$ACSHIP_FUSED_ISA`` (default ``native``); another word is a ConfigError naming the choices."""
    want = os.environ.get(ISA_ENV, "").strip().lower() or "native"
    if want not in ISA_CHOICES:
        raise ConfigError(f"{ISA_ENV}: {want!r} is not a vector path; use one of {', '.join(ISA_CHOICES)}")
    return want


def resolve_isa(cxx: str | None = None) -> tuple[str, ...]:
    """The vector paths to try building, in turn: the requested one alone, or for ``native`` the
    best this CPU runs and then the portable path.  A requested path the CPU cannot run is a
    ConfigError naming the setting, the CPU and its instruction sets."""
    want = requested_isa()
    paths = cpu_paths(cxx)
    if want == "native":
        return tuple(dict.fromkeys((paths[0], "portable")))
    if want not in paths:
        raise ConfigError(
            f"{ISA_ENV}={want}: this CPU ({cpu_model()}, {platform.machine()}) cannot run the {want} path, which "
            f"needs {' and '.join(ISA_NEEDS[want])}; its instruction sets: {_simd_flags(cpu_flags())}; "
            f"use {' or '.join(('native',) + paths)}")
    return (want,)


def cpu_signature() -> str:
    """Model name and instruction-set flags (what -march=native compiles for)."""
    model, flags = _cpuinfo()
    hook = os.environ.get(CPU_FLAGS_ENV)
    flags = hook.split() if hook is not None else flags
    return f"{platform.machine()}|{model}|{' '.join(sorted(flags or []))}"


OPENMP_PROBE = "#include <omp.h>\nint main() { return omp_get_max_threads() > 0 ? 0 : 1; }\n"


def openmp_support(cxx: str, version: str) -> tuple[bool, str]:
    """(True, "") where ``cxx -fopenmp`` builds a program that runs, else (False, why).  The answer
    is kept in the cache (one file per compiler and version), so a process pays the probe once."""
    key = hashlib.sha256(repr((cxx, version, OPENMP_PROBE)).encode()).hexdigest()[:16]
    memo = cache_root() / "fused" / f"openmp-{key}.txt"
    try:
        text = memo.read_text()
        if text[:1] in ("0", "1"):
            return text[:1] == "1", text[2:].strip()
    except OSError:
        pass
    with tempfile.TemporaryDirectory(prefix="acship-omp-") as d:
        src, exe = Path(d) / "probe.cpp", Path(d) / "probe"
        src.write_text(OPENMP_PROBE)
        try:
            p = subprocess.run([cxx, *OPENMP_FLAGS, "-o", str(exe), str(src)], capture_output=True, text=True,
                               timeout=120)
            if p.returncode == 0:
                p = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)
            ok = p.returncode == 0
            why = "" if ok else ((p.stderr.strip().splitlines() or [f"exit status {p.returncode}"])[-1])
        except (OSError, subprocess.SubprocessError) as exc:
            ok, why = False, str(exc)
    try:
        memo.parent.mkdir(parents=True, exist_ok=True)
        tmp = memo.with_name(f".{memo.name}.{os.getpid()}.tmp")
        tmp.write_text(f"{int(ok)} {why}\n")
        os.replace(tmp, memo)
    except OSError:
        pass
    return ok, why


def build_flags(cxx: str, version: str) -> list[tuple[str, tuple[str, ...]]]:
    """(path, flags) of each build to try, in turn: :func:`resolve_isa`'s paths, each with its
    target flag sets, OpenMP's flags where the compiler has it."""
    omp, _ = openmp_support(cxx, version)
    threads = OPENMP_FLAGS if omp else NO_OPENMP_FLAGS
    return [(isa, BASE_FLAGS + threads + target + (f"-DACSHIP_ISA={ISA_CODES[isa]}",))
            for isa in resolve_isa(cxx) for target in ISA_TARGETS[isa]]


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
    candidates = build_flags(cxx, version)          # ConfigError: a path this CPU cannot run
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
            if not openmp and not _said_no_openmp:
                _say_no_openmp(cxx, version)
            _loaded[str(folder / LIB_NAME)] = lib   # also when it was built in a temporary folder
            return lib
        _warn("the C++ build failed (" + "; ".join(errors) + ")")
        return None


_said_no_openmp = False


def _say_no_openmp(cxx: str, version: str) -> None:
    """The one line a process logs when its kernel has no OpenMP (docs/KERNEL.md)."""
    global _said_no_openmp
    _said_no_openmp = True
    why = openmp_support(cxx, version)[1]
    LOG.warning(f"acship.fused: {Path(cxx).name} has no OpenMP (-fopenmp: {why or 'not used'}); the kernel runs "
                "its ship blocks on std::thread")


def build_summary(lib) -> str:
    """'avx2, g++ (Debian 12.2.0-14) 12.2.0, OpenMP': the vector path, compiler and threading of ``lib``."""
    info = getattr(lib, "acship_build_info", None) or {}
    threads = "OpenMP" if info.get("openmp") else "std::thread"
    return f"{info.get('isa', '?')}, {info.get('compiler_version', '?')}, {threads}"
