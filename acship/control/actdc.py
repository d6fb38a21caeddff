"""Actor-critic time-delay control (paper eq. 23; D17, D18, D27).

    U = u_TDC + G u_AC,   G = Mbar^-1 (D17 `inverse`, eq. 23) or Mbar (D17 `mbar`)

The TDC part is :class:`TDCController` unchanged, so every TDC option (D13,
D16 in particular) is available; D16 `applied` feeds the applied U back into
the TDE recursion.

A diverged ship is frozen whole: the runner's ``set_alive`` mask goes
to the learner (``learner.alive``: a dead ship takes no learning step), its
recorded weights over time are NaN from its divergence step on, like every other
recorded array, and its weights (``weights_final.npz``, checkpoints) stay those at
divergence: the controller puts a dead ship's weights back after each learner step,
so this holds for a learner that does not honour ``alive`` too.
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import ConfigError
from ..learning import build_learner
from .base import Controller, per_ship_nanmean, register_controller
from .tdc import TDCController

SATURATION = 0.95  # |a| above this counts as a saturated actor output (D17: a in (-1, 1))


@register_controller("actdc")
class ACTDCController(Controller):
    """AC-TDC (eq. 23): TDC plus the HDP actor-critic's u_AC, learning online per ship (D17-D29)."""

    record_fields = {"u_tdc": (3,), "u_ac": (3,), "J": (), "e_c": (), "e_a": (), "n_critic_steps": (),
                     "n_actor_steps": (), "rho_c": (), "rho_a": ()}
    tensorboard_scalars = {"u_tdc": "control", "u_ac": "control", "J": "learner", "e_c": "learner",
                           "e_a": "learner", "n_critic_steps": "learner", "n_actor_steps": "learner",
                           "rho_c": "learner", "rho_a": "learner"}
    learns = True

    def __init__(self, cfg, seed: int = 0):
        self.cfg = cfg
        c = cfg.controller
        self.tdc = TDCController(cfg.sim.dt, c.mbar, c.kp, c.kd, c.velocity, c.tde_recursion)
        self.lc = c.learner
        self.learner = None
        self.seed = seed
        self.frozen = False

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        """The controller of ``cfg`` (TDC gains and ``[controller.learner]``), its weights drawn from ``seed``."""
        return cls(cfg, seed)

    # ------------------------------------------------------------ episode
    def reset(self, batch, dtype, device, episode=0):
        """Start an episode of ``batch`` ships: TDC state reset, the learner built (or kept) for the batch."""
        self.tdc.reset(batch, dtype, device, episode)
        if self.learner is None or self.learner.B != batch:
            self.learner = build_learner(self.lc, batch, self.seed, dtype, device)
        self.weights_init = self.learner.export()  # the weights this episode starts from
        self.learner.reset_episode()
        self.learner.learning = not self.frozen
        self.learner.alive = self._alive = None  # every ship alive until the runner says otherwise
        self.omega_prev = None
        mbar = self.tdc.mbar
        self.gain = 1.0 / mbar if self.lc.gain == "inverse" else mbar
        # output weights over time for the recorded ships, decimated like the runner
        rec = self.cfg.record
        T = self.cfg.steps
        self._rec_ships = [s for s in rec.ships if s < batch]
        self._rec_idx = {k: i for i, k in enumerate(range(0, T, rec.every))}
        wa, wc = self.learner.output_weights()
        S = len(self._rec_ships)
        self._ships_t = torch.tensor(self._rec_ships, dtype=torch.long, device=device)
        self.Wa_t = torch.full((len(self._rec_idx), S) + tuple(wa.shape[1:]), float("nan"), dtype=dtype, device=device)
        self.Wc_t = torch.full((len(self._rec_idx), S) + tuple(wc.shape[1:]), float("nan"), dtype=dtype, device=device)

    # ------------------------------------------------------------ step
    def act(self, k, obs, ref):
        """(U_k: (B, 3), per-step outputs): u_TDC + G u_AC, after the learner's inner steps (eq. 23, D26)."""
        u_tdc, e, e_dot = self.tdc.tdc(obs, ref)
        # D18: omega = [e_x, e_x_dot, e_y, e_y_dot, e_psi, e_psi_dot]; q = [omega(t-h), omega(t)]
        omega = torch.stack([e, e_dot], -1).reshape(e.shape[0], 6)
        if self.omega_prev is None:
            self.omega_prev = omega  # omega(-h) = omega(0)
        q = torch.cat([self.omega_prev, omega], -1)
        alive = self._alive
        kept = None
        if alive is not None and not getattr(self.learner, "honours_alive", False):
            kept = [p.detach().clone() for p in self._learner_params()]
        u_ac, stats = self.learner.step(q)
        if kept is not None:  # a dead ship's weights stay those at divergence, whatever the learner did
            with torch.no_grad():
                for p, old in zip(self._learner_params(), kept):
                    p.copy_(torch.where(alive.view(-1, *([1] * (p.dim() - 1))), p, old))
        U = u_tdc + self.gain * u_ac                      # eq. 23, D17
        self.tdc.commit(u_tdc, U)
        self.omega_prev = omega
        i = self._rec_idx.get(k)
        if i is not None and self._rec_ships:
            wa, wc = self.learner.output_weights()
            wa, wc = wa.detach()[self._ships_t], wc.detach()[self._ships_t]
            if alive is not None:  # NaN from the divergence step on, as the runner records every array
                dead = ~alive[self._ships_t].view(-1, 1, 1)
                wa, wc = wa.masked_fill(dead, float("nan")), wc.masked_fill(dead, float("nan"))
            self.Wa_t[i] = wa
            self.Wc_t[i] = wc
        info = {"u_tdc": u_tdc, "u_ac": u_ac, **stats}
        wa, wc = self.learner.output_weights()
        info["weights"] = {self._out_name("a"): wa.detach(), self._out_name("c"): wc.detach()}
        return U, info

    def applied(self, k, U_applied, saturated) -> None:
        """D16 `applied`: the TDC part remembers the input the actuators delivered."""
        self.tdc.applied(k, U_applied, saturated)

    def set_alive(self, alive) -> None:
        """The (B,) bool of live ships: a diverged ship's weights freeze."""
        self._alive = alive
        if self.learner is not None:
            self.learner.alive = alive

    def _learner_params(self) -> list:
        return [*self.learner.actor.parameters(), *self.learner.critic.parameters()]

    def _out_name(self, net: str) -> str:
        n = (self.learner.actor if net == "a" else self.learner.critic).n_layers
        return f"W_{net}{n}"

    # ------------------------------------------------------------ outputs
    def extras(self) -> dict:
        """The initial and final weights (files) and the recorded weights over time (arrays)."""
        final = self.learner.export()
        return {
            "weights_files": {"weights_init.npz": self.weights_init, "weights_final.npz": final},
            "arrays": {f"{self._out_name('a')}_t": self.Wa_t.cpu().numpy(),
                       f"{self._out_name('c')}_t": self.Wc_t.cpu().numpy(),
                       "weights_ships": np.asarray(self._rec_ships, dtype=np.int64)},
            "learner_implementation": self.learner.implementation,
        }

    def metrics_extra(self) -> dict:
        """No extra per-ship metrics (the learner's are recorded per step)."""
        return {}

    @classmethod
    def derived_metrics(cls, cfg, arrays: dict) -> dict:
        """``actor_saturation``: the fraction of samples and axes with |u_AC| > 0.95 action_scale
        (network actor, D17: a in (-1, 1)); a diverged ship gets NaN, as D31's metrics do."""
        ln = cfg.controller.learner
        if "u_ac" not in arrays or ln.actor != "network" or ln.action_scale <= 0:
            return {}
        u = np.asarray(arrays["u_ac"], dtype=np.float64)
        sat = np.where(np.isfinite(u), (np.abs(u) > SATURATION * ln.action_scale).astype(float), np.nan)
        return {"actor_saturation": per_ship_nanmean(sat, arrays.get("diverged_step"))}

    # ------------------------------------------------------------ learning state
    def set_learning(self, on: bool) -> None:
        """Learning on or off (``evaluate --frozen``)."""
        self.frozen = not on
        if self.learner is not None:
            self.learner.learning = on

    def state_dict(self) -> dict:
        """Every ship's weights (W_a1 ..., as (B, in, out) tensors), each optimizer's ``state_dict()``
        (its param groups hold the D28 rate and counter) and the counter itself (for the .npz twin)."""
        ln = self.learner
        return {"weights": {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in ln.export().items()},
                "optimizer": ln.optimizer_state(), "k_global": int(ln.k_global)}

    def load_state_dict(self, state: dict) -> None:
        """A checkpoint of this batch, or of one ship (broadcast to every ship of the batch)."""
        weights = {k: np.asarray(v) for k, v in state["weights"].items()}
        for k, v in weights.items():
            if v.ndim != 3 or v.dtype.kind not in "biuf":
                raise ConfigError(f"{k}: expected per-ship weights of shape (ships, in, out) as numbers, got "
                                  f"shape {v.shape} of {v.dtype}")
        B_ck = next(iter(weights.values())).shape[0]
        if B_ck != self.learner.B:
            if B_ck != 1:
                raise ConfigError(f"batch: the checkpoint holds {B_ck} ships; evaluate with --batch {B_ck} "
                                  "(or train one ship to broadcast it)")
            weights = {k: np.repeat(v, self.learner.B, axis=0) for k, v in weights.items()}
        self.learner.load(weights)
        if state.get("optimizer"):  # the D28 schedule comes back from the optimizers' param groups
            self.learner.load_optimizer_state(state["optimizer"])
        else:  # an .npz twin or an older checkpoint: the counter alone
            self.learner.k_global = int(state.get("k_global", 0))
