"""Study 4d: an HDP critic on the tracking cost only (a plugin: one registered class).

The paper's critic (D23 `hdp`, eq. 29) learns J from r = g^T P g, g = [q; u_AC], P = 0.1 I (D22), and
the actor drives J toward O_d = 0 (eq. 45).  The ||u_AC||^2 part of r makes every use of the AC channel
look costly to the critic, so the actor's gradient is pulled toward u_AC = 0 whatever the error: the
learned channel then stays close to TDC (the null result of the reproduction) or, where it has
authority (D16 `applied`), moves by noise.  The reason to expect this to help: with the cost of the
channel removed from the critic's target, dJ/du_AC carries only the channel's effect on future
tracking error, which is what the best-TDC study (4a) and ablation i (a fixed u_AC = K (e + e_dot)
cuts case 2's error by up to 63%) say pays.  The actor's output stays bounded by action_scale (D17).

    e_c(t) = zeta J(c(t)) + r_e(t) - J(c(t-h)),   r_e = w ||q||^2   (D23 `hdp` with D22's u-term dropped)

r_e is recovered from D22's r without new inputs: r = w (||q||^2 + ||u||^2), so r_e = r ||q||^2 /
(||q||^2 + ||u||^2).  Use:  --plugin research/learning/tracking_target.py
--set controller.learner.critic_target=hdp-tracking  (the closed-form `fast` solver declines an unknown
target, so `implementation = "auto"` takes the generic torch.optim path).
"""

import torch

import acship
from acship.learning.rules import HDPTarget


@acship.register_critic_target("hdp-tracking")
class TrackingHDPTarget(HDPTarget):
    """D23 `hdp` (target zeta J(c(t)) + r held, J(c(t-h)) learns) on r_e = w ||q||^2 (D22 without u_AC)."""

    def prepare(self, critic, c_now, c_prev, r, J_prev_stored):
        q, u = c_now[:, :12], c_now[:, 12:]
        qq, uu = (q * q).sum(-1), (u * u).sum(-1)
        tot = qq + uu
        r_e = torch.where(tot > 0, r * qq / torch.where(tot > 0, tot, torch.ones_like(tot)), r)
        super().prepare(critic, c_now, c_prev, r_e, J_prev_stored)
