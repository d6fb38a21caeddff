"""A PID controller with acceleration feed-forward, as a plugin (about 30 lines of control code).

    U = Mff eta_d_ddot + Kp e + Ki int(e) dt + Kd e_dot        (inertial frame, like every input: D4)

e = eta_d - eta with the yaw error wrapped (D15); e_dot from the backward difference of eta
(D13).  Run it:  acship simulate examples/pid.toml --out runs/pid
             or  acship simulate research/configs/case1_tdc.toml --plugin examples/pid_controller.py \\
                     --set controller.kind=pid_ff --out runs/pid
"""

from dataclasses import dataclass, field

import torch

import acship
from acship.plant.gnc import wrap_angle


@acship.register_controller("pid_ff")
class PIDFeedForward(acship.Controller):
    @dataclass
    class Params:
        kp: list = field(default_factory=lambda: [40.0, 40.0, 10.0])
        ki: list = field(default_factory=lambda: [5.0, 5.0, 1.25])
        kd: list = field(default_factory=lambda: [25.0, 25.0, 5.0])
        mff: list = field(default_factory=lambda: [25.8, 33.8, 2.76])   # ~diag(M) of the paper (D1)

    record_fields = {"e_int": (3,)}
    tensorboard_scalars = {"e_int": "control"}

    def __init__(self, params=None, h: float = 0.02):
        self.p, self.h = params or self.Params(), h

    @classmethod
    def from_config(cls, cfg, plant_params=None, seed=0):
        return cls(cls.parse_params(cfg.controller.params), cfg.sim.dt)

    def reset(self, batch, dtype, device, episode=0):
        p = self.p
        self.gains = [torch.tensor(g, dtype=dtype, device=device) for g in (p.kp, p.ki, p.kd, p.mff)]
        self.e_int = torch.zeros(batch, 3, dtype=dtype, device=device)
        self.eta_prev = None

    def act(self, k, obs, ref):
        kp, ki, kd, mff = self.gains
        eta = obs.eta
        eta_dot = torch.zeros_like(eta) if self.eta_prev is None else (eta - self.eta_prev) / self.h
        e = ref.eta_d - eta
        e = torch.cat([e[:, :2], wrap_angle(e[:, 2:3])], -1)
        U = mff * ref.eta_d_ddot + kp * e + ki * self.e_int + kd * (ref.eta_d_dot - eta_dot)
        self.e_int = self.e_int + self.h * e      # rectangle rule, after use: U_k sees the integral to t_k
        self.eta_prev = eta
        return U, {"e_int": self.e_int}
