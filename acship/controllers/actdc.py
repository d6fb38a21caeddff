"""Actor-critic time-delay control (paper eq. 23; D17, D18, D27).

    U = u_TDC + G u_AC,   G = Mbar^-1 (D17 `inverse`, eq. 23) or Mbar (D17 `mbar`)

The TDC part is :class:`TDCController` unchanged, so every TDC option (D13,
D16 in particular) is available; D16 `applied` feeds the applied U back into
the TDE recursion.
"""

from __future__ import annotations

import numpy as np
import torch

from ..learner import build_learner
from .base import Controller, register_controller
from .tdc import TDCController


@register_controller("actdc")
class ACTDCController(Controller):
    record_fields = {"u_tdc": (3,), "u_ac": (3,), "J": (), "e_c": (), "e_a": (), "n_critic_steps": (),
                     "n_actor_steps": (), "rho_c": (), "rho_a": ()}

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
        return cls(cfg, seed)

    # ------------------------------------------------------------ episode
    def reset(self, batch, dtype, device, episode=0):
        self.tdc.reset(batch, dtype, device, episode)
        if self.learner is None or self.learner.B != batch:
            self.learner = build_learner(self.lc, batch, self.seed, dtype, device)
        self.weights_init = self.learner.export()  # the weights this episode starts from
        self.learner.reset_episode()
        self.learner.learning = not self.frozen
        self.omega_prev = None
        mbar = self.tdc.mbar
        self.gain = 1.0 / mbar if self.lc.gain == "inverse" else mbar
        # output weights over time for the recorded ships (issue 3), decimated like the runner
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
        u_tdc, e, e_dot = self.tdc.tdc(obs, ref)
        # D18: omega = [e_x, e_x_dot, e_y, e_y_dot, e_psi, e_psi_dot]; q = [omega(t-h), omega(t)]
        omega = torch.stack([e, e_dot], -1).reshape(e.shape[0], 6)
        if self.omega_prev is None:
            self.omega_prev = omega  # omega(-h) = omega(0)
        q = torch.cat([self.omega_prev, omega], -1)
        u_ac, stats = self.learner.step(q)
        U = u_tdc + self.gain * u_ac                      # eq. 23, D17
        self.tdc.commit(u_tdc, U)
        self.omega_prev = omega
        i = self._rec_idx.get(k)
        if i is not None and self._rec_ships:
            wa, wc = self.learner.output_weights()
            self.Wa_t[i] = wa.detach()[self._ships_t]
            self.Wc_t[i] = wc.detach()[self._ships_t]
        info = {"u_tdc": u_tdc, "u_ac": u_ac, **stats}
        wa, wc = self.learner.output_weights()
        info["weights"] = {self._out_name("a"): wa.detach(), self._out_name("c"): wc.detach()}
        return U, info

    def _out_name(self, net: str) -> str:
        n = (self.learner.actor if net == "a" else self.learner.critic).n_layers
        return f"W_{net}{n}"

    # ------------------------------------------------------------ outputs
    def extras(self) -> dict:
        final = self.learner.export()
        return {
            "weights_files": {"weights_init.npz": self.weights_init, "weights_final.npz": final},
            "arrays": {f"{self._out_name('a')}_t": self.Wa_t.cpu().numpy(),
                       f"{self._out_name('c')}_t": self.Wc_t.cpu().numpy(),
                       "weights_ships": np.asarray(self._rec_ships, dtype=np.int64)},
            "learner_implementation": self.learner.implementation,
        }

    def metrics_extra(self) -> dict:
        return {}
