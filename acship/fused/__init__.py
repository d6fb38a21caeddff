"""The fused compiled control step: a whole episode of B ships in one C++ call.

- :mod:`acship.fused.build`: ``build()`` compiles ``csrc/fused.cpp`` with g++ at first use into a
  cache folder and loads it with ctypes; None and one warning where it cannot (callers then run
  the eager fast path).
- :mod:`acship.fused.abi`: the kernel's argument lists and ABI version, described once and checked
  against the library at load (docs/KERNEL_ABI.md).
- :mod:`acship.engine.fused_backend`: :func:`fused_supported`, :func:`run_fused` (a
  :class:`acship.engine.result.RunResult` equal to the eager runner's to 1e-10 in float64; in
  float32, the kernel's float instantiation, to the tolerances of tests/test_fused_f32.py).
  Whether a run goes there is :func:`acship.engine.backend.choose_backend`'s (the ``engine`` key).
- :mod:`acship.bench.fused`: fused against the eager fast path and the NumPy port, in one process.
"""

from .build import FusedUnavailableWarning

__all__ = ["FusedUnavailableWarning"]
