"""The policy and critic networks of APG and the policy's checkpoint file.

Both are MLPs with tanh hidden layers, evaluated with :func:`acship.rl.actor.linear_rows` (a broadcast
product summed over the input, not addmm) so that ship i's output is the same whatever the batch
is, as the plant and the RL actor are.  The policy ends in tanh: a in (-1, 1)^3 (D17's range);
the critic is linear at the output (a cost-to-go).

A policy file (``policy.pt``, loadable with ``torch.load(weights_only=True)``) is a dict::

    format       "acship-apg-policy"
    weights      {"W0": (n1, n0), "b0": (n1,), ...}   the layers, input first (float64)
    hidden       [n1, ...]
    obs_dim      n0, the observation's size (acship.rl.obs.observation)
    env          the [apg.env] options it was trained with (mode, gain, action_scale, ...)
    config_toml  the training run's resolved config; iteration: the training iteration
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import torch
from torch import nn

from ..errors import ConfigError
from ..rl.actor import linear_rows

FORMAT = "acship-apg-policy"


class MLP(nn.Module):
    """x: (B, n_in) -> (B, n_out); tanh hidden layers, tanh or linear output, batch-invariant layers."""

    def __init__(self, n_in: int, hidden: list, n_out: int, squash: bool, generator: torch.Generator,
                 output_init: float = 1.0, dtype=torch.float64):
        super().__init__()
        sizes = [n_in, *hidden, n_out]
        self.squash = squash
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            bound = 1.0 / math.sqrt(a)    # torch.nn.Linear's default range for W, biases start at 0
            w = (torch.rand(b, a, generator=generator, dtype=torch.float64) * 2.0 - 1.0) * bound
            if i == len(sizes) - 2:
                w = w * output_init
            self.weights.append(nn.Parameter(w.to(dtype)))
            self.biases.append(nn.Parameter(torch.zeros(b, dtype=dtype)))

    @property
    def n_in(self) -> int:
        """The input size."""
        return self.weights[0].shape[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, n_in) -> (B, n_out)."""
        n = len(self.weights)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = linear_rows(x, w, b)
            if i < n - 1 or self.squash:
                x = torch.tanh(x)
        return x

    def named_arrays(self) -> dict:
        """{"W0": ..., "b0": ..., ...} detached copies (CPU, float64)."""
        out = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            out[f"W{i}"] = w.detach().to("cpu", torch.float64).clone()
            out[f"b{i}"] = b.detach().to("cpu", torch.float64).clone()
        return out

    def load_arrays(self, arrays: dict) -> None:
        """Set the layers from :meth:`named_arrays`' output (shapes must match)."""
        with torch.no_grad():
            for i, (w, b) in enumerate(zip(self.weights, self.biases)):
                w.copy_(arrays[f"W{i}"].to(w))
                b.copy_(arrays[f"b{i}"].to(b))


def build_policy(obs_dim: int, hidden: list, seed: int, output_init: float, dtype=torch.float64) -> MLP:
    """The policy a: (B, obs_dim) -> (B, 3) in (-1, 1), its weights drawn from ``seed``."""
    g = torch.Generator().manual_seed(int(seed))
    return MLP(obs_dim, hidden, 3, True, g, output_init, dtype)


def build_critic(n_in: int, hidden: list, seed: int, dtype=torch.float64) -> MLP:
    """The critic V: (B, n_in) -> (B, 1), its output layer starting at 0 (V = 0: plain truncation)."""
    g = torch.Generator().manual_seed(int(seed) + 7919)
    return MLP(n_in, hidden, 1, False, g, 0.0, dtype)


def policy_state(policy: MLP, hidden: list, env: dict, config_toml: str, iteration: int) -> dict:
    """The dict a policy file holds (module docstring)."""
    return {"format": FORMAT, "weights": policy.named_arrays(), "hidden": list(hidden),
            "obs_dim": int(policy.n_in), "env": dict(env), "config_toml": config_toml, "iteration": int(iteration)}


def to_bytes(state: dict) -> bytes:
    """``torch.save`` of ``state`` into bytes (for an atomic write)."""
    buf = io.BytesIO()
    torch.save(state, buf)
    return buf.getvalue()


def read_policy_file(path: str | Path, key: str = "controller.params.checkpoint") -> dict:
    """A policy file, checked: present, a torch file of this format, layers consistent and finite.
    Any problem is a ConfigError naming ``key`` and the file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{key}: {str(p)!r} does not exist (an APG policy file, e.g. RUN/policy.pt)")
    try:
        state = torch.load(p, weights_only=True, map_location="cpu")
    except Exception as exc:   # pickle, zip or torch errors: not a file acship apg train wrote
        raise ConfigError(f"{key}: {str(p)!r} is not an APG policy file written by acship apg train "
                          f"({type(exc).__name__} while reading it)") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ConfigError(f"{key}: {str(p)!r} is not an APG policy file (no format = {FORMAT!r})")
    w, hidden, obs_dim = state.get("weights"), state.get("hidden"), state.get("obs_dim")
    if not isinstance(w, dict) or not isinstance(hidden, list) or not isinstance(obs_dim, int):
        raise ConfigError(f"{key}: {str(p)!r} lacks weights, hidden or obs_dim")
    sizes = [obs_dim, *hidden, 3]
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        W, bias = w.get(f"W{i}"), w.get(f"b{i}")
        if not isinstance(W, torch.Tensor) or tuple(W.shape) != (b, a) or not isinstance(bias, torch.Tensor) \
                or tuple(bias.shape) != (b,):
            raise ConfigError(f"{key}: {str(p)!r}: layer {i} is not ({b}, {a}) as hidden = {hidden} and "
                              f"obs_dim = {obs_dim} say")
        if not (torch.isfinite(W).all() and torch.isfinite(bias).all()):
            raise ConfigError(f"{key}: {str(p)!r}: layer {i} has non-finite weights (NaN or inf)")
    if not isinstance(state.get("env"), dict):
        raise ConfigError(f"{key}: {str(p)!r} lacks its env options")
    return state


def policy_from_state(state: dict, dtype=torch.float64) -> MLP:
    """The policy network of a checked policy file's dict."""
    net = build_policy(state["obs_dim"], state["hidden"], 0, 1.0, dtype)
    net.load_arrays(state["weights"])
    return net
