"""Reference paths (D10): analytic derivatives against central differences, hand values,
and a user-defined path registered here and run without touching the runner."""

import math
from dataclasses import dataclass

import pytest
import torch

from acship.config import ConfigError, load_config
from acship.engine.runner import simulate
from acship.plant.paths import PATHS, Path, build_path, register_path

F64 = torch.float64


@register_path("test_spiral")
@dataclass
class Spiral(Path):
    """x_d = (r0 + rate t) cos(omega t), y_d = (r0 + rate t) sin(omega t): written for this test."""

    r0: float = 1.0
    rate: float = 0.1
    omega: float = 0.5

    def xy(self, t):
        rho, w = self.r0 + self.rate * t, self.omega
        c, s = torch.cos(w * t), torch.sin(w * t)
        a = self.rate
        return ((rho * c, a * c - rho * w * s, -2 * a * w * s - rho * w * w * c),
                (rho * s, a * s + rho * w * c, 2 * a * w * c - rho * w * w * s))


ALL = ["circle", "sine", "line", "figure8", "test_spiral"]
PARAMS = {"line": {"speed": 0.3, "course": 0.4, "psi_rate": 0.05}, "test_spiral": {"rate": 0.2}}


@pytest.mark.parametrize("kind", ALL)
def test_derivatives_match_central_differences(kind):
    path = PATHS[kind].from_params(PARAMS.get(kind, {}))
    t = torch.linspace(0.0, 30.0, 61, dtype=F64)
    d = 1e-5
    p, pd, pdd = path.evaluate(t)
    p_plus, pd_plus, _ = path.evaluate(t + d)
    p_minus, pd_minus, _ = path.evaluate(t - d)
    fd1 = (p_plus - p_minus) / (2 * d)                      # O(d^2) truncation ~ 1e-10
    fd2 = (pd_plus - pd_minus) / (2 * d)
    assert torch.allclose(pd, fd1, rtol=0, atol=1e-8)
    assert torch.allclose(pdd, fd2, rtol=0, atol=1e-8)
    d2 = 1e-3                                               # second difference of eta_d itself
    fdd = (path.evaluate(t + d2)[0] - 2 * p + path.evaluate(t - d2)[0]) / d2 ** 2
    assert torch.allclose(pdd, fdd, rtol=0, atol=1e-5)
    assert p.shape == pd.shape == pdd.shape == (61, 3)


def test_circle_hand_values():
    # eq. 54: x_d = 5 cos(pi t / 15), y_d = 5 sin(pi t / 15), psi_d = 0.01 pi t
    p, pd, pdd = build_path(load_config(None).path).evaluate(torch.tensor([0.0, 7.5], dtype=F64))
    assert p[0].tolist() == pytest.approx([5.0, 0.0, 0.0], abs=1e-15)
    assert p[1].tolist() == pytest.approx([0.0, 5.0, 0.075 * math.pi], abs=1e-14)
    assert pd[0].tolist() == pytest.approx([0.0, 5 * math.pi / 15, 0.01 * math.pi], abs=1e-15)
    assert pdd[0].tolist() == pytest.approx([-5 * (math.pi / 15) ** 2, 0.0, 0.0], abs=1e-15)


def test_sine_hand_values():
    # case 2: x_d = 3, y_d = 5 sin(pi t / 15), psi_d = 0.01 pi t
    path = PATHS["sine"]()
    p, pd, pdd = path.evaluate(torch.tensor([0.0, 7.5], dtype=F64))
    assert p[0].tolist() == pytest.approx([3.0, 0.0, 0.0], abs=1e-15)
    assert p[1].tolist() == pytest.approx([3.0, 5.0, 0.075 * math.pi], abs=1e-14)
    assert pd[0].tolist() == pytest.approx([0.0, math.pi / 3, 0.01 * math.pi], abs=1e-15)
    assert pdd[1].tolist() == pytest.approx([0.0, -5 * (math.pi / 15) ** 2, 0.0], abs=1e-15)


def test_line_and_figure8_hand_values():
    p, pd, _ = PATHS["line"](speed=0.5, course=math.pi / 2).evaluate(torch.tensor([2.0], dtype=F64))
    assert p[0].tolist() == pytest.approx([0.0, 1.0, 0.0], abs=1e-15)       # default psi_rate 0
    assert pd[0].tolist() == pytest.approx([0.0, 0.5, 0.0], abs=1e-15)
    p, _, _ = PATHS["figure8"]().evaluate(torch.tensor([3.75], dtype=F64))  # omega t = pi / 4
    assert p[0, :2].tolist() == pytest.approx([5 * math.sqrt(0.5), 2.5], abs=1e-14)


def test_user_path_through_config_and_runner():
    cfg = load_config(None, ["path.kind=test_spiral", "path.params={rate = 0.2, r0 = 2.0}",
                             "sim.duration=0.1"])
    assert isinstance(build_path(cfg.path), Spiral)
    res = simulate(cfg)
    # eta(0) = eta_d(0) = (r0, 0, 0) (D11)
    assert res.arrays["eta"][0, 0].tolist() == pytest.approx([2.0, 0.0, 0.0], abs=1e-15)
    assert res.arrays["eta_d"][5, 0].tolist() == pytest.approx(
        [2.02 * math.cos(0.05), 2.02 * math.sin(0.05), 0.001 * math.pi], abs=1e-14)


def test_bad_path_kind_and_params():
    with pytest.raises(ConfigError, match=r"path.kind: 'spiral' is not allowed; allowed values: .*'circle'"):
        load_config(None, ["path.kind=spiral"])
    with pytest.raises(ConfigError, match=r"unknown key 'path.params.radius' for path 'sine'; "
                                          r"allowed keys: psi0, psi_rate, x0, amplitude, omega"):
        load_config(None, ["path.kind=sine", "path.params={radius = 3}"])
    with pytest.raises(ConfigError, match=r"path.params.radius: expected a finite number, got 'big'"):
        load_config(None, ['path.params={radius = "big"}'])
