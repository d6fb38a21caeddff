"""The kernel's compile flags: its vector path, its threads, this CPU (docs/KERNEL.md).

- The vector path (csrc/fused.cpp ``ACSHIP_ISA``): ``$ACSHIP_FUSED_ISA`` is ``native`` (the
  default: the best path this CPU runs, then the portable one should that fail to build),
  ``avx512``, ``avx2`` or ``portable``.  A path this CPU cannot run is a ConfigError naming the
  setting, the CPU and its instruction sets; a word outside these names them.
- Threads: ``-fopenmp`` where a probe program builds and runs with it (the answer kept in the
  cache, one file per compiler), else ``-pthread`` and the kernel's std::thread pool;
  ``$ACSHIP_FUSED_OPENMP=0`` asks for the pool.
- What this CPU runs: /proc/cpuinfo's flags (sysctl on macOS; the compiler's ``-march=native``
  macros where neither lists them); ``$ACSHIP_FUSED_CPU_FLAGS`` stands for them (a test hook).
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..errors import ConfigError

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
#: 0: build without OpenMP (the std::thread pool) whatever the compiler has
OPENMP_ENV = "ACSHIP_FUSED_OPENMP"
#: a test hook: these instruction-set flags (space separated) stand for the CPU's
CPU_FLAGS_ENV = "ACSHIP_FUSED_CPU_FLAGS"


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
            f"use {', '.join(('native',) + paths[:-1])} or {paths[-1]}")
    return (want,)


def cpu_signature() -> str:
    """Model name and instruction-set flags (what -march=native compiles for)."""
    model, flags = _cpuinfo()
    hook = os.environ.get(CPU_FLAGS_ENV)
    flags = hook.split() if hook is not None else flags
    return f"{platform.machine()}|{model}|{' '.join(sorted(flags or []))}"


#: seconds a cached "no OpenMP" answer holds
OPENMP_NO_TTL_S = 600
OPENMP_PROBE = "#include <omp.h>\nint main() { return omp_get_max_threads() > 0 ? 0 : 1; }\n"


def openmp_support(cxx: str, version: str, cache_dir: Path) -> tuple[bool, str]:
    """(True, "") where ``cxx -fopenmp`` builds a program that runs, else (False, why).  The answer
    is kept in the cache (one file per compiler and version) so that processes do not pay the probe
    again: a yes for good, a no for :data:`OPENMP_NO_TTL_S` (OpenMP may be installed meanwhile)."""
    key = hashlib.sha256(repr((cxx, version, OPENMP_PROBE)).encode()).hexdigest()[:16]
    memo = cache_dir / f"openmp-{key}.txt"
    try:
        text = memo.read_text()
        fresh = text[:1] == "1" or time.time() - memo.stat().st_mtime < OPENMP_NO_TTL_S
        if text[:1] in ("0", "1") and fresh:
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
            lines = p.stderr.strip().splitlines()
            why = "" if ok else next((ln.strip() for ln in lines if "error" in ln), None) or \
                (lines or [f"exit status {p.returncode}"])[-1].strip()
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


def openmp_choice(cxx: str, version: str, cache_dir: Path) -> tuple[bool, str]:
    """(use OpenMP, why not): ``$ACSHIP_FUSED_OPENMP=0`` builds the std::thread pool whatever the
    compiler has; unset, ``auto`` or ``1``: OpenMP where :func:`openmp_support` finds it."""
    want = os.environ.get(OPENMP_ENV, "").strip().lower()
    if want not in ("", "auto", "1", "0"):
        raise ConfigError(f"{OPENMP_ENV}: {want!r} is not allowed; use 0 (std::thread) or auto (OpenMP where the "
                          "compiler has it)")
    if want == "0":
        return False, f"{OPENMP_ENV}=0"
    return openmp_support(cxx, version, cache_dir)


def build_flags(cxx: str, version: str, cache_dir: Path) -> list[tuple[str, tuple[str, ...]]]:
    """(path, flags) of each build to try, in turn: :func:`resolve_isa`'s paths, each with its
    target flag sets, OpenMP's flags where :func:`openmp_choice` says so."""
    omp, _ = openmp_choice(cxx, version, cache_dir)
    threads = OPENMP_FLAGS if omp else NO_OPENMP_FLAGS
    return [(isa, BASE_FLAGS + threads + target + (f"-DACSHIP_ISA={ISA_CODES[isa]}",))
            for isa in resolve_isa(cxx) for target in ISA_TARGETS[isa]]


def compiler_tag(cxx: str, version: str) -> str:
    """'g++ 12.2.0', 'clang 14.0.6': the compiler's name and version from its ``--version`` line."""
    name = "clang" if "clang" in version.lower() else Path(cxx).name
    m = re.search(r"version (\d+(?:\.\d+)+)", version) or re.search(r"(\d+\.\d+(?:\.\d+)?)\s*$", version) \
        or re.search(r"(\d+\.\d+(?:\.\d+)?)", version)
    return f"{name} {m.group(1)}" if m else name
