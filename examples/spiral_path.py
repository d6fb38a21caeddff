"""A custom reference path as a plugin: an outward spiral with analytic derivatives (D10's form).

    x_d = x0 + (r0 + a t) cos(w t),   y_d = y0 + (r0 + a t) sin(w t),   psi_d = psi0 + psi_rate t

Run it:  acship simulate research/configs/case1_tdc.toml --plugin examples/spiral_path.py \\
             --set path.kind=spiral --set "path.params={r0 = 2.0, a = 0.1}" --out runs/spiral
"""

import math
from dataclasses import dataclass

import torch

import acship


@acship.register_path("spiral")
@dataclass
class Spiral(acship.ReferencePath):
    r0: float = 2.0
    a: float = 0.1          # radial speed, m/s
    omega: float = math.pi / 15.0
    x0: float = 0.0
    y0: float = 0.0

    def xy(self, t):
        r, w, a = self.r0 + self.a * t, self.omega, self.a
        c, s = torch.cos(w * t), torch.sin(w * t)
        # d/dt (r c) = a c - r w s ;  d2/dt2 (r c) = -2 a w s - r w^2 c   (and the same with c <-> s)
        return ((self.x0 + r * c, a * c - r * w * s, -2 * a * w * s - r * w * w * c),
                (self.y0 + r * s, a * s + r * w * c, 2 * a * w * c - r * w * w * s))
