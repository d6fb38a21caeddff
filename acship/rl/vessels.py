"""Which vessels the Gymnasium environments step, the action each takes, and the env options a vessel other than
CyberShip II must set.

On a fully actuated vessel (CyberShip II, the supply vessel) the action is a generalised force in surge, sway and
yaw: on top of the paper's TDC (residual, eq. 23, D17) or as the input itself (direct, D4).  The Otter is
underactuated (its two propellers give a surge force and a yaw moment only, docs/VESSELS.md): its action is that
force, a = (a_X, a_N) in [-1, 1]^2 with the body demand tau = (action_scale_direct a_X, 0,
action_scale_direct_yaw a_N) (direct mode only: the residual is on TDC, which needs full actuation), and its
observation adds the body velocity nu = (u, v, r) (acship.rl.obs).  The force-sized options' defaults are
CyberShip II's (a 23.8 kg model ship: u_TDC of tens of newtons, D17's residual of order one, a 20 N direct input);
on another vessel they are meaningless (the supply vessel's TDC asks for 1e5-1e6 N), so there each must be set in
``[rl.env]`` (docs/RL.md, "Other vessels").
"""

from __future__ import annotations

from dataclasses import fields

from ..errors import ConfigError
from ..plant.vessels import VESSELS
from .options import EnvOptions

#: the vessels the Gymnasium environments step: CyberShip II and the registered vessels the closed-loop engine
#: steps (acship.engine.build.ENGINE_VESSELS); a ship's reset sets the planar state of a 3-DOF vessel and the
#: whole 6-DOF state of the Otter (acship.plant.vessels.plant.VesselPlant.reset_ships)
ENV_VESSELS = ("cybership2", "supply", "otter")
#: the body axes of the action of a fully actuated vessel and of one forced in surge and yaw only (the Otter)
FULL_AXES = ("surge", "sway", "yaw")
SURGE_YAW = ("surge", "yaw")

_DEFAULTS = {f.name: f.default for f in fields(EnvOptions)}


def action_axes(kind: str) -> tuple[str, ...]:
    """The body axes the env's action forces on ``vessel.kind = kind``: all three on a fully actuated vessel,
    (surge, yaw) on the Otter; its length is the action's dimension."""
    act = VESSELS.get(kind).actuation
    return FULL_AXES if act.fully_actuated else SURGE_YAW


def underactuated(kind: str) -> bool:
    """True on a vessel forced in surge and yaw only (the Otter): the action is (X, N), the observation adds nu."""
    return action_axes(kind) == SURGE_YAW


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


def check_action(kind: str, opts: EnvOptions, where: str = "rl.env") -> None:
    """Refuse, in one line naming the key (``where``.key), env options the vessel's action cannot take: on the
    Otter anything but a direct body-frame (X, N) action with both scales given and no u_TDC in the observation;
    elsewhere ``action_scale_direct_yaw``, which sizes the Otter's yaw moment only."""
    if not underactuated(kind):
        if opts.action_scale_direct_yaw is not None:
            raise ConfigError(f"{where}.action_scale_direct_yaw: sizes the yaw moment of an underactuated vessel's "
                              f"(X, N) action; vessel.kind = {kind!r} takes one scale for its three axes, "
                              "action_scale_direct (leave action_scale_direct_yaw unset)")
        return
    why = (f"vessel.kind = {kind!r} is underactuated (force only in surge and yaw) and the paper's TDC, which "
           "the residual (eq. 23) and u_TDC come from, needs a fully actuated vessel")
    if opts.mode != "direct":
        raise ConfigError(f"{where}.mode: {opts.mode!r} is not possible here: {why}; allowed: 'direct' "
                          "(the action is the body force (X, N))")
    if opts.include_u_tdc:
        raise ConfigError(f"{where}.include_u_tdc: true is not possible here: {why}; set include_u_tdc = false")
    if opts.action_frame != "body":
        raise ConfigError(f"{where}.action_frame: {opts.action_frame!r} is not possible here: on vessel.kind = "
                          f"{kind!r} the action is the body force (X, N), which cannot point in an inertial "
                          "direction; set action_frame = 'body'")
    if opts.action_scale_direct_yaw is None:
        raise ConfigError(f"{where}.action_scale_direct_yaw: not set; on vessel.kind = {kind!r} the action is "
                          "(X, N) = (action_scale_direct a_X, action_scale_direct_yaw a_N): give the yaw moment's "
                          "scale in N m (docs/RL.md, Other vessels)")


def check_env_vessel(cfg, opts: EnvOptions) -> None:
    """Refuse, in one line naming the key, a vessel the environments do not step, an action the vessel cannot take
    (:func:`check_action`) or, on a vessel other than CyberShip II, a force-sized ``[rl.env]`` option left at
    CyberShip II's default."""
    kind = cfg.vessel.kind
    if kind not in ENV_VESSELS:
        act = VESSELS.get(kind).actuation
        why = ("it is underactuated (force only in " + ", ".join(act.axes) + "), and the env's residual on TDC "
               "(eq. 23) and its direct action need a force in surge, sway and yaw"
               if not act.fully_actuated else "the Gymnasium envs do not step it")
        raise ConfigError(f"vessel.kind: {kind!r} is not stepped by the Gymnasium envs: {why}; allowed here: "
                          + ", ".join(repr(v) for v in ENV_VESSELS))
    check_action(kind, opts)
    if kind == "cybership2":
        return
    for key, meaning in _sized_options(opts):
        if getattr(opts, key) == _DEFAULTS[key]:
            raise ConfigError(f"rl.env.{key}: {_DEFAULTS[key]!r} is CyberShip II's default ({meaning}); for "
                              f"vessel.kind = {kind!r} set it to this vessel's scale (docs/RL.md, Other vessels)")
