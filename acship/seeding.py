"""Per-ship random streams.

Every random quantity of a run comes from a torch.Generator seeded by
(run seed, stream name, episode, ship index) through numpy's SeedSequence, so
ship i of a batch of B draws exactly what ship i of a batch of B + 1 draws
, and different streams (disturbance, sensors, weights) never share
numbers.  The loop over ships runs once at set-up, never per step.
"""

from __future__ import annotations

import zlib

import numpy as np
import torch


def ship_seed(seed: int, stream: str, ship: int, episode: int = 0) -> int:
    """The integer seed of ship ``ship``'s ``stream`` in ``episode`` from the run seed (independent of the batch)."""
    key = (zlib.crc32(stream.encode()), int(episode), int(ship))
    state = np.random.SeedSequence(entropy=int(seed), spawn_key=key).generate_state(2, np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


def per_ship_normal(seed: int, stream: str, batch: int, shape: tuple, dtype, device,
                    episode: int = 0) -> torch.Tensor:
    """(B, *shape) standard normals, ship b from its own generator (drawn in float64)."""
    out = torch.empty((batch,) + tuple(shape), dtype=torch.float64)
    g = torch.Generator()
    for b in range(batch):
        g.manual_seed(ship_seed(seed, stream, b, episode))
        out[b] = torch.randn(shape, generator=g, dtype=torch.float64)
    return out.to(device=device, dtype=dtype)


def per_ship_uniform(seed: int, stream: str, batch: int, shape: tuple, dtype, device,
                     episode: int = 0) -> torch.Tensor:
    """(B, *shape) uniforms on [0, 1), ship b from its own generator."""
    out = torch.empty((batch,) + tuple(shape), dtype=torch.float64)
    g = torch.Generator()
    for b in range(batch):
        g.manual_seed(ship_seed(seed, stream, b, episode))
        out[b] = torch.rand(shape, generator=g, dtype=torch.float64)
    return out.to(device=device, dtype=dtype)
