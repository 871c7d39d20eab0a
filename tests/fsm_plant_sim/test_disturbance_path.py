"""From the base's motion to the disturbance of each period."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy import signal

from fsm_plant_sim import PlantConfig
from fsm_plant_sim.config import Resonance
from fsm_plant_sim.disturbance import DisturbancePath

DT = 2e-4
K = (0.002, 0.003)


def test_the_default_is_the_gain_held_over_the_period() -> None:
    path = DisturbancePath(config=PlantConfig(coupling=K), dt=DT, lanes=2)
    assert path.plain
    a = np.array([[1.0, 2.0], [3.0, -4.0]])
    np.testing.assert_array_equal(path.period(a), a * np.array(K))


def test_the_linear_hold_interpolates_within_the_period() -> None:
    cfg = PlantConfig(coupling=K, disturbance_hold='linear', substeps=4)
    path = DisturbancePath(config=cfg, dt=DT, lanes=1)
    d = path.period(np.array([[1.0, 0.0]]), np.array([[2.0, 4.0]]))
    # sub-step midpoints 1/8, 3/8, 5/8, 7/8 of the way to the next sample
    frac = (np.arange(4) + 0.5) / 4
    np.testing.assert_allclose(d[:, 0, 0], K[0] * (1 + frac))
    np.testing.assert_allclose(d[:, 0, 1], K[1] * 4 * frac)


def test_the_path_mode_is_the_second_order_system_it_names() -> None:
    f_p, zeta = 35.0, 0.3
    cfg = PlantConfig(coupling=(1.0, 1.0), coupling_path=Resonance(f_hz=f_p, zeta=zeta), substeps=4)
    path = DisturbancePath(config=cfg, dt=DT, lanes=1)
    n = 20000
    for f in (5.0, 35.0, 120.0):
        a = np.sin(2 * np.pi * f * DT * np.arange(n))
        d = np.array([path.period(np.array([[ak, 0.0]]))[:, 0, 0].mean() for ak in a])
        path.reset()
        # steady state against the continuous H(s) (a ZOH at the sub-step: small phase shift)
        w = 2 * math.pi * f
        h = signal.freqs(
            [w * w * 0 + (2 * math.pi * f_p) ** 2],
            [1, 2 * zeta * 2 * math.pi * f_p, (2 * math.pi * f_p) ** 2],
            worN=[w],
        )[1][0]
        tail = slice(n // 2, None)
        got = np.sqrt(2 * np.mean(d[tail] ** 2))
        assert abs(got - abs(h)) < 0.01 * abs(h), f


def test_the_rotation_adds_what_the_accelerometer_does_not_see() -> None:
    cfg = replace(PlantConfig(coupling=K), rotation_coupling=(0.5, 0.25), substeps=2)
    path = DisturbancePath(config=cfg, dt=DT, lanes=1)
    assert not path.plain
    d = path.period(np.array([[1.0, 1.0]]), None, np.array([[2.0, 4.0]]))
    np.testing.assert_allclose(d[:, 0], np.broadcast_to([K[0] + 1.0, K[1] + 1.0], (2, 2)))
