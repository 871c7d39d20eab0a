"""The accelerometer on the mirror base: its noise, bandwidth, latency, scale and cross-axis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from fsm_plant_sim.accelerometer import G0, Accelerometer, AccelerometerConfig
from fsm_plant_sim.errors import PlantError

DT = 2e-4


def _run(acc: Accelerometer, a: np.ndarray) -> np.ndarray:
    out = np.empty_like(a)
    for k in range(len(a)):
        out[k] = acc.reading()
        acc.push(a[k])
    return out


def test_noise_density_is_the_datasheet_figure_below_the_bandwidth() -> None:
    cfg = AccelerometerConfig(scale_error=(0.0, 0.0), cross_axis=(0.0, 0.0))
    acc = Accelerometer(config=cfg, dt=DT, seeds=(7,))
    z = _run(acc, np.zeros((200_000, 1, 2)))[:, 0, :]
    f, p = signal.welch(z, fs=1 / DT, nperseg=4096, axis=0)
    band = (f > 10) & (f < 200)
    asd_ug = np.sqrt(np.mean(p[band], axis=0)) / G0 * 1e6
    np.testing.assert_allclose(asd_ug, 22.5, rtol=0.05)
    # and it rolls off as the first-order bandwidth says (matched pole at 1 kHz)
    pole = math.exp(-2 * math.pi * 1000.0 * DT)
    h = (1 - pole) / np.abs(1 - pole * np.exp(-2j * np.pi * f * DT))
    hi = (f > 1500) & (f < 2400)
    ratio = np.mean(p[hi], axis=0) / np.mean(p[band], axis=0)
    np.testing.assert_allclose(ratio, np.mean(h[hi] ** 2) / np.mean(h[band] ** 2), rtol=0.1)


def test_latency_scale_and_cross_axis() -> None:
    cfg = AccelerometerConfig(
        noise_density_ug=0.0,
        bandwidth_hz=0.0,
        latency_samples=3,
        scale_error=(0.01, -0.02),
        cross_axis=(0.03, 0.04),
    )
    acc = Accelerometer(config=cfg, dt=DT, seeds=(0,))
    a = np.zeros((10, 1, 2))
    a[0, 0] = (1.0, 2.0)
    z = _run(acc, a)[:, 0, :]
    # the sample pushed at k is read at k + latency
    np.testing.assert_allclose(z[3], [1.01 * 1.0 + 0.03 * 2.0, 0.04 * 1.0 + 0.98 * 2.0])
    assert np.all(z[:3] == 0)
    assert np.all(z[4:] == 0)


def test_lanes_have_their_own_seeded_noise() -> None:
    a = np.zeros((1000, 2, 2))
    z1 = _run(Accelerometer(config=AccelerometerConfig(), dt=DT, seeds=(1, 2)), a)
    z2 = _run(Accelerometer(config=AccelerometerConfig(), dt=DT, seeds=(1, 2)), a)
    np.testing.assert_array_equal(z1, z2)
    assert abs(np.corrcoef(z1[:, 0, 0], z1[:, 1, 0])[0, 1]) < 0.1


@pytest.mark.parametrize(
    ('field', 'value'),
    [
        ('noise_density_ug', -1.0),
        ('latency_samples', 0),
        ('scale_error', (0.6, 0.0)),
        ('bandwidth_hz', math.nan),
    ],
)
def test_invalid_accelerometer_is_rejected(field: str, value: object) -> None:
    with pytest.raises(PlantError, match=field):
        AccelerometerConfig(**{field: value})
