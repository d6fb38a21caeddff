"""A custom learner step rule as a plugin: the plain D25 step with its gradient norm clipped.

    delta_theta = -rho e grad(e) / max(1, ||grad(e)||)     (per ship, over the network's matrices)

It plugs in where `plain` and `nlms` do (controller.learner.actor_step / critic_step); the
closed-form fast path does not know it, so `implementation = "auto"` takes the torch.optim path.
Run it:  acship simulate research/configs/case1_actdc.toml --plugin examples/clipped_step.py \\
             --set controller.learner.actor_step=clipped --out runs/clipped
"""

import torch

import acship
from acship.learning.rules import grad_sq_norm


@acship.register_step_rule("clipped")
class ClippedStep(acship.StepRule):
    def scale(self, e, grads):
        return 1.0 / torch.clamp(grad_sq_norm(grads).sqrt(), min=1.0)
