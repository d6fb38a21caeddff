"""The sea: environment models the engine calls each step (registry ``sea.kind``).

- :mod:`base`: the :class:`SeaModel` interface, :data:`SEA_MODELS`, the current's body-frame helpers
  (relative velocity, Fossen 2021 Sec. 10.3) and Froude scaling;
- :mod:`paper`: eq. 53 plus the Wiener windows (D7-D9), unchanged;
- :mod:`current`: constant or Gauss-Markov current (Fossen 2021 Sec. 10.3);
- :mod:`wind`: mean wind with Harris gusts through wind coefficients (Fossen 2021 Sec. 10.1);
- :mod:`waves`: linear wave-frequency filter fitted to JONSWAP / modified PM plus drift (Sec. 10.2);
- :mod:`composite`: a sum of models.
"""

from . import composite, current, paper, waves, wind  # noqa: F401  (registers the models)
from .base import (
                   SEA_MODELS,
                   FroudeScale,
                   SeaModel,
                   build_sea,
                   current_body_rate,
                   ned_to_body_current,
                   relative_velocity,
)

__all__ = ["SEA_MODELS", "FroudeScale", "SeaModel", "build_sea", "current_body_rate", "ned_to_body_current",
           "relative_velocity"]
