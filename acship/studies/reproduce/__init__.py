"""The paper's reproduction: both case studies, TDC against AC-TDC on paired ships (:mod:`study`), its
tables and verdicts (:mod:`report`), figures (:mod:`plots`) and docs/RESULTS.md (:mod:`results_md`).
"""

from .study import reproduce  # noqa: F401

__all__ = ["reproduce"]
