"""The engine: the closed loop written once (:mod:`acship.engine.step`) and its backends, the eager
torch loop and the fused kernel, chosen by the top-level key ``engine`` (:mod:`acship.engine.backend`).
docs/ENGINE.md describes both.
"""
