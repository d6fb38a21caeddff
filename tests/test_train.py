"""acship train / evaluate: checkpoints, save/load, determinism."""

import numpy as np
import pytest
import torch

from acship.cli import main
from acship.cli.train import controller_from_checkpoint, load_checkpoint
from acship.config import load_config

CFG = "research/configs/case1_actdc.toml"
SHORT = ["--set", "sim.duration=0.3", "--batch", "2", "--no-progress"]


def _train(tmp_path, name):
    out = tmp_path / name
    assert main(["train", CFG, "--episodes", "2", "--out", str(out), *SHORT]) == 0
    return out


def test_train_twice_is_bit_identical_and_weights_only_loadable(tmp_path):
    a, b = _train(tmp_path, "a"), _train(tmp_path, "b")
    for ep in ("episode_0000.pt", "episode_0001.pt"):
        sa = torch.load(a / "checkpoints" / ep, weights_only=True)
        sb = torch.load(b / "checkpoints" / ep, weights_only=True)
        assert set(sa["weights"]) == {"W_a1", "W_a2", "W_c1", "W_c2"}
        for k in sa["weights"]:
            assert torch.equal(sa["weights"][k], sb["weights"][k])
        assert sa["k_global"] == sb["k_global"]
    # 0.3 s = 15 control steps per episode; the D28 counter is carried: 30 after two episodes
    final = torch.load(a / "checkpoints" / "final.pt", weights_only=True)
    assert final["k_global"] == 30
    # weights are carried: episode 1 ends elsewhere than episode 0
    e0 = torch.load(a / "checkpoints" / "episode_0000.pt", weights_only=True)["weights"]["W_a2"]
    assert not torch.equal(e0, final["weights"]["W_a2"])
    # the npz twin holds the same numbers
    with np.load(a / "checkpoints" / "episode_0001.npz") as z:
        np.testing.assert_array_equal(z["W_c2"], final["weights"]["W_c2"].numpy())
    # ... and final.pt has its .npz twin too, loadable by evaluate --weights
    assert load_checkpoint(a / "checkpoints" / "final.npz")["k_global"] == 30
    with np.load(a / "checkpoints" / "final.npz") as z:
        np.testing.assert_array_equal(z["W_a2"], final["weights"]["W_a2"].numpy())


def test_evaluate_frozen_reproduces_checkpoint_actions(tmp_path):
    out = _train(tmp_path, "t")
    ck = out / "checkpoints" / "final.pt"
    ev = tmp_path / "ev"
    assert main(["evaluate", CFG, "--weights", str(ck), "--frozen", "--out", str(ev), *SHORT]) == 0
    state = torch.torch.load(ck, weights_only=True)
    with np.load(ev / "weights_final.npz") as z:  # frozen: nothing moved
        for k, v in state["weights"].items():
            np.testing.assert_array_equal(z[k], v.numpy())
    # same actions on the same inputs: u_AC = sigma(W_a2^T sigma(W_a1^T q)) from the checkpoint, in numpy
    cfg = load_config(CFG, ["sim.duration=0.3"], batch=2)
    ctrl = controller_from_checkpoint(cfg, load_checkpoint(ck), frozen=True)
    q = torch.linspace(-1, 1, 24, dtype=torch.float64).reshape(2, 12)
    u, _ = ctrl.learner.step(q)
    W1, W2 = state["weights"]["W_a1"].numpy(), state["weights"]["W_a2"].numpy()
    sig = lambda z: (1 - np.exp(-z)) / (1 + np.exp(-z))  # noqa: E731  eq. 31
    expect = np.stack([sig(sig(q[b].numpy() @ W1[b]) @ W2[b]) for b in range(2)])
    np.testing.assert_allclose(u.numpy(), expect, rtol=0, atol=1e-14)


def test_evaluate_rejects_tdc_and_missing_checkpoint(tmp_path, capsys):
    assert main(["evaluate", "research/configs/case1_tdc.toml", "--weights", "nope.pt", "--out",
                 str(tmp_path / "x")]) == 2
    assert "controller.kind" in capsys.readouterr().err
    assert main(["evaluate", CFG, "--weights", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "y")]) == 2
    assert "does not exist" in capsys.readouterr().err


def _episodes(out):
    import json

    return json.loads((out / "episodes.json").read_text())


@pytest.mark.slow
def test_train_and_evaluate_on_the_fused_kernel_equal_the_eager_runner(tmp_path, monkeypatch):
    """Issue 13: `train` and `evaluate` run their episodes in the fused kernel where simulate would;
    the weights, the D28 counter and every episode's metrics equal the eager runner's (the closed-form
    `fast` learner stepping the controller itself) to 1e-10, under D16 own/applied x D17 inverse/mbar."""
    import acship.training.episodes as episodes

    calls = []
    real = episodes.run_fused
    monkeypatch.setattr(episodes, "run_fused", lambda *a, **k: calls.append(k["learning"]) or real(*a, **k))
    cfg2 = "research/configs/case2_actdc.toml"
    run = ["--set", "sim.duration=2", "--batch", "3", "--no-progress", "--episodes", "3"]
    for tde, gain in (("own", "inverse"), ("applied", "mbar")):
        opts = [*run, "--set", f"controller.tde_recursion={tde}", "--set", f"controller.learner.gain={gain}"]
        outs = {}
        for impl in ("auto", "fast"):
            out = outs[impl] = tmp_path / f"{tde}-{gain}-{impl}"
            n = len(calls)
            assert main(["train", cfg2, "--out", str(out), *opts,
                         "--set", f"controller.learner.implementation={impl}"]) == 0
            assert len(calls) - n == (3 if impl == "auto" else 0)   # auto: every episode fused
        for ep in range(3):
            f = torch.load(outs["auto"] / "checkpoints" / f"episode_{ep:04d}.pt", weights_only=True)
            e = torch.load(outs["fast"] / "checkpoints" / f"episode_{ep:04d}.pt", weights_only=True)
            assert f["k_global"] == e["k_global"] == 100 * (ep + 1)   # 2 s = 100 control steps (D6)
            # the D28 schedule state lives in the optimizers' param groups: carried too
            for net in e["optimizer"]:
                assert f["optimizer"][net]["param_groups"][0]["k"] == e["optimizer"][net]["param_groups"][0]["k"]
            for k in e["weights"]:
                np.testing.assert_allclose(f["weights"][k].numpy(), e["weights"][k].numpy(), rtol=0, atol=1e-10)
        for hf, he in zip(_episodes(outs["auto"]), _episodes(outs["fast"]), strict=True):
            for k, v in he.items():
                if v is None:   # a NaN metric (the *_after window is past 2 s): NaN on both
                    assert hf[k] is None, k
                    continue
                assert abs(hf[k] - v) <= 1e-10 * max(1.0, abs(v)), (k, hf[k], v)
        # evaluate, frozen and still learning, from the trained checkpoint
        ck = outs["fast"] / "checkpoints" / "final.pt"
        for frozen in ([], ["--frozen"]):
            evs = {}
            for impl in ("auto", "fast"):
                evs[impl] = tmp_path / f"ev-{tde}-{gain}-{impl}-{bool(frozen)}"
                assert main(["evaluate", cfg2, "--weights", str(ck), "--out", str(evs[impl]), *frozen,
                             "--set", "sim.duration=2", "--batch", "3", "--no-progress",
                             "--set", f"controller.learner.implementation={impl}"]) == 0
            for name in ("weights_final.npz", "trajectory.npz"):
                if not (evs["fast"] / name).exists():
                    continue
                with np.load(evs["auto"] / name) as za, np.load(evs["fast"] / name) as zb:
                    for k in zb.files:
                        if zb[k].dtype.kind == "f":
                            np.testing.assert_allclose(za[k], zb[k], rtol=0, atol=1e-9, err_msg=f"{name}:{k}")
    assert calls.count(False) == 2 and calls.count(True) == 8   # 2 x 3 train episodes + 2 learning evaluations


def test_train_resume_on_the_fused_kernel_equals_the_uninterrupted_run(tmp_path):
    """2 episodes, then --resume to 3, equals 3 in one go, bit for bit, on the kernel's path (the
    controller's state goes back into the kernel from the checkpoint)."""
    run = [CFG, "--set", "sim.duration=1", "--batch", "2", "--no-progress"]
    assert main(["train", *run, "--episodes", "3", "--out", str(tmp_path / "ref")]) == 0
    assert main(["train", *run, "--episodes", "2", "--out", str(tmp_path / "out")]) == 0
    assert main(["train", *run, "--episodes", "3", "--out", str(tmp_path / "out"), "--resume"]) == 0
    a = torch.load(tmp_path / "out" / "checkpoints" / "final.pt", weights_only=True)
    b = torch.load(tmp_path / "ref" / "checkpoints" / "final.pt", weights_only=True)
    assert a["k_global"] == b["k_global"] == 150 and a["episode"] == b["episode"] == 2
    for k in b["weights"]:
        assert torch.equal(a["weights"][k], b["weights"][k]), k
    assert _episodes(tmp_path / "out") == _episodes(tmp_path / "ref")


def _rewrite_saved_config(folder, edit):
    """Apply ``edit`` to the raw config saved in every checkpoint of ``folder`` (as an older schema wrote it)."""
    import tomllib

    import tomli_w

    for p in sorted((folder / "checkpoints").glob("*.pt")):
        ck = torch.load(p, weights_only=True)
        data = tomllib.loads(ck["config_toml"])
        edit(data)
        ck["config_toml"] = tomli_w.dumps(data)
        torch.save(ck, p)


def test_resume_accepts_a_checkpoint_written_before_a_schema_key_with_its_default(tmp_path, capsys):
    """--resume compares the saved config as today's schema resolves it: a checkpoint whose config lacks a key
    the schema has since gained (here disturbance.frame_params, at its default) resumes and ends where the
    uninterrupted run ends; the same checkpoint with a changed value is still refused, naming the folder."""
    run = [CFG, *SHORT]
    assert main(["train", *run, "--episodes", "2", "--out", str(tmp_path / "ref")]) == 0
    out = tmp_path / "out"
    assert main(["train", *run, "--episodes", "1", "--out", str(out)]) == 0
    _rewrite_saved_config(out, lambda d: d["disturbance"].pop("frame_params"))
    assert main(["train", *run, "--episodes", "2", "--out", str(out), "--resume"]) == 0
    a = torch.load(out / "checkpoints" / "final.pt", weights_only=True)
    b = torch.load(tmp_path / "ref" / "checkpoints" / "final.pt", weights_only=True)
    for k in b["weights"]:
        assert torch.equal(a["weights"][k], b["weights"][k]), k

    other = tmp_path / "other"
    assert main(["train", *run, "--episodes", "1", "--out", str(other)]) == 0
    _rewrite_saved_config(other, lambda d: d["controller"].update(kp=[9.0, 9.0, 9.0]))
    capsys.readouterr()
    assert main(["train", *run, "--episodes", "2", "--out", str(other), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trained with another config" in err[0] and str(other) in err[0]
