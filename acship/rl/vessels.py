"""Which vessels the Gymnasium environments step, and the env options a vessel other than CyberShip II must set.

The environments put the action on top of the paper's TDC (residual, eq. 23, D17) or use it as the generalised
force (direct, D4): both need an independent force in surge, sway and yaw, so an underactuated vessel (the Otter:
surge force and yaw moment only) is refused.  The force-sized options' defaults are CyberShip II's (a 23.8 kg
model ship: u_TDC of tens of newtons, D17's residual of order one, a 20 N direct input); on another vessel they are
meaningless (the supply vessel's TDC asks for 1e5-1e6 N), so there each must be set in ``[rl.env]``
(docs/RL.md, "Other vessels").
"""

from __future__ import annotations

from dataclasses import fields

from ..errors import ConfigError
from ..plant.vessels import VESSELS
from .options import EnvOptions

#: the vessels the Gymnasium environments step: CyberShip II and the registered fully actuated vessels the
#: closed-loop engine steps (acship.engine.build.ENGINE_VESSELS), each of 3 DOF, so that the planar state a ship's
#: reset sets (acship.rl.core.ShipBatch.reset) is its whole state
ENV_VESSELS = ("cybership2", "supply")

_DEFAULTS = {f.name: f.default for f in fields(EnvOptions)}


def _sized_options(opts: EnvOptions) -> list[tuple[str, str]]:
    """(option, what it sizes) of the options sized for CyberShip II that ``opts`` uses."""
    keys = []
    if opts.include_u_tdc:
        keys.append(("scale_force", "the observation scale of u_TDC in N"))
    if opts.mode == "residual":
        g = "Mbar^-1" if opts.gain == "inverse" else "Mbar"
        keys.append(("action_scale", f"the residual force G action_scale a with G = {g}"))
    else:
        keys.append(("action_scale_direct", "the direct input U = action_scale_direct a in N"))
    return keys


def check_env_vessel(cfg, opts: EnvOptions) -> None:
    """Refuse, in one line naming the key, a vessel the environments do not step or, on a vessel other than
    CyberShip II, a force-sized ``[rl.env]`` option left at CyberShip II's default."""
    kind = cfg.vessel.kind
    if kind == "cybership2":
        return
    if kind not in ENV_VESSELS:
        act = VESSELS.get(kind).actuation
        why = ("it is underactuated (force only in " + ", ".join(act.axes) + "), and the env's residual on TDC "
               "(eq. 23) and its direct action need a force in surge, sway and yaw"
               if not act.fully_actuated else "the Gymnasium envs do not step it")
        raise ConfigError(f"vessel.kind: {kind!r} is not stepped by the Gymnasium envs: {why}; allowed here: "
                          + ", ".join(repr(v) for v in ENV_VESSELS))
    for key, meaning in _sized_options(opts):
        if getattr(opts, key) == _DEFAULTS[key]:
            raise ConfigError(f"rl.env.{key}: {_DEFAULTS[key]!r} is CyberShip II's default ({meaning}); for "
                              f"vessel.kind = {kind!r} set it to this vessel's scale (docs/RL.md, Other vessels)")
