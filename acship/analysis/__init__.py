"""Statistics and comparison of saved runs: paired differences, Welch intervals and the metric tables
(:mod:`tables`), ``acship compare`` (:mod:`compare`).
"""
