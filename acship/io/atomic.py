"""Atomic output writing: every file goes to a temporary name, then os.replace.

A file written here gets the mode an ordinary ``open()`` would give it under the
user's umask (0644 under umask 022), not ``mkstemp``'s 0600, so that a lab's shared
results folder stays readable; a temporary folder (TensorBoard events,
moved into place when the run ends) gets the mode ``mkdir`` would give it.

A folder "holds a run" when it has any file or folder a run writes, or the
leftovers of one that was killed (temporary files and folders), so that a rerun
into it without ``--force`` (or ``--resume``) is refused instead of mixing old
output with new.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
from pathlib import Path

import numpy as np

#: what a run folder holds (write_run, run_to_folder, train); any of them marks a folder as a run's
RUN_MARKERS = ("metrics.json", "config.toml", "trajectory.npz", "weights_init.npz", "weights_final.npz",
               "tensorboard", "episodes.json", "checkpoints", "last_episode")
#: the temporary names a killed writer may leave behind (atomic_file, temp_dir)
LEFTOVER_GLOBS = (".*.tmp",)


def current_umask() -> int:
    """The process's umask, read without changing it where Linux says it (/proc/self/status)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)  # elsewhere: set and restore (the only portable way to read it)
    os.umask(old)
    return old


def _chmod_like_open(fd_or_path, mode: int) -> None:
    wanted = mode & ~current_umask()
    if isinstance(fd_or_path, int):
        if hasattr(os, "fchmod"):
            os.fchmod(fd_or_path, wanted)
    else:
        os.chmod(fd_or_path, wanted)


@contextlib.contextmanager
def atomic_file(path: str | Path):
    """A binary file handle on a temporary name beside ``path``, renamed onto it on success
    (after fsync) and removed on any error or interrupt, so ``path`` is whole or untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        _chmod_like_open(fd, 0o666)  # mkstemp's 0600 would hide the results from colleagues
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if exc.filename is None and exc.errno is not None:   # a full disk: name the file it was writing
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def temp_dir(parent: str | Path, name: str) -> Path:
    """A new empty folder ``parent/.name.<random>.tmp`` with mkdir's mode under the umask (mkdtemp's
    is 0700), to be moved into place with :func:`move_into_place` when whole."""
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".tmp", dir=parent))
    _chmod_like_open(tmp, 0o777)
    return tmp


def move_into_place(tmp: str | Path, final: str | Path) -> Path:
    """Rename a finished temporary folder onto ``final`` (an old ``final`` is removed first)."""
    final = Path(final)
    if final.exists():
        shutil.rmtree(final) if final.is_dir() else final.unlink()
    os.replace(tmp, final)
    return final


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file renamed over it)."""
    with atomic_file(path) as f:
        f.write(data)


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode())


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if np.isfinite(f) else None  # JSON has no NaN: null
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def atomic_write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically (NaN as null)."""
    atomic_write_text(path, json.dumps(_clean(obj), indent=2) + "\n")


def atomic_write_npz(path, **arrays) -> None:
    """Uncompressed npz straight into the temporary file (compressing a large run's trajectory
    cost several times the run itself, and an in-memory buffer held the file twice)."""
    with atomic_file(path) as f:
        np.savez(f, **arrays)


def leftovers(folder: str | Path, below: bool = False) -> list[Path]:
    """Temporary files and folders that a killed writer left in ``folder`` (``below``: anywhere
    under it, e.g. a train run's checkpoints/), outermost first."""
    folder = Path(folder)
    found = {p for g in LEFTOVER_GLOBS for p in (folder.rglob(g) if below else folder.glob(g))}
    return sorted(p for p in found if not any(q in found for q in p.parents))


def holds_run(folder: str | Path) -> bool:
    """True if ``folder`` has any output of a run, whole or partial (see the module docstring)."""
    folder = Path(folder)
    return folder.is_dir() and (any((folder / m).exists() for m in RUN_MARKERS) or bool(leftovers(folder)))


def run_kind(folder: str | Path) -> str | None:
    """Which command's output ``folder`` holds ("sweep", "reproduce", "rl train", "train",
    "evaluate", "simulate"), from the files each one writes; None when it holds none of them (a
    run killed before its first file holds only leftovers)."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    has = lambda *names: any((folder / n).exists() for n in names)  # noqa: E731
    if has("plan.json", "sweep.toml", "cells"):
        return "sweep"
    if has("reproduce.json", "report.md", "case1", "case2"):
        return "reproduce"
    if has("model_final.zip", "episodes.csv"):
        return "rl train"
    if has("checkpoints", "last_episode"):
        return "train"
    if has("episodes.json"):
        return "evaluate"
    if has("config.toml", "metrics.json", "trajectory.npz", "weights_final.npz"):
        return "simulate"
    return None


def require_kind(folder: str | Path, wanted: str, flag: str = "--resume") -> None:
    """A ConfigError when ``folder`` holds the output of another command than ``wanted``: a resume
    continues a run of its own kind, never mixes two."""
    from ..errors import ConfigError

    kind = run_kind(folder)
    if kind is not None and kind != wanted:
        raise ConfigError(f"{flag}: --out {str(folder)!r} holds a {kind} run, not a {wanted} run; "
                          f"choose another folder (or --force, without {flag}, to replace it)")


def swap_in(stage: str | Path, folder: str | Path) -> None:
    """Replace the run in ``folder`` by the whole run in ``stage`` (a folder inside it): the old
    run's files go only now that the new one is complete; other files in ``folder`` stay."""
    stage, folder = Path(stage), Path(folder)
    for p in [folder / m for m in RUN_MARKERS] + leftovers(folder):
        if p == stage:
            continue
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    for p in sorted(stage.iterdir(), key=lambda q: q.name == "config.toml"):  # config.toml last
        os.replace(p, folder / p.name)
    stage.rmdir()


def clear_run(folder: str | Path) -> None:
    """Remove what :func:`holds_run` looks for (``--force``): a new run must not mix with an old one."""
    folder = Path(folder)
    for p in [folder / m for m in RUN_MARKERS] + leftovers(folder):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def has_no_files(folder: str | Path) -> bool:
    """True if ``folder`` (a folder) has no file anywhere below it."""
    return not any(p.is_file() or p.is_symlink() for p in Path(folder).rglob("*"))


_DEFERRING = []   # a held-back SIGINT per active sigint_deferred block (nested blocks join the outer one)


@contextlib.contextmanager
def sigint_deferred():
    """Hold a Ctrl-C (SIGINT) that arrives inside the block until the block has finished, then
    raise it (KeyboardInterrupt): for short writes that start threads (tensorboard's event writer)
    and must not be left half-done while the caller's interrupt path removes their folder.  A
    nested block joins the outer one.  Outside the main thread, or where SIGINT is ignored, the
    block runs as it is."""
    if _DEFERRING:
        yield
        return
    got = []
    try:
        old = signal.getsignal(signal.SIGINT)
        if old is signal.SIG_IGN:
            yield
            return
        signal.signal(signal.SIGINT, lambda *_: got.append(1))
    except ValueError:  # not the main thread: signals are not ours to hold
        yield
        return
    _DEFERRING.append(got)
    try:
        yield
    finally:
        _DEFERRING.pop()
        signal.signal(signal.SIGINT, old)
    if got:
        raise KeyboardInterrupt


@contextlib.contextmanager
def removed_if_left_empty(folder: str | Path):
    """On an error (or interrupt) inside the block, remove ``folder`` if the block created it and
    left no file in it: an error found before a run starts leaves no empty output folder."""
    folder = Path(folder)
    existed = folder.exists()
    try:
        yield folder
    except BaseException:
        if not existed and folder.is_dir() and has_no_files(folder):
            shutil.rmtree(folder, ignore_errors=True)
        raise


#: the advisory lock file a run holds in its output folder (``out_lock``); not a run marker
LOCK_NAME = ".acship.lock"
_HELD: dict[str, list] = {}   # resolved folder -> [fd, depth]: this process's locks (re-entrant)


def _holder_pid(path: Path) -> str:
    try:
        return path.read_text().strip() or "unknown"
    except OSError:
        return "unknown"


@contextlib.contextmanager
def out_lock(folder: str | Path, flag: str = "--out"):
    """Hold an advisory lock (``fcntl.flock``) on ``folder/.acship.lock`` for the block: a second
    process writing into the same folder is refused with a ConfigError naming the folder and the
    holder's pid.  The kernel drops the lock when its holder exits however it exits (a SIGKILL
    too); the file is removed on release, and a folder this block created and left empty goes
    with it.  Re-entrant within one process.  Where ``fcntl`` is missing the block runs unlocked."""
    from ..errors import ConfigError

    folder = Path(folder)
    key = str(folder.resolve())
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield folder
        finally:
            _HELD[key][1] -= 1
        return
    try:
        import fcntl
    except ImportError:  # pragma: no cover (not POSIX)
        yield folder
        return
    existed = folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~current_umask())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ConfigError(f"{flag} {str(folder)!r} is in use by another acship run (pid "
                              f"{_holder_pid(path)}); wait for it to end or choose another folder") from None
        try:  # the holder before us may have removed the file between our open and our lock
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _HELD[key] = [fd, 1]
    try:
        yield folder
    finally:
        del _HELD[key]
        try:
            path.unlink()
        except OSError:
            pass
        os.close(fd)
        if not existed:
            try:
                folder.rmdir()  # only when empty: what the run wrote stays
            except OSError:
                pass
