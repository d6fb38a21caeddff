"""Sweep worker processes that die with their driver.

A ``sweep --jobs N`` driver starts N spawned processes.  Killed with SIGKILL it
cannot stop them, and a busy worker would run on (6 minutes were seen), so each
worker watches its parent: on Linux the kernel sends it SIGKILL when the parent
dies (``PR_SET_PDEATHSIG``), and everywhere a daemon thread polls the parent's
pid and exits the worker when it changes.  Workers ignore SIGINT: Ctrl-C to the
terminal's process group is the driver's to handle (it stops the workers), so
no worker prints a KeyboardInterrupt traceback.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time

#: seconds between the watchdog's looks at the parent
POLL_S = 0.2


def _parent_death_signal() -> None:
    """Linux: SIGKILL this process when its parent dies (a no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # pragma: no cover - no libc prctl: the watchdog remains
        pass


def _watch(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)  # the driver is gone: nobody will read this worker's result
        time.sleep(POLL_S)


def worker_init(parent_pid: int) -> None:
    """ProcessPoolExecutor initializer: ignore SIGINT, die with the driver."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _parent_death_signal()
    if os.getppid() != parent_pid:  # the driver died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch, args=(parent_pid,), name="acship-parent-watch", daemon=True).start()


@contextlib.contextmanager
def ignoring_sigint():
    """SIGINT ignored inside the block (a child started here inherits SIG_IGN, so a Ctrl-C while
    it imports cannot give a traceback); restored after.  Outside the main thread: a no-op."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def stop_workers(ex, timeout: float = 1.0) -> None:
    """Kill a ProcessPoolExecutor's workers now (an interrupted sweep exits at once, not after the
    running cells), then let the executor wind down without waiting for them."""
    procs = list(getattr(ex, "_processes", {}).values())  # CPython's executor keeps them here
    for p in procs:
        with contextlib.suppress(Exception):
            p.kill()
    ex.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + timeout
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
