"""Checks that span fields, run after every field is valid on its own.

The checks that belong to a part above the config layer (the plant's inertia,
a path's parameters, a controller's own parameters, the estimator, the
learner's implementation) are registered by that part with
:func:`register_check`, so this module imports nothing above it and a
plugin can add its own.

Nothing a user types may be a silent no-op: a value that cannot be
meant is an error; one a user may well mean (a window cut short by a short
``sim.duration`` in a quick run) is a warning naming the key, returned by
:func:`config_warnings` and logged by the runner.
"""

from __future__ import annotations

from typing import Callable

from ..errors import ConfigError
from .fields import is_number

#: (name, check) pairs; each check raises ConfigError naming the key
CHECKS: list[tuple[str, Callable]] = []


def register_check(name: str):
    """Decorator: run ``fn(cfg)`` on every config after the core checks (one entry per name)."""
    def deco(fn):
        CHECKS[:] = [(n, f) for n, f in CHECKS if n != name]
        CHECKS.append((name, fn))
        return fn
    return deco


def _windows(key: str, windows) -> None:
    """[[t0, t1], ...]: finite, 0 <= t0 < t1 (s), pairwise disjoint (D8: step k is in [t0, t1)
    when round(t0 / h) <= k < round(t1 / h); a negative t0 would be a negative slice index)."""
    if not isinstance(windows, list):
        raise ConfigError(f"{key}: expected a list of [t0, t1] windows (s), got {windows!r}")
    for i, w in enumerate(windows):
        if not isinstance(w, list) or len(w) != 2 or not all(is_number(x) for x in w):
            raise ConfigError(f"{key}[{i}]: expected [t0, t1] of two finite numbers (s) with 0 <= t0 < t1, "
                              f"got {w!r}")
        if not w[0] < w[1]:
            raise ConfigError(f"{key}[{i}]: expected [t0, t1] with t0 < t1, got {w!r}")
        if w[0] < 0:
            raise ConfigError(f"{key}[{i}]: expected [t0, t1] with t0 >= 0 (s, from the start of the run), "
                              f"got {w!r}")
    order = sorted(range(len(windows)), key=lambda j: windows[j][0])
    for a, b in zip(order, order[1:]):
        if windows[b][0] < windows[a][1]:
            raise ConfigError(f"{key}: windows [{a}] = {windows[a]!r} and [{b}] = {windows[b]!r} overlap; "
                              "allowed: disjoint windows (one may start where another ends)")


def _window_warnings(key: str, windows, duration: float, h: float) -> list[str]:
    out = []
    for i, (t0, t1) in enumerate(windows):
        if t0 >= duration:
            out.append(f"{key}[{i}] = {[t0, t1]!r} starts at or after sim.duration = {duration:g} s: "
                       "it has no effect")
        elif t1 > duration:
            out.append(f"{key}[{i}] = {[t0, t1]!r} ends after sim.duration = {duration:g} s: it is cut there")
        elif int(round(t0 / h)) == int(round(t1 / h)):
            out.append(f"{key}[{i}] = {[t0, t1]!r} is shorter than one step (sim.dt = {h:g} s): "
                       "it covers no step (D8)")
    return out


#: record.ships when the user leaves it alone: the first four ships that the batch has
DEFAULT_RECORD_SHIPS = [0, 1, 2, 3]


def _ship_model(key: str, pc) -> None:
    """A [plant]-shaped section (the true ship, or the estimator's model of it)."""
    m = pc.inertia_matrix
    if m:
        if (len(m) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in m)
                or not all(is_number(x) for r in m for x in r)):
            raise ConfigError(f"{key}.inertia_matrix: expected a 3x3 list of lists of finite numbers, got {m!r}")
    allowed_d = {"d11", "d22", "d23", "d32", "d33"}
    for k, v in pc.damping_coefficients.items():
        if k not in allowed_d:
            raise ConfigError(f"unknown key '{key}.damping_coefficients.{k}'; allowed keys: "
                              + ", ".join(sorted(allowed_d)))
        if not isinstance(v, list) or len(v) != 3 or not all(is_number(x) for x in v):
            raise ConfigError(f"{key}.damping_coefficients.{k}: expected three finite numbers, got {v!r}")


def core_checks(cfg) -> None:
    d = cfg.disturbance
    _windows("disturbance.deterministic_windows", d.deterministic_windows)
    _windows("disturbance.stochastic_windows", d.stochastic_windows)
    if len(d.stochastic_delta) != len(d.stochastic_windows):
        raise ConfigError("disturbance.stochastic_delta: needs one [Du, Dv, Dr] per stochastic window "
                          f"({len(d.stochastic_windows)}), got {len(d.stochastic_delta)}")
    for i, dl in enumerate(d.stochastic_delta):
        if not isinstance(dl, list) or len(dl) != 3 or not all(is_number(x) and x >= 0 for x in dl):
            raise ConfigError(f"disturbance.stochastic_delta[{i}]: expected three finite numbers >= 0 "
                              f"[Du, Dv, Dr], got {dl!r}")
    _ship_model("plant", cfg.plant)
    _ship_model("estimator.model", cfg.estimator.model)
    ln = cfg.controller.learner
    for key in ("actor_hidden", "critic_hidden"):
        sizes = getattr(ln, key)
        if not sizes or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes):
            raise ConfigError(f"controller.learner.{key}: expected a non-empty list of positive integers, "
                              f"got {sizes!r}")
    ships = cfg.record.ships
    if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in ships):
        raise ConfigError(f"record.ships: expected ship indices >= 0, got {ships!r}")
    if len(set(ships)) != len(ships):
        raise ConfigError(f"record.ships: expected distinct ship indices, got {ships!r}")
    outside = [s for s in ships if s >= cfg.batch]
    if outside and list(ships) != DEFAULT_RECORD_SHIPS:
        raise ConfigError(f"record.ships: ship {outside[0]} is outside the batch (batch = {cfg.batch}: ships "
                          f"0 .. {cfg.batch - 1}); allowed: indices below batch")
    if cfg.log.tensorboard and cfg.log.ship >= cfg.batch:
        raise ConfigError(f"log.ship: {cfg.log.ship!r} is out of range; allowed 0 .. {cfg.batch - 1} "
                          f"(batch = {cfg.batch})")
    _step_counts(cfg)
    if cfg.steps < 1:
        raise ConfigError("sim.duration: must be at least one control step (sim.dt)")


#: the most control steps (sim.duration / sim.dt) and RK4 steps (times sim.substeps) a run may have:
#: 10^8 control steps are ~10^5 s of a 1 ms-step run; more would run for days before a result
MAX_STEPS = 10**8
MAX_RK4_STEPS = 10**9


def _step_counts(cfg) -> None:
    """sim.duration / sim.dt and sim.substeps give a step count a run can finish (checked before
    ``cfg.steps`` is formed: 1e9 / 1e-300 is not a finite number)."""
    ratio = cfg.sim.duration / cfg.sim.dt
    if not ratio < MAX_STEPS + 0.5:
        raise ConfigError(f"sim.duration / sim.dt = {ratio:.3g} control steps (sim.duration = {cfg.sim.duration:g} s, "
                          f"sim.dt = {cfg.sim.dt:g} s); allowed: at most {MAX_STEPS:.0e}")
    steps = int(round(ratio))
    if steps * cfg.sim.substeps > MAX_RK4_STEPS:
        raise ConfigError(f"sim.substeps = {cfg.sim.substeps}: {steps} control steps x {cfg.sim.substeps} substeps "
                          f"= {steps * cfg.sim.substeps:.3g} RK4 steps; allowed: at most {MAX_RK4_STEPS:.0e} "
                          f"(sim.substeps <= {max(1, MAX_RK4_STEPS // max(steps, 1))} at this sim.dt)")


#: recorded values per ship and kept sample, an upper bound over the built-in parts: eta, nu, eta_d,
#: U, Gamma, Gamma_tilde (18), a learning controller's u_tdc, u_ac, J, e_c, e_a, step counts, rates
#: (13), an estimator's eta_hat, nu_hat and variances (12)
_RECORDED_PER_SHIP = 43
#: and where an actuator model runs: tau_demand, tau_applied, U_applied, saturated (10) and the built-in
#: models' commands (CyberShip II's n, delta, f: 10); where a sea model runs: tau_env, current_body (6) and
#: the built-in models' fields (a composite of current, wind and waves: 9)
_RECORDED_ACTUATED = 20
_RECORDED_SEA = 15


def available_memory() -> int | None:
    """Bytes of memory the OS could give this process now (Linux /proc/meminfo MemAvailable, else
    sysconf's available pages); None where neither says."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    import os

    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_estimate(cfg) -> dict[str, int]:
    """Bytes a run of ``cfg`` holds at its peak, by part: the recorded arrays (on the device, then
    copied to the host: twice), the noise drawn up front (Wiener increments, sensor noise), the
    per-ship networks with their gradients and traces (four copies).  An upper bound, not a
    measurement: it is there to refuse a run that cannot fit before anything is allocated."""
    item = 4 if cfg.dtype == "float32" else 8
    T, B = cfg.steps, cfg.batch
    samples = T // cfg.record.every + 2
    ln = cfg.controller.learner
    learns = cfg.controller.kind not in ("tdc", "policy")
    shipped = len([s for s in cfg.record.ships if s < B]) if learns else 0
    w_t = shipped * (ln.actor_hidden[-1] * 3 + ln.critic_hidden[-1]) if learns else 0
    per_ship = _RECORDED_PER_SHIP
    if cfg.actuators.kind != "ideal":
        per_ship += _RECORDED_ACTUATED
    if cfg.sea.kind != "paper":
        per_ship += _RECORDED_SEA
    records = 2 * item * samples * B * per_ship
    weights_t = 2 * item * samples * w_t
    noise = item * T * B * 3 * (int(bool(cfg.disturbance.stochastic_windows)) + 1)
    weights = 0
    if learns:
        for sizes in ([12, *ln.actor_hidden, 3], [12, *ln.critic_hidden, 1]):
            weights += sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:]))
        weights *= 4 * item * B
    return {"records": records, "weights over time": weights_t, "noise": noise, "weights": weights}


def _gb(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


def check_size(cfg, available: int | None = None) -> None:
    """Refuse a run whose :func:`memory_estimate` exceeds the memory available now, naming the keys
    that set it, the estimate and the memory, and the cure; called where a run is about to start
    (:func:`acship.config.load_config`, :func:`acship.config.validate_config`), not where a saved
    run is read."""
    parts = memory_estimate(cfg)
    total = sum(parts.values())
    if available is None:
        available = available_memory()
    if available is None or total <= available:
        return
    big = max(parts, key=parts.get)
    keys = {"records": "batch, sim.duration / sim.dt, record.every",
            "weights over time": "controller.learner.actor_hidden, controller.learner.critic_hidden, record.ships",
            "noise": "batch, sim.duration / sim.dt",
            "weights": "batch, controller.learner.actor_hidden, controller.learner.critic_hidden"}[big]
    cure = {"records": "a smaller batch, a shorter sim.duration or a larger record.every",
            "weights over time": "smaller hidden layers or fewer record.ships",
            "noise": "a smaller batch or a shorter sim.duration",
            "weights": "a smaller batch or smaller hidden layers"}[big]
    raise ConfigError(f"{keys}: this run needs about {_gb(total)} of memory ({big} {_gb(parts[big])}; "
                      f"batch = {cfg.batch}, {cfg.steps} steps) and {_gb(available)} is available; allowed: a run "
                      f"that fits, e.g. {cure}")


def config_warnings(cfg) -> list[str]:
    """What a valid config does that its user may not expect, one message per key (the runner logs
    them): windows past or shorter than the run's grid, a metric window after the run's end."""
    d, T = cfg.disturbance, cfg.sim.duration
    out = _window_warnings("disturbance.deterministic_windows", d.deterministic_windows, T, cfg.sim.dt)
    out += _window_warnings("disturbance.stochastic_windows", d.stochastic_windows, T, cfg.sim.dt)
    if cfg.metrics.t_after > T:
        out.append(f"metrics.t_after = {cfg.metrics.t_after:g} s is after sim.duration = {T:g} s: "
                   "the *_after metrics have no samples (NaN)")
    return out


def check_config(cfg) -> None:
    """Every cross-field check: the core ones, then each registered one in registration order."""
    core_checks(cfg)
    for _, fn in CHECKS:
        fn(cfg)
