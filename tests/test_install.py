"""A non-editable install runs the main job from any directory (presets are package data).

`pip install .` (no build isolation, no dependencies: they are the test environment's, made
visible to the fresh virtual environment by a .pth file) into a new venv, then
`acship reproduce --quick` from a directory outside the repository."""

from __future__ import annotations

import os
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_non_editable_install_reproduces_from_another_directory(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    deps = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
    # the fresh venv's own site-packages come first; the test environment's provide torch, numpy, ...
    (purelib / "zz_acship_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    build = tmp_path / "build"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-compile",
                    "-q", "--disable-pip-version-check", "--target", str(purelib), "--upgrade", str(ROOT)],
                   check=True, timeout=300, env={**env, "TMPDIR": str(tmp_path), "PIP_BUILD": str(build)})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = subprocess.run([str(py), "-c", "import acship, acship.config as c; print(acship.__file__); "
                            "print(c.preset_path('case1_tdc'))"], capture_output=True, text=True, cwd=elsewhere,
                           env=env, check=True).stdout.split()
    assert where[0].startswith(str(purelib)), where          # the installed copy, not the repository
    assert where[1].startswith(str(purelib)) and Path(where[1]).is_file()
    p = subprocess.run([str(py), "-m", "acship", "reproduce", "--quick", "--out", "rep", "--no-progress"],
                       capture_output=True, text=True, cwd=elsewhere, env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    rep = elsewhere / "rep"
    assert (rep / "report.md").is_file() and (rep / "case1" / "tdc" / "config.toml").is_file()
