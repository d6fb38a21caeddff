"""The package's logger (leaf layer).  Library code never prints: it logs to ``acship``.

By default the ``acship`` logger writes its records' messages to the current
``sys.stderr`` (looked up at each record, so a redirected or captured stderr gets
them); a user silences or redirects it with the standard :mod:`logging` calls,
e.g. ``logging.getLogger("acship").setLevel(logging.ERROR)``.
"""

from __future__ import annotations

import logging
import sys


class _StderrHandler(logging.StreamHandler):
    """A StreamHandler on whatever ``sys.stderr`` is when a record is emitted."""

    def __init__(self):
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):  # StreamHandler.__init__ assigns it; the property ignores that
        pass


def get_logger(name: str = "acship") -> logging.Logger:
    root = logging.getLogger("acship")
    if not getattr(root, "_acship_configured", False):
        h = _StderrHandler()
        h.setFormatter(logging.Formatter("%(message)s"))
        root.addHandler(h)
        root.setLevel(logging.INFO)
        root.propagate = False
        root._acship_configured = True
    return logging.getLogger(name)
