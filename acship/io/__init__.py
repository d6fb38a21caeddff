"""Run storage: crash-safe files (:mod:`atomic`), the lean array format of trajectory.npz (:mod:`lean`) and
reading a run folder back (:mod:`saved`: ``load_run``).  Imports nothing of the engine.
"""
