"""acship train / evaluate (issue 3, item 7): checkpoints, save/load, determinism."""

import numpy as np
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
    # ... and final.pt has its .npz twin too (issue 12, item 7), loadable by evaluate --weights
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
