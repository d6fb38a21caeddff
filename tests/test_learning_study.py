"""research/learning (issue 14, study 4): the 4d critic target plugin does what its docstring says."""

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
