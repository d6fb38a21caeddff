"""Controllers behind one interface (:class:`Controller`, an ABC), each registered by name.

- :mod:`base`: Controller, Observation, Reference, the registry and ``register_controller``;
- :mod:`tdc`: time-delay control (eq. 5-19, D12-D16);
- :mod:`actdc`: AC-TDC, U = u_TDC + G u_AC (eq. 23, D17) with the HDP learner of :mod:`acship.learning`;
- :mod:`guidance`: LOS/ILOS path following with a heading autopilot for an underactuated vessel;
- :mod:`stsmc`, :mod:`backstepping`, :mod:`pid`, :mod:`adrc`, :mod:`mpc`: the comparison controllers of
  docs/CONTROLLERS.md (super-twisting SMC + TDE, backstepping, PID + feed-forward, LADRC, NMPC).
"""

from . import actdc as _actdc  # noqa: F401  (registers "actdc")
from . import adrc as _adrc  # noqa: F401  (registers "adrc")
from . import backstepping as _backstepping  # noqa: F401  (registers "backstepping")
from . import guidance as _guidance  # noqa: F401  (registers "guidance")
from . import mpc as _mpc  # noqa: F401  (registers "mpc"; CasADi is imported only when it runs)
from . import pid as _pid  # noqa: F401  (registers "pid")
from . import stsmc as _stsmc  # noqa: F401  (registers "stsmc")
from . import tdc as _tdc  # noqa: F401  (registers "tdc")
from .base import CONTROLLERS, Controller, Observation, Reference, build_controller, register_controller

__all__ = ["CONTROLLERS", "Controller", "Observation", "Reference", "build_controller",
           "register_controller"]
