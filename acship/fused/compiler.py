"""The compiler, in its own process group (acship.fused.build runs it through :func:`run_compiler`).

The compiler and its children (cc1plus, as, ld) run in a new session under a small watchdog that
kills the whole group when the acship process ends, however it ends (Ctrl-C, SIGTERM, SIGKILL), so
no compiler outlives the run that started it (docs/KERNEL_ABI.md).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading

#: runs the compiler (argv[1:]) in this process's new session and kills the whole group as soon as
#: stdin reaches EOF, i.e. when the acship process holding the pipe's other end has ended
_WATCHDOG = (
    "import os, signal, subprocess, sys, threading\n"
    "p = subprocess.Popen(sys.argv[1:], stdin=subprocess.DEVNULL)\n"
    "def watch():\n"
    "    while os.read(0, 4096):\n"
    "        pass\n"
    "    os.killpg(0, signal.SIGKILL)\n"
    "threading.Thread(target=watch, daemon=True).start()\n"
    "os._exit(p.wait() & 255)\n"
)


def _terminated(signum, frame):
    raise SystemExit(128 + signum)     # unwinds the build's clean-up (its temporary), then exits as SIGTERM


def run_compiler(cmd: list[str], timeout: float = 600) -> tuple[int, str]:
    """Run ``cmd``; (exit status, stderr).  On POSIX the compiler and its children (cc1plus, as, ld)
    run in their own process group, which is killed when this call ends by an exception (Ctrl-C,
    timeout) and, through the watchdog's pipe, when this process dies (SIGKILL).  A SIGTERM that
    would end the process unhandled (the default action) is turned into ``SystemExit(143)`` while the
    compiler runs, so that the clean-up runs too."""
    if os.name != "posix":
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        return p.returncode, p.stderr
    previous = None
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return _run_watched(cmd, timeout)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run_watched(cmd: list[str], timeout: float) -> tuple[int, str]:
    with tempfile.TemporaryFile(mode="w+") as err:
        p = subprocess.Popen([sys.executable, "-I", "-S", "-c", _WATCHDOG, *cmd], stdin=subprocess.PIPE,
                             stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
        try:
            rc = p.wait(timeout=timeout)
        finally:
            if p.poll() is None:          # interrupted or timed out: end the whole group now
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except OSError:
                    pass
                p.wait()
            p.stdin.close()
        err.seek(0)
        return rc, err.read()
