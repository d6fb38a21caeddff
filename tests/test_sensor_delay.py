"""Sensor delay and a lower measurement rate, on a hand-worked case (acship.estimation.sensors)."""

import pytest
import torch

from acship.config.load import config_from_dict
from acship.errors import ConfigError
from acship.estimation.observers import build_sensor_observer
from acship.estimation.sensors import Sensors, delay_steps
from acship.plant.cybership2 import ShipParams

D = torch.float64


def eta_at(k: int) -> torch.Tensor:
    """The ship's true position at step k: [k, 10 k, 0.01 k] (one ship)."""
    return torch.tensor([[float(k), 10.0 * k, 0.01 * k]], dtype=D)


def test_hand_worked_delay_and_rate():
    """d = 2, a sample every m = 3 steps, no noise.  Held sample at step j: eta(3 floor(j / 3)).
    Output at k: held(max(k - 2, 0)):
        k       0  1  2  3  4  5  6  7  8  9
        k - 2   -  -  0  1  2  3  4  5  6  7
        x out   0  0  0  0  0  3  3  3  6  6
        fresh   T  F  F  F  F  T  F  F  T  F   (sample j arrives at j + 2; the sample of step 0 is
                                                 reported at k = 0 and not flagged again at k = 2)."""
    s = Sensors([0.0, 0.0, 0.0], steps=9, rate_divisor=3, delay_steps=2)
    s.reset(1)
    out = [s.measure(k, eta_at(k)) for k in range(10)]
    x = [z[0, 0].item() for z, _ in out]
    fresh = [bool(f[0]) for _, f in out]
    assert x == [0, 0, 0, 0, 0, 3, 3, 3, 6, 6]
    assert fresh == [True, False, False, False, False, True, False, False, True, False]
    assert out[5][0][0].tolist() == pytest.approx([3.0, 30.0, 0.03], abs=1e-15)


def test_delay_without_rate_is_a_shift():
    """d = 3, every step sampled: z_out(k) = z(k - 3) for k >= 3 and z(0) before."""
    s = Sensors([0.0, 0.0, 0.0], steps=8, delay_steps=3)
    s.reset(1)
    x = [s.measure(k, eta_at(k))[0][0, 0].item() for k in range(9)]
    assert x == [0, 0, 0, 0, 1, 2, 3, 4, 5]


def test_delayed_sensor_reports_the_same_noisy_samples_late():
    g = torch.Generator().manual_seed(1)
    eta = [torch.randn(4, 3, generator=g, dtype=D) for _ in range(21)]
    a = Sensors([0.05, 0.05, 0.02], steps=20, rate_divisor=2, dropout=0.2, seed=5)
    b = Sensors([0.05, 0.05, 0.02], steps=20, rate_divisor=2, dropout=0.2, seed=5, delay_steps=4)
    a.reset(4)
    b.reset(4)
    za = [a.measure(k, eta[k]) for k in range(21)]
    zb = [b.measure(k, eta[k]) for k in range(21)]
    for k in range(21):
        j = max(k - 4, 0)
        assert torch.equal(zb[k][0], za[j][0])
        if k > 4:
            assert torch.equal(zb[k][1], za[j][1])


def test_config_key_and_rounding():
    assert delay_steps(0.05, 0.02) == 3          # 2.5 steps: half a step rounds up
    assert delay_steps(0.01, 0.02) == 1
    assert delay_steps(0.0, 0.02) == 0
    cfg = config_from_dict({"sensors": {"enabled": True, "sigma_p": 0.0, "sigma_psi_deg": 0.0, "delay": 0.04},
                            "sim": {"duration": 0.2}})
    obs = build_sensor_observer(cfg, ShipParams.build())
    assert obs.sensors.delay_steps == 2
    with pytest.raises(ConfigError, match=r"sensors.delay: -0.1 is out of range; allowed \[0.0, inf\]"):
        config_from_dict({"sensors": {"delay": -0.1}})
    with pytest.raises(ConfigError, match=r"sensors.delay: 0.005 s rounds to 0 control steps \(sim.dt = 0.02 s\)"):
        config_from_dict({"sensors": {"delay": 0.005}})
    with pytest.raises(ValueError, match="sensors.delay: expected a whole number of control steps >= 0"):
        Sensors([0.0, 0.0, 0.0], steps=3, delay_steps=-1)
