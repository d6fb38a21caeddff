"""acship.load_run over every format version: the committed version-1 folder
(tests/fixtures/run_v1, written before the lean format), and version 2 (eta_d once, u_tdc left
out where it equals U, optional float32), all read back in one shape; numbers checked against an
independent recomputation of D31 from the arrays read."""

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from acship import load_run
from acship.cli import main
from acship.config import ConfigError
from acship.engine.metrics import metrics_from_arrays

ROOT = Path(__file__).resolve().parent.parent
V1 = ROOT / "tests" / "fixtures" / "run_v1"
CONFIGS = ROOT / "research" / "configs"
SHORT = ["--set", "sim.duration=0.2", "--no-progress"]      # T = 10 steps


def _d31(run):
    """D31 per ship from the arrays load_run returns (numpy, not the runner's streamed sums)."""
    a = run.arrays
    e = np.asarray(a["eta_d"], np.float64) - np.asarray(a["eta"], np.float64)
    e[..., 2] = np.remainder(e[..., 2] + math.pi, 2 * math.pi) - math.pi
    return metrics_from_arrays(a["t"], e, np.asarray(a["U"], np.float64), run.cfg.sim.dt, run.cfg.metrics.t_after)


def _check_one_shape(run, B, T, actdc):
    a = run.arrays
    for k in ("eta", "nu", "eta_d"):
        assert a[k].shape == (T + 1, B, 3), k
    for k in ("U", "gamma", "gamma_tilde", "u_tdc"):
        assert a[k].shape == (T, B, 3), k
    assert run.eta_d_path.shape == (T + 1, 3)
    np.testing.assert_array_equal(a["eta_d"], np.broadcast_to(run.eta_d_path[:, None], (T + 1, B, 3)))
    if actdc:
        assert a["u_ac"].shape == a["J"].shape[:2] + (3,) and a["W_a2_t"].shape[:2] == (T, B)
        assert not np.array_equal(a["u_tdc"], a["U"])            # eq. 23: U = u_TDC + G u_AC
    recomputed = _d31(run)
    for name in ("rmse_x_all", "rmse_psi_after", "iae_y_all", "max_abs_x_after", "effort_all", "tv_all"):
        np.testing.assert_allclose(run.per_ship[name], recomputed[name], rtol=1e-9, err_msg=name)


def test_reads_format_version_1_fixture():
    run = load_run(V1)
    assert run.format_version == 1
    with np.load(V1 / "trajectory.npz") as z:       # what the old format stored
        assert "format_version" not in z.files and z["eta_d"].shape == (11, 2, 3) and "u_tdc" in z.files
    assert run.cfg.controller.kind == "actdc" and run.cfg.batch == 2 and run.cfg.steps == 10
    _check_one_shape(run, 2, 10, actdc=True)
    assert set(run.weights) == {"init", "final"} and run.weights["final"]["W_a2"].shape == (2, 10, 3)


@pytest.fixture(scope="module")
def v2_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("saved")
    out = {}
    for name, cfg, extra in (("actdc", "case1_actdc", []), ("tdc", "case1_tdc", []),
                             ("tdc32", "case1_tdc", ["--set", 'record.dtype="float32"'])):
        out[name] = base / name
        assert main(["simulate", str(CONFIGS / f"{cfg}.toml"), "--out", str(out[name]), "--batch", "2", *SHORT,
                     *extra]) == 0
    return out


def test_reads_format_version_2_in_the_same_shape(v2_runs):
    v1 = load_run(V1)
    run = load_run(v2_runs["actdc"])
    assert run.format_version == 2
    assert json.loads((v2_runs["actdc"] / "metrics.json").read_text())["format_version"] == 2
    _check_one_shape(run, 2, 10, actdc=True)
    assert set(run.arrays) == set(v1.arrays)                # one documented set of names
    for k in run.arrays:
        assert run.arrays[k].shape == v1.arrays[k].shape, k


def test_tdc_file_is_lean_and_reads_back_whole(v2_runs):
    d = v2_runs["tdc"]
    with np.load(d / "trajectory.npz") as z:
        assert z["eta_d"].shape == (11, 3) and "u_tdc" not in z.files
        assert z["same_as"].tolist() == ["u_tdc=U"] and int(z["format_version"]) == 2
    run = load_run(d)
    _check_one_shape(run, 2, 10, actdc=False)
    assert run.arrays["u_tdc"] is run.arrays["U"]           # TDC: u_TDC is the whole input (eq. 17)
    assert not run.arrays["eta_d"].flags.writeable           # a view of the one path, not B copies


def test_float32_storage(v2_runs):
    run64, run32 = load_run(v2_runs["tdc"]), load_run(v2_runs["tdc32"])
    assert run32.arrays["eta"].dtype == np.float32 and run32.arrays["U"].dtype == np.float32
    assert run32.arrays["t"].dtype == np.float64             # 1-D grids keep their dtype
    np.testing.assert_allclose(run32.arrays["eta"], run64.arrays["eta"], rtol=1e-6, atol=1e-6)
    # the metrics were computed during the run, at full precision, and are the same
    np.testing.assert_array_equal(run32.per_ship["rmse_x_all"], run64.per_ship["rmse_x_all"])


def test_file_sizes_tdc(tmp_path):
    """The lean TDC file against what version 1 stored (every array as recorded): eta_d and u_tdc
    are 2 of the 7 (T, B, 3)-sized arrays, so about 2/7 = 29% less; float32 halves the rest."""
    from acship.config import load_config
    from acship.engine.folders import write_run
    from acship.engine.runner import simulate

    cfg = load_config(CONFIGS / "case1_tdc.toml", ["sim.duration=6.0"], batch=32)
    res = simulate(cfg)
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in res.arrays.items()})   # the version-1 file
    v1 = len(buf.getvalue())
    write_run(tmp_path / "v2", res)
    v2 = (tmp_path / "v2" / "trajectory.npz").stat().st_size
    res.config.record.dtype = "float32"
    write_run(tmp_path / "v2f32", res)
    f32 = (tmp_path / "v2f32" / "trajectory.npz").stat().st_size
    assert 0.70 < v2 / v1 < 0.73, (v1, v2)      # 1 - (2 - 1/32) / 7 = 0.719
    assert 0.49 < f32 / v2 < 0.52, (v2, f32)


def test_newer_format_is_one_line_error(tmp_path, v2_runs):
    import shutil

    d = tmp_path / "future"
    shutil.copytree(v2_runs["tdc"], d)
    with np.load(d / "trajectory.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["format_version"] = np.int64(99)
    np.savez(d / "trajectory.npz", **arrays)
    with pytest.raises(ConfigError, match="format_version 99 is newer than this acship reads"):
        load_run(d)
    with pytest.raises(ConfigError, match="is not a run folder: it has no config.toml"):
        load_run(tmp_path)
