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
    """The logger ``name`` (a child of ``acship``, which writes messages to stderr by default)."""
    root = logging.getLogger("acship")
    if not getattr(root, "_acship_configured", False):
        h = _StderrHandler()
        h.setFormatter(logging.Formatter("%(message)s"))
        root.addHandler(h)
        root.setLevel(logging.INFO)
        root.propagate = False
        root._acship_configured = True
    return logging.getLogger(name)


def _line_out(text: str, file=None) -> None:
    """One line on stderr, flushed (progress output, as tqdm writes its bar)."""
    f = file or sys.stderr
    f.write(text + "\n")
    f.flush()


class Ticker:
    """A plain progress line on stderr at most every ``every`` seconds (``tick(i, n)``: ``prefix:
    what: i/n cells``), for the silent stretches of a long loop (building a large sweep's plan)."""

    def __init__(self, what: str, every: float | None = None, on: bool = True, prefix: str = "acship sweep"):
        import time

        self.what, self.on, self.prefix, self._time = what, on, prefix, time.monotonic
        self.every = PlainProgress.EVERY if every is None else every
        self.last = self._time()

    def tick(self, i: int, n: int) -> None:
        """Report progress ``i`` of ``n`` when ``every`` seconds have passed."""
        if self.on and self._time() - self.last >= self.every:
            _line_out(f"{self.prefix}: {self.what}: {i}/{n} cells")
            self.last = self._time()


class PlainProgress:
    """A progress report for a stderr that is not a terminal (a log file, a pipe, CI): one plain
    line every ``every`` seconds (``desc: n/total unit (p %), t s``) instead of a redrawn bar.
    Offers the part of tqdm's interface acship uses (update, set_postfix_str, write, close)."""

    #: seconds between two lines
    EVERY = 5.0

    def __init__(self, total=None, desc: str = "", unit: str = "it", every: float | None = None, **_ignored):
        import time

        self.total, self.desc, self.unit = total, desc, unit
        self.every = self.EVERY if every is None else every
        self.n, self.disable, self.postfix = 0, False, ""
        self._clock = time.monotonic
        self.t0 = self.last = self._clock()
        self.printed = False

    def _line(self) -> str:
        done = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        pct = f" ({100.0 * self.n / self.total:.0f} %)" if self.total else ""
        post = f", {self.postfix}" if self.postfix else ""
        unit = self.unit if self.unit.endswith("s") else self.unit + "s"
        return f"{self.desc}: {done} {unit}{pct}, {self._clock() - self.t0:.0f} s{post}"

    def update(self, n: int = 1) -> None:
        """Advance by ``n``; print a line when ``every`` seconds have passed."""
        self.n += n
        now = self._clock()
        if now - self.last >= self.every:
            _line_out(self._line())
            self.last, self.printed = now, True

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        """Text shown after the count."""
        self.postfix = s

    def write(self, s: str, file=None) -> None:
        """Print a line ``s``."""
        _line_out(s, file)

    def refresh(self) -> None:
        """Nothing (lines are printed as they come)."""
        pass

    def close(self) -> None:
        """Print the last line if it was not printed."""
        if self.printed and (self.total is None or self.n < self.total or self.last != self._clock()):
            _line_out(self._line())
            self.printed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def progress_bar(total=None, desc: str = "", unit: str = "it", enabled: bool = True, **tqdm_kw):
    """A tqdm bar on stderr when it is a terminal; a :class:`PlainProgress` (a line every few
    seconds) when it is not; a disabled tqdm when ``enabled`` is False (``--quiet``)."""
    from tqdm import tqdm

    tqdm_kw.pop("disable", None)
    tqdm_kw.pop("file", None)
    if not enabled:
        return tqdm(total=total, desc=desc, unit=unit, disable=True, file=sys.stderr, **tqdm_kw)
    if sys.stderr.isatty():
        return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, **tqdm_kw)
    return PlainProgress(total=total, desc=desc, unit=unit)
