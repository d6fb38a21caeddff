"""The speed benchmark: the per-ship NumPy port, the timing harness, the targets.

- :mod:`numpy_port`: one ship at a time in NumPy, the paper's algorithm as a MATLAB port would run it;
- :mod:`harness`: configurations, each timed in a fresh process (``python -m acship.bench SPEC``);
- :mod:`report`: table rows and the targets.
"""
