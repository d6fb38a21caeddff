"""Sweeps: grids of batched runs (:mod:`sweep`: local, processes, Ray), their spec (:mod:`sweep_spec`,
:mod:`sweep_plotspec`), results (:mod:`sweep_results`), plots (:mod:`sweep_plots`) and workers.
"""
