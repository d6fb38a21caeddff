"""Shared test set-up: one thread (CI has 2 cores), float64 throughout."""

import os
import sys
from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "research" / "configs"
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def configs_dir():
    return CONFIGS


_FULL_EPISODES: dict = {}


def full_episode(case: int, impl: str, ships: int = 3, seed: int = 11):
    """A 30 s AC-TDC episode of ``case`` on one learner implementation, computed once per session:
    the generic torch.optim path costs about a minute of CPU an episode, and several test modules
    (the closed-form solver, the fused kernel) compare against the same run."""
    key = (case, impl, ships, seed)
    if key not in _FULL_EPISODES:
        from acship.config import load_config
        from acship.engine.runner import Simulation

        cfg = load_config(CONFIGS / f"case{case}_actdc.toml", [f'controller.learner.implementation="{impl}"'],
                          batch=ships, seed=seed)
        _FULL_EPISODES[key] = Simulation(cfg).run()
    return _FULL_EPISODES[key]


@pytest.fixture
def registries_restored():
    """Registrations a test's plugins make are taken back after it (the registries are global)."""
    from acship.config import checks, plugins
    from acship.registry import REGISTRIES

    saved = {name: dict(reg._items) for name, reg in REGISTRIES.items()}
    saved_checks, saved_loaded = list(checks.CHECKS), dict(plugins._LOADED)
    yield
    for name, reg in REGISTRIES.items():
        reg._items.clear()
        reg._items.update(saved.get(name, {}))
    checks.CHECKS[:] = saved_checks
    plugins._LOADED.clear()
    plugins._LOADED.update(saved_loaded)


def expected_implementation(cfg) -> str:
    """What ``acship.engine.runner.simulate(cfg)`` runs the learner on (``auto``): the fused
    kernel where it applies and builds, else the closed-form ``fast`` path where the rule allows it,
    else ``generic``; a named implementation is taken as named."""
    from acship.engine.backend import choose_backend
    from acship.learning.fast import fast_path_supported

    lc = cfg.controller.learner
    if choose_backend(cfg).fused:
        return "fused"
    if lc.implementation == "fast" or (lc.implementation == "auto" and fast_path_supported(lc)[0]):
        return "fast"
    return "generic"


#: set (to anything but "" or "0") where the kernel must be tested: .ci/run sets it, so that a machine
#: that cannot build the kernel fails its kernel tests instead of skipping them
REQUIRE_KERNEL = "ACSHIP_REQUIRE_KERNEL"


def kernel_required() -> bool:
    """Whether ACSHIP_REQUIRE_KERNEL asks for the kernel (a missing one is then a failure)."""
    return os.environ.get(REQUIRE_KERNEL, "") not in ("", "0")


def kernel_unavailable(why: str):
    """A kernel test cannot run here: a skip, or a failure where ACSHIP_REQUIRE_KERNEL is set."""
    if kernel_required():
        pytest.fail(f"{REQUIRE_KERNEL} is set and {why}", pytrace=False)
    pytest.skip(why)


@pytest.fixture(scope="module")
def lib():
    """The loaded fused kernel (acship.fused); where it cannot be built here, a skip, or a failure
    under ACSHIP_REQUIRE_KERNEL."""
    import warnings

    from acship.fused.build import build

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        lib = build()
    if lib is None:
        kernel_unavailable("the fused kernel cannot be built here: "
                           + ("; ".join(str(w.message) for w in caught) or "see the warning"))
    return lib


def vector_env_equals_single_envs(cfg, opts: dict, acts, seed: int, atol: float):
    """Ship i of a vector env (seed ``seed``) against a single env with seed ``seed + i`` fed ship i's actions
    ``acts``: (steps, ships, action): positions to ``atol``, rewards to 1e-12 relative.  Returns the vector
    env's eta: (steps + 1, ships, 3)."""
    import gymnasium as gym
    import numpy as np

    from acship.rl import ENV_ID

    n, ships = acts.shape[:2]
    venv = gym.make_vec(ENV_ID, num_envs=ships, vectorization_mode="vector_entry_point", config=cfg, **opts)
    _, info = venv.reset(seed=seed)
    etas, rewards = [info["eta"]], []
    for k in range(n):
        _, r, *_, info = venv.step(acts[k])
        etas.append(info["eta"])
        rewards.append(r)
    etas, rewards = np.array(etas), np.array(rewards)
    for i in range(ships):
        env = gym.make(ENV_ID, config=cfg, **opts)
        _, inf = env.reset(seed=seed + i)
        E, R = [inf["eta"]], []
        for k in range(n):
            _, r, *_, inf = env.step(acts[k, i])
            E.append(inf["eta"])
            R.append(r)
        np.testing.assert_allclose(np.array(E), etas[:, i], rtol=0, atol=atol)
        np.testing.assert_allclose(np.array(R), rewards[:, i], rtol=1e-12, atol=0)
    return etas


def assert_simulate_refuses(preset: str, sets, pattern: str, tmp_path, capsys) -> None:
    """``acship simulate PRESET --set ...`` exits 2 with one line matching ``pattern`` (no traceback), writes
    nothing, and ``load_config`` raises ConfigError on the same input."""
    import re

    from acship.cli import main
    from acship.config import ConfigError, load_config
    from acship.config.load import preset_path

    out = tmp_path / "out"
    argv = ["simulate", str(preset_path(preset)), "--out", str(out), "--no-progress"]
    for s in sets:
        argv += ["--set", s]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(pattern, err.split("error: ", 1)[-1]), err
    assert not out.exists()
    with pytest.raises(ConfigError):
        load_config(preset_path(preset), sets)


def write_ppo_config(path, base, env: dict, head=(), rl=(), n_timesteps: int = 128):
    """Write a small PPO learning config at ``path``: ``base`` (a config path), the lines ``head`` before
    ``[rl]``, the lines ``rl`` inside it, the ``[rl.env]`` options ``env`` and 64-step rollouts on 2 envs."""
    def value(v):
        return str(v).lower() if isinstance(v, bool) else repr(v).replace("'", '"')

    lines = [f'base = "{base.as_posix()}"', f'name = "{path.stem}"', *head, "[rl]", 'algo = "ppo"', *rl, "[rl.env]"]
    lines += [f"{k} = {value(v)}" for k, v in env.items()]
    lines += ["[rl.ppo]", "n_envs = 2", f"n_timesteps = {n_timesteps}", "n_steps = 64", "batch_size = 64",
              "n_epochs = 1"]
    path.write_text("\n".join(lines) + "\n")
    return path
