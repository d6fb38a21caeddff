"""The paper's update rules as torch writes them: a per-ship optimizer, gradient hooks, a post-hook.

- :class:`PerShipOptimizer` (a ``torch.optim.Optimizer``) takes the D25 step of a
  registered :class:`~acship.learning.rules.StepRule`.  Its per-ship factor (nlms:
  1 / (eps + ||grad e||^2), the norm over *all* of one network's trainable matrices)
  couples the parameters of a network, so it lives in ``step``, not in a per-tensor hook.
  The error e (B,) is the step's argument: delta = -rho e grad(e) * factor (eq. 35-39, 47).
- :class:`ShipMask` puts a gradient hook (``Tensor.register_hook``) on every trainable
  parameter that zeroes the gradient of ships that have stopped their inner loop (D26)
  or diverged.  ``torch.where``, not a product: 0 x NaN is NaN for a diverged ship.
- D25 ``weight_renorm`` is an optimizer step post-hook (``register_step_post_hook``).
- The D28 learning rate lives in the param groups: ``group["lr"]`` is rho_k, and
  ``group["k"]`` the control-step counter it is computed from, so a checkpoint's
  ``optimizer.state_dict()`` carries the schedule (no hand-kept counter).

Freezing (the paper's frozen input layers, D21) stays ``requires_grad_(False)`` on the
module parameters, done by the layer rule; those tensors are never handed to an optimizer.
"""

from __future__ import annotations

import torch

from .rules import StepRule, learning_rate, renormalize_


class ShipMask:
    """The (B,) bool mask of ships still stepping, read by the gradient hooks of its parameters."""

    def __init__(self, params: list[torch.Tensor]):
        self.active: torch.Tensor | None = None
        self.handles = [p.register_hook(self._hook) for p in params]

    def _hook(self, grad: torch.Tensor) -> torch.Tensor:
        if self.active is None:
            return grad
        shape = (-1,) + (1,) * (grad.dim() - 1)
        return torch.where(self.active.view(shape), grad, torch.zeros((), dtype=grad.dtype, device=grad.device))

    def remove(self) -> None:
        """Remove the gradient hooks."""
        for h in self.handles:
            h.remove()


class PerShipOptimizer(torch.optim.Optimizer):
    """One D25 step for B ships at once: ``step(error=e, active=mask)`` after ``e.sum().backward()``.

    Every parameter is (B, ...) with ship b's weights in row b; the gradient of ``e.sum()`` is
    then, row by row, each ship's own grad(e_b).  ``lr`` is the D28 rate, ``k`` its counter.
    """

    def __init__(self, params, rule: StepRule, lr: float, k: int = 0):
        super().__init__(params, dict(lr=lr, k=k))
        self.rule = rule

    @torch.no_grad()
    def step(self, closure=None, *, error: torch.Tensor, active: torch.Tensor):
        """delta_theta = -rho e grad(e) * rule.scale(e, grads) for the active ships, 0 for the others."""
        for group in self.param_groups:
            ps = [p for p in group["params"] if p.grad is not None]
            if not ps:
                continue
            for p, d in zip(ps, self.rule.deltas(error, [p.grad for p in ps], group["lr"], active)):
                p.add_(d)
        return None


def add_renorm_hook(opt: PerShipOptimizer, threshold: float):
    """D25 weight_renorm after every step: a stepped matrix whose max |w| exceeds ``threshold``
    is divided by that max |w|, per ship and for the active ships only (Si and Wang 2001)."""
    def hook(optimizer, args, kwargs):
        params = [p for g in optimizer.param_groups for p in g["params"]]
        renormalize_(params, threshold, kwargs["active"])
    return opt.register_step_post_hook(hook)


class D28Schedule:
    """rho_k = max(floor, start - decrement * floor(k / every)) (D28), written into each
    optimizer's ``param_groups`` with the counter k that produced it."""

    def __init__(self, optimizers: list[PerShipOptimizer], start: float, decrement: float, every: int,
                 floor: float):
        self.optimizers = optimizers
        self.args = (start, decrement, every, floor)
        self._k = 0

    def rate(self, k: int) -> float:
        """rho at step ``k`` (D28)."""
        return learning_rate(k, *self.args)

    @property
    def k(self) -> int:
        """The current step of the schedule."""
        return self._k

    def set(self, k: int) -> None:
        """Put the schedule at control step k (a new counter or a loaded checkpoint's)."""
        self._k = int(k)
        for opt in self.optimizers:
            for g in opt.param_groups:
                g["k"] = int(k)
                g["lr"] = self.rate(int(k))

    def advance(self) -> None:
        """One learning control step done: k -> k + 1 (the rate of the next step)."""
        self.set(self.k + 1)
