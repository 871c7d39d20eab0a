"""Plant simulator: saturation, noise statistics, quantization, streaming reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fsm_plant_sim import MirrorPlant, PlantConfig, SensorConfig
from fsm_plant_sim.errors import PlantError
from fsm_plant_sim.parameters import CORE_SPECS, plant_config_from_params, plant_params

DT = 2e-4


def test_noise_rms_and_whiteness() -> None:
    sigma = 1.6e-6
    plant = MirrorPlant(
        config=PlantConfig(sensor=SensorConfig(noise_rms=sigma)), dt=DT, seeds=(3, 4)
    )
    y = np.array([plant.step(np.zeros((2, 2))).copy() for _ in range(20000)])
    assert np.std(y) == pytest.approx(sigma, rel=0.02)
    x = y[:, 0, 0]
    lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert abs(lag1) < 0.03
    # lanes and axes are independent streams
    assert abs(np.corrcoef(y[:, 0, 0], y[:, 1, 0])[0, 1]) < 0.03
    assert abs(np.corrcoef(y[:, 0, 0], y[:, 0, 1])[0, 1]) < 0.03


def test_coloured_noise_keeps_rms_and_correlates() -> None:
    sigma = 2e-6
    cfg = PlantConfig(sensor=SensorConfig(noise_rms=sigma, noise_color_hz=50.0))
    plant = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    x = np.array([plant.step(np.zeros((1, 2)))[0, 0] for _ in range(60000)])
    assert np.std(x) == pytest.approx(sigma, rel=0.08)
    a = math.exp(-2 * math.pi * 50.0 * DT)
    assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(a, abs=0.01)


def test_quantization() -> None:
    q = 1e-6
    cfg = PlantConfig(sensor=SensorConfig(noise_rms=3e-6, quantization=q))
    plant = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    for _ in range(200):
        y = plant.step(np.zeros((1, 2)))
        assert np.allclose(y / q, np.round(y / q), atol=1e-9)


def test_saturation_counts_and_limits() -> None:
    cfg = PlantConfig(
        sensor=SensorConfig(noise_rms=0.0, latency_samples=0), command_latency_samples=0
    )
    plant = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    ref = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    for _ in range(50):
        plant.step(np.full((1, 2), 1e6))
        ref.step(np.full((1, 2), 10.0))
    assert plant.saturated_samples == 100
    assert np.array_equal(plant.theta, ref.theta)
    assert np.all(plant.applied == 10.0)


def test_non_finite_command_holds_last_value() -> None:
    cfg = PlantConfig(sensor=SensorConfig(noise_rms=0.0))
    plant = MirrorPlant(config=cfg, dt=DT, seeds=(0,))
    plant.step(np.array([[1.0, -1.0]]))
    plant.step(np.array([[math.nan, math.inf]]))
    assert plant.applied.tolist() == [[1.0, -1.0]]
    assert np.all(np.isfinite(plant.theta))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), split=st.integers(1, 5000))
def test_same_seed_same_noise_any_stepping(seed: int, split: int) -> None:
    """Lane j of a multi-lane plant equals a single-lane plant with the same seed, bitwise."""
    cfg = PlantConfig()
    many = MirrorPlant(config=cfg, dt=DT, seeds=(seed + 1, seed))
    one = MirrorPlant(config=cfg, dt=DT, seeds=(seed,))
    u = np.zeros((2, 2))
    for _ in range(min(split, 600)):
        many.step(u)
        one.step(u[:1])
        assert np.array_equal(many.measured[1], one.measured[0])
    one.reset()
    other = MirrorPlant(config=cfg, dt=DT, seeds=(seed + 7,))
    assert not np.array_equal(one.measured, other.measured)


def test_disturbance_shape_is_checked() -> None:
    plant = MirrorPlant(config=PlantConfig(), dt=DT, seeds=(0,))
    with pytest.raises(PlantError, match='disturbance must have shape'):
        plant.step(np.zeros((1, 2)), np.zeros(3))
    with pytest.raises(PlantError, match='seeds'):
        MirrorPlant(config=PlantConfig(), dt=DT, seeds=(-1,))


def test_params_round_trip() -> None:
    cfg = PlantConfig(
        gain_error=0.1,
        coupling=(1e-3, 2e-3),
        sensor=SensorConfig(noise_rms=1e-6, bandwidth_hz=800.0),
    )
    flat = plant_params(cfg)
    assert set(flat) == {s.name for s in CORE_SPECS}
    assert plant_config_from_params(flat) == cfg
    with pytest.raises(PlantError, match='unknown plant parameter'):
        plant_config_from_params({'nope': 1})
    with pytest.raises(PlantError, match='equal lengths'):
        plant_config_from_params({'resonance_hz': [900.0], 'resonance_zeta': []})
    with pytest.raises(PlantError, match='gain_error'):
        plant_config_from_params({'gain_error': -2.0})
