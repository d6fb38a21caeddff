"""The engine's one control step and the ``engine`` key (docs/ENGINE.md).

- One definition: the runner, training episodes and the Gymnasium batch step through
  :class:`acship.engine.step.ClosedLoop`; no other module integrates the plant inside a loop.
- ``engine = "auto" | "eager" | "fused"`` is decided by :func:`acship.engine.backend.choose_backend`
  alone; ``engine = "fused"`` where the kernel cannot run is one line naming the key and the
  reason, exit 2, nothing written; ``auto`` falls back with one warning naming what is missing;
  ``controller.learner.implementation = "fused"`` loads as ``engine = "fused"`` with one warning.
"""

from __future__ import annotations

import ast
import logging
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from acship import load_config
from acship.cli import main
from acship.config import ConfigError, preset_path
from acship.engine.backend import choose_backend
from acship.fused.build import FusedUnavailableWarning

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "acship"
ACTDC = str(preset_path("case1_actdc"))
TDC = str(preset_path("case1_tdc"))
SHORT = ["sim.duration=0.1", "batch=2"]


def _calls(path: Path, names: set[str]) -> list[int]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, "id", None) in names or getattr(n.func, "attr", None) in names)]


def test_one_module_integrates_the_plant_in_a_loop():
    """plant.step(...) is called in acship.engine.step only, beside the EKF's own process model
    (acship.estimation.model: the estimator's prediction, D30, not a step of the loop)."""
    hits = {str(p.relative_to(ROOT)): lines for p in PKG.rglob("*.py")
            if (lines := [ln for ln in _calls(p, {"step"}) if ".plant.step(" in
                          p.read_text(encoding="utf-8").splitlines()[ln - 1]])}
    assert sorted(hits) == ["acship/engine/step.py", "acship/estimation/model.py"], hits


def test_the_backend_is_decided_in_one_function():
    """Nothing outside acship.engine.backend asks whether the kernel applies."""
    users = sorted(str(p.relative_to(ROOT)) for p in PKG.rglob("*.py")
                   if _calls(p, {"fused_supported", "kernel_applies"})
                   and p.name not in ("backend.py", "episode.py", "fused_backend.py"))
    assert users == [], users


def test_auto_eager_and_fused():
    auto = load_config(ACTDC, SHORT)
    assert auto.engine == "auto" and choose_backend(auto).fused
    eager = load_config(ACTDC, [*SHORT, 'engine="eager"'])
    assert not choose_backend(eager).fused and "engine = 'eager'" in choose_backend(eager).why
    named = load_config(ACTDC, [*SHORT, 'controller.learner.implementation="generic"'])
    assert not choose_backend(named).fused      # a named Python learner runs on the eager engine
    assert choose_backend(load_config(TDC, [*SHORT, 'engine="fused"'])).fused


def test_engine_fused_refused_for_an_option_the_kernel_lacks():
    with pytest.raises(ConfigError, match=r"^engine: 'fused' is not possible here \(the controller must see the truth"):
        load_config(ACTDC, [*SHORT, 'engine="fused"', "sensors.enabled=true"])
    with pytest.raises(ConfigError, match=r"^engine: 'fused' is not possible here \(controller.learner.implementation"):
        load_config(ACTDC, [*SHORT, 'engine="fused"', 'controller.learner.implementation="generic"'])
    with pytest.raises(ConfigError, match=r"^engine: 'fused' cannot run a controller handed in"):
        choose_backend(load_config(ACTDC, [*SHORT, 'engine="fused"']), "a controller")
    with pytest.raises(ConfigError, match=r"^engine: .*'warp'.*allowed"):
        load_config(ACTDC, ['engine="warp"'])


def _cli(tmp_path, env_extra: dict, *sets: str):
    import os

    env = {**os.environ, "PYTHONPATH": str(ROOT), "ACSHIP_CACHE": str(tmp_path / "cache"), **env_extra}
    out = tmp_path / "out"
    args = [sys.executable, "-m", "acship", "simulate", ACTDC, "--out", str(out), "--no-progress"]
    for s in (*SHORT, *sets):
        args += ["--set", s]
    p = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    return p, out


@pytest.mark.parametrize("sets,env,why", [
    (('engine="fused"',), {"CXX": "no-such-compiler-acship"}, "no C++ compiler"),
    (('engine="fused"', "sensors.enabled=true"), {}, "truth"),
    (('engine="fused"', 'dtype="float16"'), {}, "dtype"),
])
def test_cli_engine_fused_where_it_cannot_run_is_one_line_exit_2(tmp_path, sets, env, why):
    p, out = _cli(tmp_path, env, *sets)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert why in lines[0] and ("engine" in lines[0] or why == "dtype") and "Traceback" not in p.stderr
    assert not out.exists()


def test_auto_falls_back_with_one_warning_naming_what_is_missing(monkeypatch, tmp_path):
    from acship.engine.runner import simulate

    monkeypatch.setenv("ACSHIP_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", "no-such-compiler-acship")
    cfg = load_config(ACTDC, SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate(cfg)
    assert len(caught) == 1 and issubclass(caught[0].category, FusedUnavailableWarning)
    assert "no C++ compiler" in str(caught[0].message)
    assert res.extra["learner_implementation"] == "fast"       # the eager engine ran it
    with pytest.raises(ConfigError, match=r"^engine: 'fused' cannot run here \(.*no C\+\+ compiler"):
        choose_backend(load_config(ACTDC, [*SHORT, 'engine="fused"']))


def test_implementation_fused_loads_as_engine_fused_with_one_warning(caplog):
    from acship.config import load as load_mod

    load_mod._LEGACY_WARNED.clear()
    with caplog.at_level(logging.WARNING, logger="acship"):
        a = load_config(ACTDC, [*SHORT, 'controller.learner.implementation="fused"'])
        b = load_config(ACTDC, [*SHORT, 'controller.learner.implementation="fused"'])
    lines = [r.getMessage() for r in caplog.records if "now means" in r.getMessage()]
    assert len(lines) == 1 and "engine = 'fused'" in lines[0] and "\n" not in lines[0]
    assert a.engine == b.engine == "fused" and a.controller.learner.implementation == "fast"
    with pytest.raises(ConfigError, match=r"^controller.learner.implementation: 'fused' means engine"):
        load_config(ACTDC, [*SHORT, 'controller.learner.implementation="fused"', 'engine="eager"'])


def test_tensorboard_and_recording_on_the_kernel_without_a_config_copy(tmp_path):
    """A run folder with log.tensorboard on runs in the kernel (engine = 'fused' is allowed with it)
    and keeps the config it was given."""
    from acship.engine.folders import run_to_folder

    cfg = load_config(ACTDC, [*SHORT, 'engine="fused"', "log.tensorboard=true", "record.every=2"])
    res = run_to_folder(cfg, tmp_path / "f", progress=True)
    assert res.extra["learner_implementation"] == "fused" and res.config.log.tensorboard
    assert list((tmp_path / "f" / "tensorboard").iterdir())
    assert res.arrays["step_index"].tolist() == [0, 2, 4, 5]       # every 2nd sample and the last (T = 5)


def test_bench_env_steps_rows_put_both_backends_side_by_side():
    from acship.bench.envsteps import env_steps_lines, env_steps_rows

    rows = env_steps_rows((1, 4), steps=2)
    assert [(r["batch"], r["engine"]) for r in rows] == [(1, "eager"), (1, "fused"), (4, "eager"), (4, "fused")]
    assert all(r["env_steps_per_s"] > 0 for r in rows)                 # the kernel column measured too
    assert len(env_steps_lines(rows)) == 4


def test_main_accepts_engine_eager(tmp_path):
    assert main(["simulate", TDC, "--out", str(tmp_path / "e"), "--no-progress", "--set", 'engine="eager"',
                 "--set", "sim.duration=0.1"]) == 0
