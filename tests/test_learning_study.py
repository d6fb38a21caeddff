"""research/learning (study 4): the 4d critic target plugin does what its docstring says."""

from pathlib import Path

import torch

from acship.config.plugins import load_plugin
from acship.learning.rules import CRITIC_TARGETS

PLUGIN = Path(__file__).resolve().parent.parent / "research" / "learning" / "tracking_target.py"


def test_tracking_target_drops_the_input_cost():
    load_plugin(str(PLUGIN))
    cls = CRITIC_TARGETS.get("hdp-tracking")
    g = torch.Generator().manual_seed(0)
    q = torch.randn(5, 12, generator=g, dtype=torch.float64)
    u = torch.randn(5, 3, generator=g, dtype=torch.float64)
    u[0] = 0.0
    c = torch.cat([q, u], -1)
    w = 0.1
    r = w * ((q * q).sum(-1) + (u * u).sum(-1))   # D22

    def critic(x):
        return x[:, :1] * 0.0 + 0.5

    t = cls(0.92)
    t.prepare(critic, c, c, r, None)
    assert torch.allclose(t.target, 0.92 * 0.5 + w * (q * q).sum(-1))   # zeta J + w ||q||^2
    assert torch.allclose(t.error(critic), t.target - 0.5)


# ------------------------------------------------------------------ the committed study is consistent
LEARN = PLUGIN.parent


def _toml(name):
    import tomllib

    return tomllib.loads((LEARN / name).read_text())


def test_grids_are_the_same_on_both_cases_and_the_choices_lie_inside():
    g1, g2 = _toml("a_tdc_grid_case1.toml"), _toml("a_tdc_grid_case2.toml")
    assert g1["grid"]["controller.kp"] == g2["grid"]["controller.kp"]
    assert g1["grid"]["controller.kd"] == g2["grid"]["controller.kd"]
    assert g1["grid"]["mbar_f"]["values"] == g2["grid"]["mbar_f"]["values"]
    assert g1["grid"]["mbar_f"]["times"] == [1.0, 1.0, 1.0] and g2["grid"]["mbar_f"]["times"] == [0.5, 0.4, 0.6]
    for case, g in ((1, g1), (2, g2)):
        best, rl = _toml(f"best_tdc_case{case}.toml"), _toml(f"rl_best_case{case}.toml")
        assert rl["base"] == f"rl_case{case}.toml"
        for k in ("kp", "kd", "mbar"):            # the RL 'best' residuals train on 4a's gains
            assert rl["controller"][k] == best["controller"][k], (case, k)
        kp, kd = best["controller"]["kp"][0], best["controller"]["kd"][0]
        f = best["controller"]["mbar"][0] / g["grid"]["mbar_f"]["times"][0]
        for values, x in ((g["grid"]["controller.kp"], kp), (g["grid"]["controller.kd"], kd),
                          (g["grid"]["mbar_f"]["values"], f)):
            assert min(values) < x < max(values), (case, x, values)   # not on the grid's edge


def test_drivers_cover_the_full_matrix_at_the_committed_sizes():
    c = (LEARN / "c_train_rl.sh").read_text()
    assert "for a in ppo sac; do for t in best paper direct; do for c in 1 2 mixed" in c
    assert "PPO_STEPS=${PPO_STEPS:-100000}" in c and "SAC_STEPS=${SAC_STEPS:-40000}" in c
    b = (LEARN / "b_train_actdc.sh").read_text()
    assert "for c in 1 2; do for t in own applied; do for g in inverse mbar" in b and "EPISODES:-20" in b
    assert "--batch 32 --seed 0" in b
    run_all = (LEARN / "run_all.sh").read_text()
    for part in ("a_tdc_grid_case$c.toml", "tune_tdc.py", "b_train_actdc.sh", "c_train_rl.sh",
                 "evaluate.py rl", "evaluate.py tdc b d", "analyse.py"):
        assert part in run_all, part
    for case in (1, 2):
        sac = _toml(f"rl_case{case}.toml")["rl"]["sac"]
        assert sac["n_envs"] == 8 and sac["n_timesteps"] == 40000   # the documented deviation (README, 4c)
    for name, parts in (("rl_mixed.toml", ["rl_case1.toml", "rl_case2.toml"]),
                        ("rl_mixed_best.toml", ["rl_best_case1.toml", "rl_best_case2.toml"])):
        assert _toml(name)["rl"] == {"mix": parts}


def test_evaluation_protocol_is_the_stated_one():
    import importlib.util

    spec = importlib.util.spec_from_file_location("evaluate", LEARN / "evaluate.py")
    ev = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ev)
    assert (ev.SEED, ev.SHIPS) == (1000, 32) and set(ev.CONDITIONS) == {"case1", "case2", "case1-shifted",
                                                                        "case2-shifted"}
    assert ev.SHIFT == ["disturbance.delta_scale=2", "disturbance.deterministic_scale=2", "plant.inertia_scale=1.2"]
