"""Output files get the mode an ordinary open() gives under the user's umask,
not mkstemp's 0600, and folders mkdir's mode: 0644 / 0755 under umask 022, 0600 / 0700 under 077."""

import os
import stat

import pytest

from acship.cli import main
from acship.config import preset_path
from acship.io.atomic import atomic_write_json, current_umask

ACTDC = str(preset_path("case1_actdc"))
SHORT = ["--set", "sim.duration=0.06", "--no-progress"]


@pytest.fixture
def umask():
    old = os.umask(0o022)
    os.umask(old)
    yield lambda m: os.umask(m)
    os.umask(old)


@pytest.mark.parametrize("mask, fmode, dmode", [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)])
def test_every_output_gets_the_umask_mode(tmp_path, umask, mask, fmode, dmode):
    umask(mask)
    assert current_umask() == mask
    run, train = tmp_path / "run", tmp_path / "train"
    assert main(["simulate", ACTDC, "--out", str(run), "--set", "log.tensorboard=true", *SHORT]) == 0
    assert main(["train", ACTDC, "--episodes", "2", "--out", str(train), "--set", "log.tensorboard=true",
                 *SHORT]) == 0
    atomic_write_json(tmp_path / "plain.json", {"a": 1})
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    dirs = [p for p in tmp_path.rglob("*") if p.is_dir()]
    # the run's files, its TensorBoard folder and events, the checkpoints
    assert {"trajectory.npz", "metrics.json", "config.toml", "weights_final.npz"} <= {p.name for p in files}
    assert (run / "tensorboard").is_dir() and (train / "tensorboard").is_dir() and (train / "checkpoints").is_dir()
    bad = [(str(p.relative_to(tmp_path)), oct(stat.S_IMODE(p.stat().st_mode))) for p in files
           if stat.S_IMODE(p.stat().st_mode) != fmode]
    assert not bad, bad
    bad = [(str(p.relative_to(tmp_path)), oct(stat.S_IMODE(p.stat().st_mode))) for p in dirs
           if stat.S_IMODE(p.stat().st_mode) != dmode]
    assert not bad, bad
