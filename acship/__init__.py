"""acship: learning-based control of autonomous ships (AC-TDC on CyberShip II), batched in PyTorch.

Decisions are cited as D1, D2, ... (``docs/decisions.md``, this project's reading of the
paper); paper equations as "eq. N" (Esfahani and Szlapczynski, J. Mar. Sci. Technol. 2021).

The public API is :mod:`acship.api` (``docs/api.md``): ``load_config``, ``simulate``,
``load_run``, the base classes and the ``register_*`` decorators.  Importing acship
registers every built-in part (controllers, paths, rules, estimators, frames).
"""

from ._version import __version__
from .api import *  # noqa: F401,F403
from .api import __all__ as _api_all

__all__ = ["__version__", *_api_all]
