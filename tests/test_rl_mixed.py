"""Mixed-case RL training (study 4c): `[rl] mix = [...]` puts several learning configs'
ship batches side by side as one SB3 VecEnv: shapes, seeding (mixed ship j = ship j of the
single-case env of the same seed), train + resume, the per-part policy configs under simulate,
and bad input (one line, exit 2, nothing written)."""

import importlib.util
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from acship.cli import main

ROOT = Path(__file__).resolve().parent.parent
LEARN = ROOT / "research" / "learning"
HAS_RL = all(importlib.util.find_spec(m) is not None for m in ("gymnasium", "stable_baselines3"))
pytestmark = pytest.mark.skipif(not HAS_RL, reason="needs the rl extra (gymnasium, stable-baselines3)")
SHORT = {"sim": {"duration": 0.2}}


def run_cli(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def mixed_file(tmp_path: Path, parts, name="m.toml", extra="") -> Path:
    p = tmp_path / name
    p.write_text(f'name = "m"\n{extra}[rl]\nmix = [{", ".join(repr(str(x)) for x in parts)}]\n')
    return p


def test_mixed_vecenv_shapes_and_ship_j_equals_the_single_case_env():
    from acship.rl.sb3 import MixedShipsVecEnv, ShipsVecEnv

    cases = ("case1", "case2")
    mixed = MixedShipsVecEnv([ShipsVecEnv.make(2, case=c, config=SHORT) for c in cases])
    single = {c: ShipsVecEnv.make(4, case=c, config=SHORT) for c in cases}
    assert mixed.num_envs == 4 and mixed.observation_space == single["case1"].observation_space
    for env in (mixed, *single.values()):
        env.seed(7)
    obs = {"mixed": mixed.reset(), **{c: e.reset() for c, e in single.items()}}
    assert obs["mixed"].shape == (4, 17)
    rng = np.random.default_rng(0)
    for _ in range(12):          # past the 10-step horizon: the autoreset continues the ship's own seed
        np.testing.assert_array_equal(obs["mixed"][:2], obs["case1"][:2])   # ships 0, 1: case 1, seeds 7, 8
        np.testing.assert_array_equal(obs["mixed"][2:], obs["case2"][2:])   # ships 2, 3: case 2, seeds 9, 10
        a = rng.uniform(-1, 1, (4, 3)).astype(np.float32)
        o, r, d, infos = mixed.step(a)
        ref = {c: e.step(a) for c, e in single.items()}
        assert o.shape == (4, 17) and r.shape == (4,) and d.shape == (4,) and len(infos) == 4
        np.testing.assert_array_equal(r, np.concatenate([ref["case1"][1][:2], ref["case2"][1][2:]]))
        obs = {"mixed": o, **{c: ref[c][0] for c in cases}}
    assert len(mixed.get_attr("horizon")) == 4 and mixed.env_method("close_extras", indices=[3]) == [None]


@pytest.mark.slow
def test_mixed_train_policies_per_part_then_resume(tmp_path, capsys):
    cfg = mixed_file(tmp_path, [LEARN / "rl_case1.toml", LEARN / "rl_case2.toml"])
    out = tmp_path / "mixed"
    common = ["--set", "sim.duration=1.0", "--set", "rl.ppo.n_steps=64", "--set", "rl.checkpoint_every=256",
              "--no-progress"]
    rc, stdout, err = run_cli(["rl", "train", str(cfg), "--algo", "ppo", "--steps", "256", "--envs", "4",
                               "--seed", "5", "--out", str(out), *common], capsys)
    assert rc == 0, err
    assert "ppo residual, 256 steps on 4 ship(s)" in stdout and "policy_part2.toml" in stdout
    saved = tomllib.loads((out / "config.toml").read_text())
    assert saved["rl"] == {"mix": ["config_part1.toml", "config_part2.toml"]} and saved["seed"] == 5
    parts = [tomllib.loads((out / f"config_part{i}.toml").read_text()) for i in (1, 2)]
    assert [p["name"] for p in parts] == ["rl_case1", "rl_case2"] and parts[0]["rl"] == parts[1]["rl"]
    assert parts[0]["sim"]["duration"] == 1.0 and parts[1]["seed"] == 5
    ships = {int(r.split(",")[1]) for r in (out / "episodes.csv").read_text().splitlines()[1:]}
    assert ships == {0, 1, 2, 3}
    # the one policy under each part's case and TDC (the [rl] options come from config.toml's first part)
    for i in (1, 2):
        ev = tmp_path / f"eval{i}"
        rc, _, err = run_cli(["simulate", str(out / f"policy_part{i}.toml"), "--out", str(ev), "--batch", "2",
                              "--set", "sim.duration=0.2", "--no-progress"], capsys)
        assert rc == 0, err
        m = json.loads((ev / "metrics.json").read_text())
        assert m["n_diverged"] == 0 and np.isfinite(m["aggregate"]["rmse_x_all"]["mean"])
    # resume from a checkpoint, and the saved mixed config.toml reruns as a learning config
    out2 = tmp_path / "resumed"
    rc, stdout, err = run_cli(["rl", "train", str(out / "config.toml"), "--steps", "128", "--envs", "4",
                               "--out", str(out2), "--resume", str(out / "checkpoints" / "rl_model_256_steps.zip"),
                               *common], capsys)
    assert rc == 0, err
    assert "512 steps on 4 ship(s)" in stdout    # 256 + one more rollout of 64 x 4


@pytest.mark.parametrize("make, field", [
    (lambda d: mixed_file(d, [LEARN / "rl_case1.toml", d / "nope.toml"]), "rl.mix[1]: "),
    (lambda d: mixed_file(d, [LEARN / "rl_case1.toml"]), "rl.mix: expected a list of two or more"),
    (lambda d: mixed_file(d, [LEARN / "rl_case1.toml", d / "other.toml"]), "rl.mix: the parts' [rl] tables differ"),
    (lambda d: mixed_file(d, [LEARN / "rl_case1.toml", LEARN / "rl_case2.toml"], extra="[sim]\nduration = 1\n"),
     "holds only name, description, seed, rl; found 'sim'"),
    (lambda d: mixed_file(d, [LEARN / "rl_case1.toml", d / "m.toml"], name="outer.toml"), "mixes do not nest"),
])
def test_mixed_bad_input_is_one_line_exit_2(tmp_path, capsys, make, field):
    (tmp_path / "other.toml").write_text(f'base = "{LEARN / "rl_case2.toml"}"\n[rl.env]\ngain = "mbar"\n')
    mixed_file(tmp_path, [LEARN / "rl_case1.toml", LEARN / "rl_case2.toml"])     # m.toml, for the nest row
    cfg = make(tmp_path)
    out = tmp_path / "out"
    rc, _, err = run_cli(["rl", "train", str(cfg), "--out", str(out), "--steps", "8"], capsys)
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("acship rl: error: ") and field in err, err
    assert "Traceback" not in err and not out.exists()


def test_mixed_odd_ship_count_is_refused(tmp_path, capsys):
    cfg = mixed_file(tmp_path, [LEARN / "rl_case1.toml", LEARN / "rl_case2.toml"])
    rc, _, err = run_cli(["rl", "train", str(cfg), "--out", str(tmp_path / "o"), "--envs", "3"], capsys)
    assert rc == 2 and "rl.ppo.n_envs: 3 ships do not split evenly over the 2 parts" in err and err.count("\n") == 1


def test_committed_mixed_configs_name_the_case_files():
    for name, parts in (("rl_mixed.toml", ["rl_case1.toml", "rl_case2.toml"]),
                        ("rl_mixed_best.toml", ["rl_best_case1.toml", "rl_best_case2.toml"])):
        raw = tomllib.loads((LEARN / name).read_text())
        assert raw["rl"] == {"mix": parts} and all((LEARN / p).is_file() for p in parts)
