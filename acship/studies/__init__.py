"""The studies, one per folder: the paper's reproduction (:mod:`reproduce`) and the measurement-robustness
study (:mod:`robustness`, D30).
"""
