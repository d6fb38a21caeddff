"""The fused kernel's vector paths, its threads without OpenMP and the benchmark's naming (docs/KERNEL.md).

- Paths: the portable path (forced by ``ACSHIP_FUSED_ISA=portable``, so two paths are checked on
  any machine) and every path this CPU runs (AVX-512 and AVX2 on an AVX-512 CPU: it runs both)
  agree with the native build over full 30 s episodes of both case studies to 1e-12 in float64,
  their inner-step counts (D26) exactly; each path's tanh is within 4 ulp of the C library's
  (float: of float64 tanh, in float ulp); within a path a ship's numbers do not depend on B or
  the thread count, bit for bit.
- Threads: ``ACSHIP_FUSED_OPENMP=0`` (the std::thread pool) and clang without libomp build a
  kernel that says so in one log line and gives the OpenMP build's numbers bit for bit, on one
  thread or two.
- Bad input: a forced path this CPU cannot run, or a word that is no path, is one line naming
  ``ACSHIP_FUSED_ISA`` (and the CPU's instruction sets), exit status 2, nothing written.
- The benchmark rows name the kernel (path, compiler and version, threads) and the CPU.

Each test that builds a variant of the kernel (another path, no OpenMP, clang) is in the slow tier:
a build is about 15 s of compiling.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from acship.config import load_config
from acship.engine.fused_backend import run_fused
from acship.fused import build as fb
from acship.fused.flags import cpu_paths

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "research" / "configs"
PATH_TOL = 1e-12
STEP_ARRAYS = ("n_critic_steps", "n_actor_steps")


def _lib(monkeypatch, isa: str | None = None, openmp: str | None = None, cxx: str | None = None):
    """The kernel built for one vector path / thread choice / compiler (the others as the environment has them)."""
    for env, value in (("ACSHIP_FUSED_ISA", isa), ("ACSHIP_FUSED_OPENMP", openmp), ("CXX", cxx)):
        if value is None:
            monkeypatch.delenv(env, raising=False)
        else:
            monkeypatch.setenv(env, value)
    lib = fb.build()
    if lib is None:
        pytest.skip("the fused kernel cannot be built here (see the warning)")
    return lib


def _cfg(case: int, kind: str = "actdc", *sets: str, batch: int = 5, duration: float = 30.0):
    return load_config(CONFIGS / f"case{case}_{kind}.toml", [f"sim.duration={duration}", *sets], batch=batch)


def _other_paths() -> list[str]:
    """The paths to hold against the native build: portable always, and each other path this CPU runs."""
    return list(dict.fromkeys(("portable", *cpu_paths()[1:])))


def _assert_close(got, want, atol: float):
    assert list(got.arrays) == list(want.arrays)
    for name, w in want.arrays.items():
        g = got.arrays[name]
        if w.dtype.kind != "f" or name in STEP_ARRAYS:
            np.testing.assert_array_equal(g, w, err_msg=name)
        else:
            np.testing.assert_array_equal(np.isnan(g), np.isnan(w), err_msg=f"{name}: NaN mask")
            np.testing.assert_allclose(g, w, rtol=0, atol=atol, err_msg=name)
    for key, w in want.per_ship.items():
        np.testing.assert_allclose(got.per_ship[key], w, rtol=atol, atol=atol, err_msg=key)
    for fname in ("weights_final.npz",) if want.extra.get("weights_files") else ():
        for k, w in want.extra["weights_files"][fname].items():
            np.testing.assert_allclose(got.extra["weights_files"][fname][k], w, rtol=0, atol=atol, err_msg=k)


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_paths_agree_over_full_episodes(monkeypatch, case):
    """30 s AC-TDC (Table 2) and TDC, float64: each other path against the native build, to 1e-12."""
    native = _lib(monkeypatch)
    assert native.acship_build_info["isa"] == cpu_paths()[0]
    ac, tdc = _cfg(case, "actdc", batch=5), _cfg(case, "tdc", batch=5)
    want_ac, want_tdc = run_fused(ac, lib=native), run_fused(tdc, lib=native)
    assert want_ac.arrays["n_actor_steps"].max() == 70 and want_ac.arrays["n_critic_steps"][1:].mean() > 10
    for isa in _other_paths():
        lib = _lib(monkeypatch, isa)
        assert lib.acship_build_info["isa"] == isa and lib is not native
        assert lib.fused_block_width() == (8 if isa == "avx512" else 4)
        _assert_close(run_fused(ac, lib=lib), want_ac, PATH_TOL)
        _assert_close(run_fused(tdc, lib=lib), want_tdc, PATH_TOL)


@pytest.mark.slow                   # builds a kernel variant (about 15 s of compiling each)
@pytest.mark.parametrize("isa", ["portable", "avx2"])
def test_batch_and_thread_invariance_on_each_path(monkeypatch, isa):
    """On the 4-lane paths, ship i of B in {1, 5, 16} is ship i of B = 16 on two threads, bit for bit."""
    if isa not in cpu_paths():
        pytest.skip(f"this CPU does not run the {isa} path")
    lib = _lib(monkeypatch, isa)
    for dtype in ("float64", "float32"):
        runs = {B: run_fused(_cfg(1, "actdc", f'dtype="{dtype}"', batch=B, duration=4.0), lib=lib, threads=1)
                for B in (1, 5)}
        base = run_fused(_cfg(1, "actdc", f'dtype="{dtype}"', batch=16, duration=4.0), lib=lib, threads=2)
        for B, r in runs.items():
            for name in ("eta", "nu", "U", "J", "u_ac", "n_critic_steps", "n_actor_steps"):
                assert np.array_equal(r.arrays[name], base.arrays[name][:, :B], equal_nan=True), (dtype, B, name)


@pytest.mark.slow                   # builds a kernel variant (about 15 s of compiling each)
@pytest.mark.parametrize("isa", ["avx512", "avx2", "portable"])
def test_tanh_within_4_ulp_on_each_path(monkeypatch, isa):
    if isa not in cpu_paths():
        pytest.skip(f"this CPU does not run the {isa} path")
    lib = _lib(monkeypatch, isa)
    x = np.concatenate([np.linspace(-30, 30, 200001), np.geomspace(1e-300, 1.0, 1001), [0.0, 0.625, -0.625]])
    y = np.empty_like(x)
    lib.fused_tanh(x.size, x.ctypes.data, y.ctypes.data)
    ref = np.tanh(x)
    assert (np.abs(y - ref) <= 4 * np.spacing(np.abs(ref))).all()
    xf = x.astype(np.float32)
    yf = np.empty_like(xf)
    lib.fused_tanh_f32(xf.size, xf.ctypes.data, yf.ctypes.data)
    ref32 = np.tanh(xf.astype(np.float64))
    assert (np.abs(yf - ref32) <= 4 * np.spacing(np.abs(ref32).astype(np.float32))).all()
    z = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300])
    w = np.empty_like(z)
    lib.fused_tanh(z.size, z.ctypes.data, w.ctypes.data)
    assert np.isnan(w[0]) and list(w[1:]) == [1.0, -1.0, 1.0, -1.0]


def _same_numbers(lib, ref):
    """``lib`` gives ``ref``'s numbers bit for bit, on one thread, two, and the default (0)."""
    cfg = _cfg(1, "actdc", batch=20, duration=3.0)     # 3 blocks of the widest path
    want = run_fused(cfg, lib=ref, threads=1)
    for threads in (1, 2, 0):
        got = run_fused(cfg, lib=lib, threads=threads)
        for name in want.arrays:
            assert np.array_equal(got.arrays[name], want.arrays[name], equal_nan=True), (threads, name)


@pytest.mark.slow                   # builds a kernel variant (about 15 s of compiling each)
def test_std_thread_build_equals_openmp_build(monkeypatch, caplog):
    """ACSHIP_FUSED_OPENMP=0 with the default compiler: the std::thread pool, said in one line."""
    ref = _lib(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="acship.fused"):
        lib = _lib(monkeypatch, openmp="0")
        assert fb.build() is lib                       # loaded once: no second line
    lines = [r.getMessage() for r in caplog.records if "without OpenMP" in r.getMessage()]
    assert len(lines) == 1 and "std::thread" in lines[0] and "ACSHIP_FUSED_OPENMP=0" in lines[0], lines
    assert lib.fused_openmp() == 0 and "-fopenmp" not in lib.acship_build_info["flags"]
    monkeypatch.setenv("OMP_NUM_THREADS", "3")         # the pool's default follows OpenMP's variable
    assert lib.fused_default_threads() == 3
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert lib.fused_default_threads() >= 1             # else the hardware's thread count
    _same_numbers(lib, ref)


@pytest.mark.slow                   # builds a kernel variant (about 15 s of compiling each)
@pytest.mark.skipif(shutil.which("clang++") is None, reason="clang++ is not installed (apt-get install clang)")
def test_clang_build_equals_gcc_build(monkeypatch):
    """clang++ (OpenMP with libomp, else the std::thread pool; and the pool asked for): the g++ numbers."""
    ref = _lib(monkeypatch)
    for openmp in (None, "0"):
        lib = _lib(monkeypatch, openmp=openmp, cxx="clang++")
        assert "clang" in fb.build_summary(lib) and lib is not ref
        assert bool(lib.fused_openmp()) == ("-fopenmp" in lib.acship_build_info["flags"])
        _same_numbers(lib, ref)
    assert lib.fused_openmp() == 0


def _cli(tmp_path, env: dict) -> subprocess.CompletedProcess:
    e = {**os.environ, "PYTHONPATH": str(ROOT), **env}
    return subprocess.run([sys.executable, "-m", "acship", "simulate", str(CONFIGS / "case1_actdc.toml"),
                           "--out", str(tmp_path / "run"), "--batch", "2", "--set", "sim.duration=0.1", "-q"],
                          capture_output=True, text=True, env=e, timeout=300, cwd=ROOT)


@pytest.mark.parametrize("isa,flags,needs", [("avx512", "fpu sse sse2 avx avx2 fma", "avx512f"),
                                             ("avx2", "fpu sse sse2 sse4_1 avx", "avx2 and fma")])
def test_forced_path_the_cpu_cannot_run_exits_2(tmp_path, isa, flags, needs):
    """ACSHIP_FUSED_CPU_FLAGS stands for an AVX2-only (or AVX-only) CPU."""
    p = _cli(tmp_path, {"ACSHIP_FUSED_ISA": isa, "ACSHIP_FUSED_CPU_FLAGS": flags})
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"ACSHIP_FUSED_ISA={isa}" in lines[0] and needs in lines[0]
    assert ("avx avx2 fma sse sse2" if isa == "avx512" else "avx sse sse2 sse4_1") in lines[0]
    assert not (tmp_path / "run").exists()


def test_a_word_that_is_no_path_exits_2(tmp_path):
    p = _cli(tmp_path, {"ACSHIP_FUSED_ISA": "sse9"})
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "ACSHIP_FUSED_ISA: 'sse9'" in p.stderr and "native, avx512, avx2, portable" in p.stderr
    assert not (tmp_path / "run").exists()


def test_bench_rows_name_the_kernel_threads_and_cpu(monkeypatch):
    """acship bench's fused row and bench.fused's row carry the path, compiler, threads and CPU model;
    the physical estimate has the kernel's tanh beside torch.tanh's."""
    from acship.bench import fused as bf
    from acship.bench import report
    from acship.bench.harness import run_one
    from acship.bench.specs import machine_info

    lib = _lib(monkeypatch)
    info = lib.acship_build_info
    tag = f"{info['isa']} {fb.compiler_tag(info['compiler'], info['compiler_version'])}"
    row = run_one({"controller": "actdc", "implementation": "fused", "device": "cpu", "dtype": "float64",
                   "batch": 2, "duration": 0.1, "threads": 1})
    row["cpu"] = machine_info()["cpu"]
    line = report._fmt(row, None)
    assert tag in line and row["cpu"] in line and row["kernel"] in line
    assert ("OpenMP" if info["openmp"] else "std::thread") in line
    frow = {"controller": "actdc", "batch": 8, "threads": 2, "dtype": "float64", "fused_s": 1.0, "fused_slowest_s": 1.0,
            "eager_fast_s": 2.0, "eager_complete": True, "numpy_port_s": 3.0, "numpy_complete": True,
            "fused_vs_eager": 2.0, "fused_vs_numpy": 3.0, "kernel": fb.build_summary(lib), "cpu": row["cpu"]}
    assert tag in bf._fmt(frow) and row["cpu"] in bf._fmt(frow)
    phys = bf.physical_estimate(lib)
    assert phys["kernel_tanh_ns_per_element"] > 0 and phys["torch_tanh_ns_per_element"] > 0
