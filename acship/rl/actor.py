"""The deterministic actor of a trained SB3 policy as a batch-invariant torch function.

``policy.predict(obs, deterministic=True)`` runs its layers through ``nn.Linear`` (addmm),
whose CPU kernel rounds a one-row batch differently from a larger one (the plant avoids
addmm for the same reason).  A controller must give ship i the same input whether it
runs alone or in a batch of B, so :class:`BatchInvariantActor` takes the policy's
own weights and evaluates each affine layer as a broadcast product summed over the input
dimension: one forward for the whole (B, obs) batch, and row i's result depends on row i only.
It agrees with ``predict`` to float32 rounding (tests/test_rl_policy.py checks both).

PPO (ActorCriticPolicy): a = clip(action_net(policy_net(obs)), -1, 1), the Gaussian's mean
(gSDE too), clipped as predict clips.  SAC: a = tanh(mu(latent_pi(obs))), the squashed
Gaussian's mode.
"""

from __future__ import annotations

import torch
from torch import nn

# elementwise modules: batch-invariant as they are
ELEMENTWISE = (nn.Tanh, nn.ReLU, nn.ELU, nn.LeakyReLU, nn.GELU, nn.Hardtanh, nn.Identity, nn.Flatten)
ROW_BUDGET = 1 << 22          # elements of the (rows, in, out) product held at once


def linear_rows(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
    """x W^T + b for x: (B, n), row by row in effect: the sum over n is the same for every B."""
    n_out, n_in = weight.shape
    wt = weight.t()
    step = max(1, ROW_BUDGET // max(1, n_in * n_out))
    parts = [(x[i:i + step].unsqueeze(-1) * wt).sum(-2) for i in range(0, x.shape[0], step)]
    y = parts[0] if len(parts) == 1 else torch.cat(parts, 0)
    return y if bias is None else y + bias


def _layers(modules) -> list:
    out = []
    for m in modules:
        if isinstance(m, nn.Sequential):
            out.extend(_layers(m))
        elif isinstance(m, nn.Linear) or isinstance(m, ELEMENTWISE):
            out.append(m)
        else:
            raise ValueError(f"the policy has a {type(m).__name__} layer; a policy controller supports "
                             "MlpPolicy networks (Linear layers and elementwise activations)")
    return out


class BatchInvariantActor:
    """Deterministic action (B, out_dim) float32 from obs (B, in_dim) float32, one batched forward."""

    def __init__(self, layers: list, squash: bool, in_dim: int):
        self.layers, self.squash, self.in_dim = layers, squash, in_dim
        #: the action's length (the last affine layer's outputs)
        self.out_dim = next(m for m in reversed(layers) if isinstance(m, nn.Linear)).out_features

    @classmethod
    def from_sb3(cls, model) -> "BatchInvariantActor":
        """The deterministic actor of a trained SB3 PPO or SAC model."""
        policy = model.policy
        actor = getattr(policy, "actor", None)
        if actor is not None and hasattr(actor, "mu"):                     # SAC
            extractor, modules, squash = actor.features_extractor, [actor.latent_pi, actor.mu], True
        elif hasattr(policy, "mlp_extractor"):                              # PPO
            extractor = policy.pi_features_extractor
            modules = [policy.mlp_extractor.policy_net, policy.action_net]
            squash = bool(policy.squash_output)
        else:
            raise ValueError(f"unsupported SB3 policy {type(policy).__name__}")
        if type(extractor).__name__ != "FlattenExtractor":
            raise ValueError(f"the policy's features extractor is {type(extractor).__name__}; "
                             "a policy controller supports FlattenExtractor (MlpPolicy)")
        layers = _layers(modules)
        first = next(m for m in layers if isinstance(m, nn.Linear))
        policy.set_training_mode(False)
        return cls(layers, squash, first.in_features)

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.to(torch.float32)
        for m in self.layers:
            if isinstance(m, nn.Linear):
                x = linear_rows(x, m.weight.to(x.device), None if m.bias is None else m.bias.to(x.device))
            elif not isinstance(m, (nn.Identity, nn.Flatten)):
                x = m(x)
        return torch.tanh(x) if self.squash else x.clamp(-1.0, 1.0)
