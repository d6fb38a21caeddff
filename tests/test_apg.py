"""APG: gradients through the plant against finite differences, training that improves, the trained policy
as controller.kind = 'apg' (simulate, sweep, leaderboard), resume, and bad input (docs/APG.md)."""

from __future__ import annotations

import copy
import csv
import json
import tomllib
from pathlib import Path

import pytest
import torch

from acship.apg.gradients import truncated_cost
from acship.apg.network import build_policy, policy_state, to_bytes
from acship.apg.train import load_training_config, train
from acship.cli import main
from acship.config import load_config
from acship.engine.runner import simulate

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "research" / "configs" / "case1_tdc.toml"

TINY = """
base = "{base}"
name = "apg_tiny"
[sim]
duration = {duration}
[initial]
offset = [0.2, -0.15, 0.1]
[disturbance]
stochastic_windows = [[0.0, 10.0]]
stochastic_delta = [[0.3, 0.3, 0.3]]
deterministic_windows = [[0.0, 10.0]]
[apg]
iterations = {iterations}
ships = {ships}
horizon = {horizon}
lr = {lr}
hidden = [8]
critic_hidden = [8]
critic_iterations = 4
output_init = {output_init}
[apg.env]
action_scale = 5.0
"""


def tiny_config(folder: Path, duration=0.4, iterations=2, ships=2, horizon=10, lr=1e-3, output_init=0.0,
                name="tiny.toml") -> Path:
    """A training config on case 1 (eq. 53 and the Wiener part on from t = 0, an initial offset)."""
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_text(TINY.format(base=CASE1.as_posix(), duration=duration, iterations=iterations, ships=ships,
                             horizon=horizon, lr=lr, output_init=output_init))
    return p


def write_policy(path: Path, cfg_path: Path, output_init: float, **env) -> Path:
    """A policy file of the config's network at its initial weights (``output_init`` scales the last layer)."""
    cfg, st = load_training_config(cfg_path)
    opts = {**st.env.to_dict(), **env}
    from acship.rl.options import EnvOptions

    n = EnvOptions.from_dict(opts).obs_dim
    net = build_policy(n, st.hidden, 0, output_init)
    path.write_bytes(to_bytes(policy_state(net, st.hidden, opts, "", 0)))
    return path


# ---------------------------------------------------------------------------- gradients
@pytest.mark.parametrize("layer", ["W0", "W1"])
def test_gradient_matches_central_differences(tmp_path, layer):
    """dJ/dw of a 20-step episode (TDE, RK4, eq. 53, noise, body-frame observation) by autograd equals
    (J(w + eps) - J(w - eps)) / (2 eps) to 1e-6 relative, float64."""
    cfg, st = load_training_config(tiny_config(tmp_path, output_init=0.5))
    policy = build_policy(st.env.obs_dim, st.hidden, 0, 0.5)
    J = truncated_cost(cfg, st, policy, cfg.steps)
    J.backward()
    idx = dict(policy.named_parameters())
    w = idx[{"W0": "weights.0", "W1": "weights.1"}[layer]]
    i, j = 1, 2
    g = float(w.grad[i, j])
    eps = 1e-6
    vals = []
    for s in (1.0, -1.0):
        p2 = copy.deepcopy(policy)
        with torch.no_grad():
            dict(p2.named_parameters())[{"W0": "weights.0", "W1": "weights.1"}[layer]][i, j] += s * eps
            vals.append(float(truncated_cost(cfg, st, p2, cfg.steps)))
    fd = (vals[0] - vals[1]) / (2 * eps)
    assert abs(g) > 1e-8, g                                  # a gradient that is there to compare
    assert abs(g - fd) <= 1e-6 * abs(fd), (g, fd)


def test_trained_policy_beats_its_start(tmp_path):
    """A few iterations on a 1 s task lower the held-out cost (episode 1000, not trained on) below the
    initial policy's (the TDC itself: output_init = 0)."""
    path = tiny_config(tmp_path, duration=1.0, iterations=6, ships=4, horizon=25, lr=1e-2)
    s = train(path, tmp_path / "out")
    cfg, st = load_training_config(path)
    start = build_policy(st.env.obs_dim, st.hidden, cfg.seed, st.output_init)
    from acship.apg.network import policy_from_state, read_policy_file

    trained = policy_from_state(read_policy_file(tmp_path / "out" / "policy.pt"))
    with torch.no_grad():
        j0 = float(truncated_cost(cfg, st, start, cfg.steps, episode=1000))
        j1 = float(truncated_cost(cfg, st, trained, cfg.steps, episode=1000))
    assert j1 < 0.95 * j0, (j0, j1)
    assert s["iterations"] == 6 and s["ship_steps"] == 6 * 4 * 50
    hist = json.loads((tmp_path / "out" / "history.json").read_text())
    assert [h["iteration"] for h in hist] == list(range(6))
    assert any((tmp_path / "out" / "tensorboard").glob("events.out.tfevents.*"))


# ---------------------------------------------------------------------------- the controller
def test_zero_policy_is_the_tdc_and_simulate_runs_it(tmp_path):
    """At a = 0 (output weights 0) the residual policy's input is u_TDC: the run equals controller.kind =
    'tdc' exactly, ship by ship (eq. 23 with u_AC = 0; D16 `applied` = `own` when U = u_TDC)."""
    cfg_path = tiny_config(tmp_path, duration=1.0)
    write_policy(tmp_path / "zero.pt", cfg_path, 0.0)
    over = ["sim.duration=1.0", "disturbance.stochastic_windows=[[0.0, 1.0]]",
            "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]", 'engine="eager"']
    tdc = simulate(load_config(CASE1, over, batch=3))
    pol_toml = tmp_path / "policy.toml"
    pol_toml.write_text(f'base = "{CASE1.as_posix()}"\n[controller]\nkind = "apg"\n'
                        'params = {checkpoint = "zero.pt"}\n')     # relative to the file
    r = main(["simulate", str(pol_toml), "--out", str(tmp_path / "run"), "--batch", "3", "-q", *sum(
        (["--set", o] for o in over), [])])
    assert r == 0
    from acship.io.saved import load_run

    run = load_run(tmp_path / "run")
    assert (run.arrays["eta"] == tdc.arrays["eta"]).all()
    assert run.arrays["action"].shape[1] == 3 and float(abs(run.arrays["action"]).max()) == 0.0


def test_nonzero_policy_changes_the_input_by_its_residual(tmp_path):
    """U - u_TDC = Mbar^-1 action_scale a (eq. 23, D17) at every recorded step, and the run differs from TDC."""
    cfg_path = tiny_config(tmp_path, duration=1.0)
    write_policy(tmp_path / "p.pt", cfg_path, 1.0)
    cfg = load_config(CASE1, ['controller.kind="apg"', f'controller.params={{checkpoint="{tmp_path / "p.pt"}"}}',
                              "sim.duration=1.0", "controller.mbar=[2.0, 2.0, 4.0]"], batch=2)
    r = simulate(cfg)
    res = r.arrays["U"] - r.arrays["u_tdc"]
    want = r.arrays["action"] * 5.0 / torch.tensor([2.0, 2.0, 4.0]).numpy()
    assert abs(res - want).max() < 1e-12 and abs(res).max() > 1e-3


def test_a_sweep_runs_the_policy(tmp_path):
    """A sweep over the TDC gains under a fixed APG policy (controller.kind = 'apg' in [set])."""
    from acship.sweeps import sweep as sw

    write_policy(tmp_path / "p.pt", tiny_config(tmp_path), 1.0)
    (tmp_path / "sweep.toml").write_text(f"""
name = "apg_sweep"
base = "{CASE1.as_posix()}"
ships = 2
metrics = ["rmse_x_all", "effort_all"]
[set]
"sim.duration" = 0.5
"controller.kind" = "apg"
"controller.params" = {{checkpoint = "{(tmp_path / 'p.pt').as_posix()}"}}
[grid]
controller.kp = [1.0, 3.0]
""")
    res = sw.run_sweep(sw.load_sweep(tmp_path / "sweep.toml"), tmp_path / "out")
    assert res["ran"] == 2 and res["failed"] == 0
    with open(tmp_path / "out" / "results.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["metric"] == "rmse_x_all"]
    assert len(rows) == 2 and rows[0]["mean"] != rows[1]["mean"]


def test_the_leaderboard_builds_an_apg_entry(tmp_path):
    """An [[entry]] of kind 'apg' with its checkpoint in `set` builds and runs on a scenario."""
    from acship.leaderboard.board import build_config
    from acship.leaderboard.spec import Entry, load_scenario

    write_policy(tmp_path / "p.pt", tiny_config(tmp_path), 1.0)
    entry = Entry("apg-test", "apg", [f'controller.params={{checkpoint="{(tmp_path / "p.pt").as_posix()}"}}',
                                      "sim.duration=0.5"])
    cfg, tuned = build_config(load_scenario("case1", ROOT / "research" / "leaderboard" / "scenarios"), entry, 2)
    assert tuned == "untuned" and cfg.controller.kind == "apg"
    assert simulate(cfg).per_ship["rmse_x_all"].shape == (2,)


# ---------------------------------------------------------------------------- resume
def test_resume_is_bit_identical(tmp_path):
    """2 iterations, then --resume to 3, give the weights, Adam states and history of 3 in one go."""
    path = tiny_config(tmp_path, duration=0.4, ships=2, horizon=10)
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["apg", "train", str(path), "--out", str(a), "--iterations", "3", "-q"]) == 0
    assert main(["apg", "train", str(path), "--out", str(b), "--iterations", "2", "-q"]) == 0
    assert main(["apg", "train", str(path), "--out", str(b), "--iterations", "3", "--resume", "-q"]) == 0
    sa = torch.load(a / "checkpoints" / "iter_0002.pt", weights_only=True)
    sb = torch.load(b / "checkpoints" / "iter_0002.pt", weights_only=True)
    for net in ("policy", "critic"):
        for k in sa[net]:
            assert torch.equal(sa[net][k], sb[net][k]), (net, k)
    for k, v in sa["opt_policy"]["state"].items():
        assert torch.equal(v["exp_avg_sq"], sb["opt_policy"]["state"][k]["exp_avg_sq"])
    drop = lambda h: [{k: v for k, v in r.items() if k != "wall_s"} for r in h]  # noqa: E731
    assert drop(json.loads((a / "history.json").read_text())) == drop(json.loads((b / "history.json").read_text()))
    pa = torch.load(a / "policy.pt", weights_only=True)["weights"]
    pb = torch.load(b / "policy.pt", weights_only=True)["weights"]
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    # another config is refused, naming the folder; the run stays as it was
    before = (b / "policy.pt").read_bytes()
    assert main(["apg", "train", str(path), "--out", str(b), "--iterations", "4", "--resume",
                 "--set", "apg.lr=0.5", "-q"]) == 2
    assert (b / "policy.pt").read_bytes() == before


def test_resume_accepts_a_checkpoint_written_before_a_schema_key_with_its_default(tmp_path):
    """A checkpoint whose saved config lacks a key the schema has since gained (disturbance.frame_params, at its
    default) resumes: the saved config is compared as today's schema resolves it."""
    import tomli_w

    path = tiny_config(tmp_path, duration=0.4, ships=2, horizon=10)
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["apg", "train", str(path), "--out", str(a), "--iterations", "2", "-q"]) == 0
    assert main(["apg", "train", str(path), "--out", str(b), "--iterations", "1", "-q"]) == 0
    p = b / "checkpoints" / "iter_0000.pt"
    st = torch.load(p, weights_only=True)
    data = tomllib.loads(st["config_toml"])
    data["disturbance"].pop("frame_params")
    st["config_toml"] = tomli_w.dumps(data)
    torch.save(st, p)
    assert main(["apg", "train", str(path), "--out", str(b), "--iterations", "2", "--resume", "-q"]) == 0
    pa = torch.load(a / "policy.pt", weights_only=True)["weights"]
    pb = torch.load(b / "policy.pt", weights_only=True)["weights"]
    assert all(torch.equal(pa[k], pb[k]) for k in pa)


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("over,match", [
    ("apg.horizon=0", "apg.horizon: 0 is out of range"),
    ("apg.horizon=21", "apg.horizon: 21 is not allowed; allowed 1 <= horizon <= 20"),
    ("apg.hidden=[0]", "apg.hidden"),
    ("apg.env.mode='both'", "apg.env.mode"),
    ("apg.nope=1", "unknown key 'apg.nope'"),
    ("controller.kind='pid'", "controller.kind: 'pid'; an APG policy is trained on the base law 'tdc'"),
])
def test_bad_training_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, over, match):
    path = tiny_config(tmp_path, duration=0.4)
    out = tmp_path / "out"
    assert main(["apg", "train", str(path), "--out", str(out), "--set", over]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_a_checkpoint_of_another_observation_size_is_refused(tmp_path, capsys):
    """A policy trained with u_TDC in its observation (17 inputs) under a config without it (14): one line
    naming controller.params.checkpoint and the file, exit 2, nothing written."""
    write_policy(tmp_path / "p.pt", tiny_config(tmp_path), 1.0)
    (tmp_path / "bad.txt").write_text("not a policy")
    cases = [("{checkpoint = 'p.pt', include_u_tdc = false}", "takes observations of size 17, this config's "
              "observation has size 14"),
             ("{checkpoint = 'bad.txt'}", "is not an APG policy file"),
             ("{checkpoint = 'missing.pt'}", "does not exist"),
             ("{}", "needs the path of a policy file")]
    for params, match in cases:
        cfg = tmp_path / "pol.toml"
        cfg.write_text(f'base = "{CASE1.as_posix()}"\n[controller]\nkind = "apg"\nparams = {params}\n')
        out = tmp_path / "run"
        assert main(["simulate", str(cfg), "--out", str(out), "-q"]) == 2
        err = capsys.readouterr().err.strip()
        assert "controller.params" in err and match in err and len(err.splitlines()) == 1, err
        assert not out.exists()


def test_a_ship_is_the_same_alone_or_in_a_batch(tmp_path):
    """Ship 0 of a batch of 3 equals a one-ship run, bit for bit (batch-invariant layers, per-ship noise)."""
    write_policy(tmp_path / "p.pt", tiny_config(tmp_path), 1.0)
    over = ['controller.kind="apg"', f'controller.params={{checkpoint="{(tmp_path / "p.pt").as_posix()}"}}',
            "sim.duration=0.5", "disturbance.stochastic_windows=[[0.0, 1.0]]",
            "disturbance.stochastic_delta=[[0.3, 0.3, 0.3]]"]
    one = simulate(load_config(CASE1, over, batch=1)).arrays["eta"][:, 0]
    three = simulate(load_config(CASE1, over, batch=3)).arrays["eta"][:, 0]
    assert (one == three).all()


def test_gradients_command_writes_the_norms_and_refuses_a_bad_horizon(tmp_path, capsys):
    """acship apg gradients: one row per H with a finite, non-zero norm; H = 0 or H > T is one line, exit 2."""
    path = tiny_config(tmp_path, duration=0.4, output_init=1.0)
    out = tmp_path / "g.json"
    assert main(["apg", "gradients", str(path), "--horizons", "5,20", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["horizon"] for r in rows] == [5, 20] and all(0 < r["grad_norm"] < float("inf") for r in rows)
    capsys.readouterr()
    for bad in ("0", "21"):
        assert main(["apg", "gradients", str(path), "--horizons", bad, "--out", str(tmp_path / "x.json")]) == 2
        err = capsys.readouterr().err.strip()
        assert "apg.horizon" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "x.json").exists()


def test_direct_mode_input_is_the_scaled_action(tmp_path):
    """mode = 'direct': U = action_scale_direct a (D4), no TDC term; a training iteration runs in that mode."""
    path = tiny_config(tmp_path, duration=0.4, output_init=1.0)
    write_policy(tmp_path / "d.pt", path, 1.0, mode="direct", action_scale_direct=20.0)
    cfg = load_config(CASE1, ['controller.kind="apg"', f'controller.params={{checkpoint="{tmp_path / "d.pt"}"}}',
                              "sim.duration=0.4"], batch=2)
    r = simulate(cfg)
    assert abs(r.arrays["U"] - 20.0 * r.arrays["action"]).max() < 1e-12
    assert main(["apg", "train", str(path), "--out", str(tmp_path / "out"), "--iterations", "1",
                 "--set", "apg.env.mode='direct'", "-q"]) == 0
    assert torch.load(tmp_path / "out" / "policy.pt", weights_only=True)["env"]["mode"] == "direct"
