"""The learner's torch.optim + hook path against the hand-written step it replaced,
bit for bit, on every combination of layer rule x step rules x renorm x actor gradient x target;
and the checkpoint round trip through optimizer.state_dict()."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from acship.config import LearnerConfig, load_config
from acship.engine.runner import Simulation
from acship.learning.hdp import HDPLearner
from acship.learning.optim import PerShipOptimizer, ShipMask
from acship.learning.rules import renormalize_
from acship.training.episodes import controller_from_checkpoint, load_checkpoint, save_checkpoint

F64 = torch.float64


class HandWrittenLearner(HDPLearner):
    """The generic learner's inner loop as main had it before the optimizer: autograd.grad, then
    p.add_ of the step rule's deltas, renormalisation inline, the rate a (B,) tensor."""

    def _loop(self, error_fn, net, cap, tol):
        params = self.critic_params if net == "critic" else self.actor_params
        rule = self.critic_step if net == "critic" else self.actor_step
        rho = torch.full((self.B,), self.rates(), dtype=self.dtype, device=self.device)
        active = torch.ones(self.B, dtype=torch.bool)
        n = torch.zeros(self.B, dtype=torch.long)
        e0 = None
        for _ in range(cap):
            with torch.enable_grad():
                e = error_fn()
            ed = e.detach()
            if e0 is None:
                e0 = ed
            active = active & (0.5 * ed * ed > tol)
            if self.early_exit and not bool(active.any()):
                break
            grads = torch.autograd.grad(e.sum(), params)
            with torch.no_grad():
                for p, d in zip(params, rule.deltas(ed, grads, rho, active)):
                    p.add_(d)
                if self.lc.weight_renorm:
                    renormalize_(params, self.lc.renorm_threshold, active)
            n = n + active.long()
        if e0 is None:
            with torch.no_grad():
                e0 = error_fn()
        return n, e0


COMBOS = list(itertools.product(("paper", "backprop"), ("nlms", "plain"), ("plain", "nlms"), (False, True),
                                ("exact", "eq47-literal"), ("hdp", "direct-hdp")))


@pytest.mark.parametrize("rule,cstep,astep,renorm,grad,target", COMBOS)
def test_optimizer_path_equals_the_hand_written_step_bit_for_bit(rule, cstep, astep, renorm, grad, target):
    lc = LearnerConfig(rule=rule, critic_step=cstep, actor_step=astep, weight_renorm=renorm, actor_gradient=grad,
                       critic_target=target, implementation="generic", n_c=8, n_a=6, renorm_threshold=0.3,
                       init_range=0.6, early_exit="never")
    a, b = HDPLearner(lc, 3, 7, F64, "cpu"), HandWrittenLearner(lc, 3, 7, F64, "cpu")
    gen = torch.Generator().manual_seed(3)
    for k in range(6):  # includes k = 5, where D28 first lowers the rate
        q = torch.randn(3, 12, generator=gen, dtype=F64)
        ua, sa = a.step(q)
        ub, sb = b.step(q)
        assert torch.equal(ua, ub), k
        for key in ("J", "e_c", "e_a", "n_critic_steps", "n_actor_steps"):
            assert torch.equal(sa[key], sb[key]), (k, key)
    for name, wa in a.export().items():
        np.testing.assert_array_equal(wa, b.export()[name], err_msg=name)
    assert a.k_global == b.k_global == 6


def test_hooks_and_optimizer_are_what_steps_the_weights():
    """The design card's shape: a torch.optim.Optimizer per network, a gradient hook per
    trainable parameter masking stopped ships, the D28 rate in param_groups."""
    lc = LearnerConfig(implementation="generic", rule="backprop", weight_renorm=True)
    ln = HDPLearner(lc, 2, 0, F64, "cpu")
    assert set(ln.optimizers) == {"critic", "actor"}
    assert all(isinstance(o, torch.optim.Optimizer) and isinstance(o, PerShipOptimizer) for o in ln.optimizers.values())
    assert all(isinstance(m, ShipMask) and len(m.handles) == 2 for m in ln.masks.values())
    assert len(ln.optimizers["critic"]._optimizer_step_post_hooks) == 1  # D25 weight_renorm
    ln.k_global = 12                                                      # D28: 0.2 - 0.01 * 2
    assert ln.optimizers["actor"].param_groups[0]["lr"] == 0.2 - 0.01 * 2  # the D28 expression itself
    # the paper's rule freezes the input layers with requires_grad_(False): they reach no optimizer
    paper = HDPLearner(LearnerConfig(implementation="generic"), 2, 0, F64, "cpu")
    stepped = [p for o in paper.optimizers.values() for g in o.param_groups for p in g["params"]]
    assert [tuple(p.shape) for p in stepped] == [(2, 12, 1), (2, 10, 3)]
    assert not paper.actor.W1.requires_grad and not paper.critic.W1.requires_grad


def test_mask_hook_zeroes_a_stopped_ship_even_with_a_nan_gradient():
    w = torch.nn.Parameter(torch.ones(2, 3, 1, dtype=F64))
    mask = ShipMask([w])
    mask.active = torch.tensor([True, False])
    loss = (w[:, :, 0] * torch.tensor([[1.0, 2.0, 3.0], [float("nan")] * 3], dtype=F64)).sum()
    loss.backward()
    assert w.grad[0, :, 0].tolist() == [1.0, 2.0, 3.0] and w.grad[1].eq(0).all()


@pytest.mark.slow
@pytest.mark.parametrize("impl", ["generic", "fast"])
def test_checkpoint_round_trip_continues_bit_identically(tmp_path, impl):
    """2 episodes, save, load, 1 more == 3 episodes in one go; the D28 rate comes back from the
    optimizer state (the saved k_global is removed from the checkpoint to prove it)."""
    cfg = load_config("research/configs/case1_actdc.toml",
                      ["sim.duration=1.2", f'controller.learner.implementation="{impl}"'], batch=2, seed=4)
    ctrl = Simulation(cfg).controller
    results = [Simulation(cfg, controller=ctrl, episode=ep).run() for ep in range(3)]

    ctrl2 = Simulation(cfg).controller
    for ep in range(2):
        Simulation(cfg, controller=ctrl2, episode=ep).run()
    save_checkpoint(tmp_path / "ck.pt", cfg, ctrl2, 1, {})
    state = load_checkpoint(tmp_path / "ck.pt")
    assert state["optimizer"]["critic"]["param_groups"][0]["k"] == 2 * cfg.steps
    del state["k_global"]
    resumed = controller_from_checkpoint(cfg, state, frozen=False)
    assert resumed.learner.k_global == 2 * cfg.steps
    r3 = Simulation(cfg, controller=resumed, episode=2).run()
    for name, arr in results[2].arrays.items():
        np.testing.assert_array_equal(arr, r3.arrays[name], err_msg=name)


@pytest.mark.xdist_group("generic_30s")  # one worker computes the shared generic episodes (conftest)
@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_closed_form_solver_equals_the_optimizer_path_over_a_full_episode(case):
    """The registered fast solver against the torch.optim path: 30 s, 3 ships, 1e-10 (float64)."""
    from conftest import full_episode

    f, g = full_episode(case, "fast"), full_episode(case, "generic")
    assert f.extra["learner_implementation"] == "fast" and g.extra["learner_implementation"] == "generic"
    for name in ("eta", "nu", "U", "u_ac", "J", "e_c", "e_a", "W_a2_t", "W_c2_t"):
        np.testing.assert_allclose(f.arrays[name], g.arrays[name], rtol=0, atol=1e-10, err_msg=name)
    np.testing.assert_array_equal(f.arrays["n_critic_steps"], g.arrays["n_critic_steps"])
