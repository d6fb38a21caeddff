"""Per-ship networks (D19-D21, paper eq. 32-34, 41-44).

Each of the B ships has its own weights: a layer's matrix W has shape
(B, in, out) and maps x: (B, in) to z = x W: (B, out) (the orientation of
eq. 32 and 41: W[i, j] connects input i to neuron j).
"""

from __future__ import annotations

import torch
from torch import nn

from ..seeding import per_ship_uniform


def sigma(z: torch.Tensor) -> torch.Tensor:
    """Bipolar sigmoid (eq. 31, D19): (1 - e^-z) / (1 + e^-z) = tanh(z / 2)."""
    return torch.tanh(0.5 * z)


def sigma_identity_backward(z: torch.Tensor) -> torch.Tensor:
    """sigma(z) in the forward pass, the identity in the backward pass.

    D24 `eq47-literal`: eq. 47 drops the actor output's sigma' factor.  Written
    as a straight-through parametrisation, so autograd itself drops it.
    """
    return z + (sigma(z) - z).detach()


class BatchedMLP(nn.Module):
    """sizes[0] -> ... -> sizes[-1], per-ship weights, sigma on hidden layers.

    ``output``: 'sigma' (actor, eq. 44), 'sigma-st' (actor under D24
    eq47-literal) or 'linear' (critic, eq. 34).  Weights are named W1, W2, ...
    (the paper's w_a1, w_a2); biases b1, b2, ... exist only with ``bias``.
    """

    def __init__(self, sizes: list[int], batch: int, output: str = "sigma", bias: bool = False):
        super().__init__()
        if output not in ("sigma", "sigma-st", "linear"):
            raise ValueError(f"output activation {output!r}; allowed: 'sigma', 'sigma-st', 'linear'")
        self.sizes, self.batch, self.output, self.has_bias = list(sizes), batch, output, bias
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:]), start=1):
            self.register_parameter(f"W{i}", nn.Parameter(torch.zeros(batch, n_in, n_out, dtype=torch.float64)))
            if bias:
                self.register_parameter(f"b{i}", nn.Parameter(torch.zeros(batch, n_out, dtype=torch.float64)))

    @property
    def n_layers(self) -> int:
        """The number of weight layers."""
        return len(self.sizes) - 1

    def weight(self, i: int) -> nn.Parameter:
        """W_i: (B, n_in, n_out), layer ``i`` (1-based)."""
        return getattr(self, f"W{i}")

    def layer_params(self, i: int) -> list[nn.Parameter]:
        """The parameters of layer ``i``: its weight and, with biases, its bias."""
        ps = [self.weight(i)]
        if self.has_bias:
            ps.append(getattr(self, f"b{i}"))
        return ps

    def init_uniform(self, seed: int, stream: str, init_range: float, episode: int = 0) -> None:
        """D21: i.i.d. uniform on [-init_range, init_range], ship b from its own stream.

        The numbers of one ship are drawn in one go and dealt out in parameter
        order (W1, b1, W2, b2, ...), so ship i's weights do not depend on B.
        """
        params = list(self.parameters())
        per_ship = sum(p[0].numel() for p in params)
        u = per_ship_uniform(seed, stream, self.batch, (per_ship,), torch.float64, "cpu", episode)
        u = (2.0 * u - 1.0) * init_range
        off = 0
        with torch.no_grad():
            for p in params:
                n = p[0].numel()
                p.copy_(u[:, off:off + n].reshape(p.shape).to(p.device, p.dtype))
                off += n

    def hidden(self, x: torch.Tensor) -> torch.Tensor:
        """The last hidden layer's activations: (B, sizes[-2])."""
        for i in range(1, self.n_layers):
            x = sigma(self._affine(x, i))
        return x

    def _affine(self, x: torch.Tensor, i: int) -> torch.Tensor:
        z = torch.bmm(x.unsqueeze(1), self.weight(i)).squeeze(1)  # eq. 32 / 41: z_j = sum_i x_i W_ij
        if self.has_bias:
            z = z + getattr(self, f"b{i}")
        return z

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, sizes[0]) -> (B, sizes[-1])."""
        z = self._affine(self.hidden(x), self.n_layers)
        if self.output == "linear":
            return z
        if self.output == "sigma-st":
            return sigma_identity_backward(z)
        return sigma(z)

    def export(self, prefix: str) -> dict:
        """{'W_a1': (B, in, out), ...} as numpy arrays (prefix 'a' or 'c')."""
        out = {}
        for name, p in self.named_parameters():
            kind, idx = name[0], name[1:]
            out[f"{kind}_{prefix}{idx}" if kind == "b" else f"W_{prefix}{idx}"] = p.detach().cpu().numpy().copy()
        return out

    def load_export(self, prefix: str, arrays: dict) -> None:
        """Load the arrays an export under ``prefix`` wrote (``W_<prefix>1``, ...)."""
        with torch.no_grad():
            for name, p in self.named_parameters():
                kind, idx = name[0], name[1:]
                key = f"{kind}_{prefix}{idx}" if kind == "b" else f"W_{prefix}{idx}"
                if key not in arrays:
                    raise ValueError(f"weights file lacks {key!r}; it has {sorted(arrays)}")
                a = torch.as_tensor(arrays[key])
                if tuple(a.shape) != tuple(p.shape):
                    raise ValueError(f"weights {key}: shape {tuple(a.shape)} does not match this config's "
                                     f"{tuple(p.shape)} (batch, in, out)")
                p.copy_(a.to(p.device, p.dtype))
