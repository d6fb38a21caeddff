"""Studies built on runs: the paper's reproduction, ablation sweeps, the robustness study.

- :mod:`reproduce`: both case studies, TDC against AC-TDC on paired ships, figures, report;
- :mod:`report`, :mod:`plots`: the reproduction's tables, verdicts and figures;
- :mod:`sweep`, :mod:`sweep_plots`: grids of batched runs (local, processes, Ray) and their plots;
- :mod:`robustness`: noisy sensors and the EKF against the truth (D30).
"""
