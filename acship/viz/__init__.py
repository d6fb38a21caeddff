"""Figures of saved runs: the drawing conventions and panels (:mod:`figures`, :mod:`figures_signals`) and
``acship plot`` (:mod:`runplots`).
"""
