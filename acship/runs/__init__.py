"""Running: from a config to parts, the runner, what it records and reports, and where it writes.

- :mod:`build`: one builder from a config to the parts of a run (plant, disturbance, path,
  controller, observer); devices, dtypes and torch threads;
- :mod:`runner`: the closed loop of D6 / D27 over B ships (knows none of the parts' insides);
- :mod:`recorder`: per-step arrays on the device; :mod:`metrics`: D31 metrics and statistics;
- :mod:`episodes`: train / evaluate over episodes, checkpoints;
- :mod:`atomic`: crash-safe files; :mod:`folders`: run folders; :mod:`tblog`: TensorBoard.
"""
