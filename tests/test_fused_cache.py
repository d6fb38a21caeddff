"""The kernel's build and cache at their edges (acship/fused/build.py, acship/fused/abi.py):

- the library's argument lists are checked against abi.py name by name: a renamed or reordered
  entry, or another ABI version, is refused with a line naming it;
- a damaged cached library (truncated) is found by its size and SHA-256 record and rebuilt with
  one warning, and the run gives the right numbers (no crash in the dynamic loader);
- a run killed while compiling (SIGKILL, SIGTERM, Ctrl-C) leaves no compiler running; a killed
  build's temporaries are swept by the next build once stale;
- a cache that cannot be written warns once, naming it and ACSHIP_CACHE, keeps the library in a
  per-user folder (loaded, not compiled, by the next run) and leaves no temporary folder;
- ACSHIP_REQUIRE_KERNEL turns the kernel tests' skip into a failure.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from acship.fused import abi
from acship.fused import build as fb

ROOT = Path(__file__).resolve().parent.parent
linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc for processes")


def env(**more) -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.pop("ACSHIP_REQUIRE_KERNEL", None)
    e.update({k: str(v) for k, v in more.items()})
    return e


# ------------------------------------------------------------------ the table
def test_a_renamed_or_reordered_entry_is_refused(lib):
    abi.check(lib)                                                       # the table and the kernel agree
    renamed = dict(abi.LISTS)
    which, names = renamed["float parameters"]
    renamed["float parameters"] = (which, tuple("Kp:3" if n == "kp:3" else n for n in names))
    with pytest.raises(abi.AbiMismatch, match=r"float parameters entry 4 is 'kp:3' in the kernel .* 'Kp:3' in acship"):
        abi.check(lib, lists=renamed)
    reordered = dict(abi.LISTS)
    which, names = reordered["pointers"]
    swapped = list(names)
    swapped[16], swapped[15] = swapped[15], swapped[16]
    reordered["pointers"] = (which, tuple(swapped))
    with pytest.raises(abi.AbiMismatch, match=r"pointers entry 15 is 'eta' in the kernel .* 'nu' in acship"):
        abi.check(lib, lists=reordered)
    shorter = dict(abi.LISTS)
    shorter["integer parameters"] = (0, abi.INT_PARAMS[:-1])
    last = len(abi.INT_PARAMS) - 1
    with pytest.raises(abi.AbiMismatch, match=rf"entry {last} is '{abi.INT_PARAMS[-1]}' in the kernel .* '\(none\)'"):
        abi.check(lib, lists=shorter)


def test_build_refuses_a_library_that_differs_from_the_table(lib, monkeypatch):
    """build() itself: one warning naming the entry, None (the eager path runs)."""
    which, names = abi.LISTS["integer parameters"]
    monkeypatch.setattr(abi, "LISTS", {**abi.LISTS, "integer parameters": (which, names[1:] + names[:1])})
    monkeypatch.setattr(fb, "_loaded", {})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert fb.build() is None
    assert len(caught) == 1 and issubclass(caught[0].category, fb.FusedUnavailableWarning)
    assert "integer parameters entry 0 is 'B' in the kernel" in str(caught[0].message)
    monkeypatch.setattr(abi, "ABI_VERSION", abi.ABI_VERSION + 1)
    with pytest.raises(abi.AbiMismatch, match="ABI version"):
        abi.check(lib)


def test_the_abi_version_is_defined_once():
    """abi.py defines it; the C++ takes it from the build (no second definition to drift)."""
    src = fb.SOURCE.read_text()
    assert "fused_abi_version() { return ACSHIP_ABI_VERSION; }" in src and "#define ACSHIP_ABI_VERSION" not in src
    assert "ABI_VERSION =" not in Path(fb.__file__).read_text()


# ------------------------------------------------------------------ a damaged library in the cache
SIMULATE = """
import sys, warnings
import numpy as np
import acship
cfg = acship.load_config("research/configs/case1_actdc.toml", ["sim.duration=0.5"], batch=3)
res = acship.simulate(cfg)
assert res.extra.get("learner_implementation") == "fused", res.extra
np.save(sys.argv[1], res.arrays["U"])
"""


@pytest.mark.slow
def test_a_truncated_library_is_rebuilt_with_one_warning(lib, tmp_path):
    """Truncated to 5000 bytes, then to half its size: each run exits 0, with one warning line, the
    kernel's numbers, and leaves a library that matches its record."""
    from acship.config import load_config
    from acship.engine.fused_backend import run_fused

    cfg = load_config(ROOT / "research/configs/case1_actdc.toml", ["sim.duration=0.5"], batch=3)
    want = run_fused(cfg, lib=lib).arrays["U"]
    src = Path(lib.acship_build_info["path"]).parent
    folder = tmp_path / "cache" / "fused" / src.name
    shutil.copytree(src, folder)
    so = folder / fb.LIB_NAME
    assert fb.verify(so) is None
    for size in (5000, so.stat().st_size // 2):
        with open(so, "r+b") as f:
            f.truncate(size)
        assert "bytes where its record says" in fb.verify(so)
        out = subprocess.run([sys.executable, "-c", SIMULATE, str(tmp_path / "U.npy")], cwd=ROOT, text=True,
                             capture_output=True, timeout=600, env=env(ACSHIP_CACHE=tmp_path / "cache"))
        assert out.returncode == 0, out.stderr[-2000:]
        lines = [x for x in out.stderr.splitlines() if "acship.fused" in x]
        assert len(lines) == 1 and f"the cached kernel {so} is {size} bytes" in lines[0], out.stderr
        assert "rebuilding it" in lines[0]
        np.testing.assert_array_equal(np.load(tmp_path / "U.npy"), want)
        assert fb.verify(so) is None


def test_a_library_without_a_record_or_with_a_bad_one_is_not_trusted(tmp_path):
    so = tmp_path / fb.LIB_NAME
    so.write_bytes(b"\x7fELF" + bytes(100))
    assert "has no record" in fb.verify(so)
    fb.write_record(so)
    assert fb.verify(so) is None
    so.write_bytes(b"\x7fELF" + bytes(99) + b"\x01")                   # same size, other bytes
    assert "SHA-256" in fb.verify(so)
    (tmp_path / fb.RECORD_NAME).write_text("{not json")
    assert "unreadable record" in fb.verify(so)
    assert not list(tmp_path.glob("*.tmp"))


# ------------------------------------------------------------------ no compiler outlives its run
def _stat(pid: str) -> tuple[int, str]:
    """(process group, command line) of a running process, or (-1, '') once it has gone (a zombie,
    waiting for a parent that does not reap it, runs nothing)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        return (-1, "") if fields[0] in ("Z", "X") else (int(fields[2]), cmd)
    except (OSError, IndexError, ValueError):
        return -1, ""


def _processes() -> dict[str, tuple[int, str]]:
    return {p: _stat(p) for p in os.listdir("/proc") if p.isdigit()}


# Ctrl-C is restored first: a shell starts a background job with SIGINT ignored, and the child would inherit it
BUILD = ("import signal\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
         "from acship.fused.build import build\nbuild()\n")


@linux
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_run_killed_while_compiling_leaves_no_compiler(tmp_path, sig):
    cache = tmp_path / "cache"
    child = subprocess.Popen([sys.executable, "-c", BUILD], cwd=ROOT, env=env(ACSHIP_CACHE=cache),
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    group, deadline = None, time.time() + 120
    try:
        while group is None and time.time() < deadline and child.poll() is None:
            tmps = list(cache.glob("fused/*/.fused.*.so.tmp"))
            if tmps:
                for pgid, cmd in _processes().values():
                    if str(tmps[0]) in cmd and "-DACSHIP_ABI_VERSION" in cmd:
                        group = pgid
            time.sleep(0.1)
        assert group is not None, "no compiler was seen running"
        time.sleep(1.0)                                                  # cc1plus is under way
        assert any(pgid == group for pgid, _ in _processes().values())
        child.send_signal(sig)
        child.wait(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stderr.close()
    left = []
    for _ in range(50):                                                  # at most 5 s
        left = [cmd for pgid, cmd in _processes().values() if pgid == group]
        if not left:
            break
        time.sleep(0.1)
    assert not left, left
    assert not list(cache.glob("fused/*/fused.so"))
    if sig != signal.SIGKILL:                                            # cleaned up by the run itself
        assert not list(cache.glob("fused/*/.fused.*.tmp"))


def test_stale_build_temporaries_are_swept_by_the_next_build(tmp_path):
    root = tmp_path / "fused"
    (root / "old").mkdir(parents=True)
    stale, fresh = root / "old" / ".fused.abc123.so.tmp", root / "old" / ".fused.def456.so.tmp"
    stale.write_bytes(b"x" * 10)
    fresh.write_bytes(b"x" * 10)
    two_hours_ago = time.time() - 2 * 3600
    os.utime(stale, (two_hours_ago, two_hours_ago))
    other = root / "old" / "notes.tmp"                                   # not a build temporary: kept
    other.write_text("x")
    os.utime(other, (two_hours_ago, two_hours_ago))
    path, compiled, _, msg = fb._obtain(root / "new", "false", ())     # a build that fails at once
    assert path is None and compiled and msg
    assert not stale.exists() and fresh.exists() and other.exists()
    assert not list((root / "new").iterdir())                            # its own temporary removed


# ------------------------------------------------------------------ a cache that cannot be written
INFO = """
import json, warnings
warnings.simplefilter("always")
from acship.fused.build import build
lib = build()
print(json.dumps(lib and {k: lib.acship_build_info[k] for k in ("path", "compiled_now")}))
"""


def _run_info(tmp_path, **more):
    out = subprocess.run([sys.executable, "-c", INFO], cwd=ROOT, text=True, capture_output=True, timeout=600,
                         env=env(ACSHIP_CACHE=tmp_path / "a-file" / "cache", TMPDIR=tmp_path / "tmp", **more))
    assert out.returncode == 0, out.stderr[-2000:]
    import json

    return json.loads(out.stdout.strip().splitlines()[-1]), [x for x in out.stderr.splitlines() if "acship.fused" in x]


@pytest.mark.slow
def test_an_unwritable_cache_warns_once_and_keeps_the_library_in_a_user_folder(tmp_path):
    """ACSHIP_CACHE under a file (unwritable even for root): one warning naming the cache and the
    variable; the library is built once into <tmp>/acship-<uid>/ and loaded from there by the next
    run; no temporary acship-fused-* folder is left."""
    (tmp_path / "a-file").write_text("not a folder")
    (tmp_path / "tmp").mkdir()
    first, lines1 = _run_info(tmp_path)
    second, lines2 = _run_info(tmp_path)
    fallback = tmp_path / "tmp" / f"acship-{os.getuid()}"
    for info, lines in ((first, lines1), (second, lines2)):
        assert len(lines) == 1, lines
        assert f"the kernel cache {tmp_path / 'a-file' / 'cache'} cannot be written" in lines[0]
        assert "ACSHIP_CACHE" in lines[0] and str(fallback) in lines[0]
        assert info["path"].startswith(str(fallback))
    assert first["compiled_now"] and not second["compiled_now"]
    assert not list((tmp_path / "tmp").glob("acship-fused-*"))
    assert fb.verify(Path(first["path"])) is None


def test_a_shared_fallback_folder_is_not_used_and_nothing_is_left(tmp_path):
    """Where <tmp>/acship-<uid> is not this user's private folder, the build goes to a scratch folder
    that is removed again (here the build fails at once: CXX=false)."""
    (tmp_path / "a-file").write_text("not a folder")
    shared = tmp_path / "tmp" / f"acship-{os.getuid()}"
    shared.mkdir(parents=True)
    shared.chmod(0o777)
    info, lines = _run_info(tmp_path, CXX="false")
    assert info is None
    assert sum("cannot be written" in x for x in lines) == 1 and any("C++ build failed" in x for x in lines)
    assert not list((tmp_path / "tmp").glob("acship-fused-*")) and not list(shared.iterdir())


# ------------------------------------------------------------------ CI: the kernel is required
def test_require_kernel_turns_the_skip_into_a_failure(tmp_path):
    """With no compiler (CXX=/nonexistent) a kernel test skips; with ACSHIP_REQUIRE_KERNEL=1 it fails."""
    test = "tests/test_fused_golden.py::test_divergence_test"
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0", test]
    base = env(CXX="/nonexistent", ACSHIP_CACHE=tmp_path / "cache")
    skipped = subprocess.run(cmd, cwd=ROOT, text=True, capture_output=True, timeout=300, env=base)
    assert skipped.returncode == 0 and "1 skipped" in skipped.stdout, skipped.stdout[-2000:]
    failed = subprocess.run(cmd, cwd=ROOT, text=True, capture_output=True, timeout=300,
                            env={**base, "ACSHIP_REQUIRE_KERNEL": "1"})
    assert failed.returncode == 1 and "1 error" in failed.stdout, failed.stdout[-2000:]
    assert "ACSHIP_REQUIRE_KERNEL is set and the fused kernel cannot be built here" in failed.stdout
    assert "no C++ compiler (/nonexistent" in failed.stdout
