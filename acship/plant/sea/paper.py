"""``paper``: the paper's disturbance, eq. 53 plus the Wiener windows (D5, D7-D9), as a sea model.

A thin wrapper over :class:`acship.plant.disturbance.Disturbance` with unchanged numbers: ``gamma``
returns exactly what the disturbance returns today, (Gamma_k, Gamma_tilde_k), which the engine hands
to the plant's disturbance frame (D5) as before, so a run with it is bit-identical to one without
the sea layer; ``force`` is the same disturbance as a body-frame force through that frame, for
composing it with the other models.
"""

from __future__ import annotations

import torch

from ...config.schema import DisturbanceConfig
from ..cybership2 import INERTIA_PRESETS
from ..disturbance import Disturbance
from ..frames import build_frame
from .base import SEA_MODELS, SeaModel


@SEA_MODELS.register("paper")
class PaperSea(SeaModel):
    """Eq. 53 and the Wiener windows of ``[disturbance]`` (D7-D9), through ``disturbance.frame`` (D5)."""

    def __init__(self, params=None, stream=None, disturbance: DisturbanceConfig | None = None, M=None,
                 vessel: str = "cybership2"):
        super().__init__(params, stream, vessel)
        self.cfg = disturbance if disturbance is not None else DisturbanceConfig()
        self._frame = build_frame(self.cfg)
        self._M = M

    def reset(self, batch, steps, h, seed, episode, dtype, device):
        """Draw the paper's disturbance (D7-D9) for the episode."""
        self.dist = Disturbance(self.cfg, steps, h, batch, seed, dtype, device, episode)
        M = self._M if self._M is not None else torch.tensor(INERTIA_PRESETS["paper"], dtype=torch.float64)
        self.M = torch.as_tensor(M).to(device, dtype)

    def gamma(self, k: int, nu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(Gamma_k, Gamma_tilde_k): (B, 3) each, exactly :class:`Disturbance`'s."""
        return self.dist(k, nu)

    def force(self, k, eta, nu):
        """tau_env = the frame's env_force(M, psi, Gamma_k) (D5)."""
        return self._frame.env_force(self.M, eta[:, 2], self.dist(k, nu)[0])
