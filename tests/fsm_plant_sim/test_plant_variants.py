"""Per-lane plant variants: each lane is its own mirror, as a single-lane plant (to rounding)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fsm_plant_sim import MirrorPlant, PlantConfig, Resonance, SensorConfig
from fsm_plant_sim.errors import PlantError

DT = 2e-4
BASE = PlantConfig()


def _drive(plant: MirrorPlant, u: np.ndarray, d: np.ndarray, cols: list[int]) -> np.ndarray:
    """Step with commands/disturbances of the lanes `cols`; (steps, lanes, axes, 3) outputs."""
    out = []
    for k in range(u.shape[0]):
        dk = d[k][:, cols] if d.ndim == 4 else d[k, cols]
        plant.step(u[k, cols], dk)
        out.append(np.stack([plant.measured, plant.theta, plant.velocity], axis=-1))
    return np.array(out)


def _compare_lanes(configs: list[PlantConfig], seeds: list[int], *, substeps: bool) -> None:
    rng = np.random.default_rng(5)
    n, lanes = 400, len(configs)
    u = rng.normal(0.0, 3.0, (n, lanes, 2))  # large enough to saturate now and then
    d = (
        rng.normal(0.0, 0.5, (n, BASE.substeps, lanes, 2))
        if substeps
        else rng.normal(0.0, 0.5, (n, lanes, 2))
    )
    many = MirrorPlant(config=BASE, dt=DT, seeds=seeds, lane_configs=configs)
    got = _drive(many, u, d, list(range(lanes)))
    for j, (cfg, seed) in enumerate(zip(configs, seeds, strict=True)):
        one = MirrorPlant(config=cfg, dt=DT, seeds=(seed,))
        want = _drive(one, u, d, [j])
        # To rounding: a shared model is one matrix product (BLAS), lanes with their own
        # matrices one contraction (einsum); each sums the same five products its own way.
        diff = np.abs(got[:, j] - want[:, 0]).max()
        assert diff <= 1e-14 * max(1.0, np.abs(want).max()), f'lane {j} differs by {diff:.3g}'


@pytest.mark.parametrize('substeps', [False, True])
def test_each_lane_equals_its_single_lane_plant(substeps: bool) -> None:
    configs = [
        replace(BASE, gain_error=0.3, command_latency_samples=2),
        replace(BASE, damping_error=-0.4, sensor=replace(BASE.sensor, noise_rms=0.0)),
        replace(BASE, stiffness_error=0.1, sensor=replace(BASE.sensor, noise_rms=5e-6)),
        replace(BASE, command_latency_samples=0, sensor=replace(BASE.sensor, latency_samples=2)),
    ]
    _compare_lanes(configs, [3, 3, 4, 9], substeps=substeps)


def test_padding_is_exact_for_an_extra_mode() -> None:
    """A lane with a 900 Hz mode (two more states) beside one without: each its own run."""
    with_mode = replace(BASE, resonances=(Resonance(f_hz=900.0, zeta=0.02),))
    small, big = MirrorPlant(config=BASE, dt=DT), MirrorPlant(config=with_mode, dt=DT)
    assert big.model.n_states == small.model.n_states + 2
    _compare_lanes([BASE, with_mode], [0, 1], substeps=False)
    _compare_lanes([with_mode, BASE], [0, 1], substeps=True)


def test_lanes_with_the_same_config_equal_the_shared_model() -> None:
    rng = np.random.default_rng(1)
    u = rng.normal(0.0, 1.0, (200, 2, 2))
    d = rng.normal(0.0, 0.2, (200, 2, 2))
    shared = MirrorPlant(config=BASE, dt=DT, seeds=(0, 1))
    lanes = MirrorPlant(config=BASE, dt=DT, seeds=(0, 1), lane_configs=[BASE, BASE])
    want, got = _drive(shared, u, d, [0, 1]), _drive(lanes, u, d, [0, 1])
    assert np.abs(got - want).max() <= 1e-14 * np.abs(want).max()  # to rounding (see above)
    assert not np.array_equal(want, np.zeros_like(want))


def test_lanes_must_share_rate_limits_and_sensor_format() -> None:
    with pytest.raises(PlantError, match='one config per lane'):
        MirrorPlant(config=BASE, dt=DT, seeds=(0, 1), lane_configs=[BASE])
    for other in (
        replace(BASE, substeps=2),
        replace(BASE, command_limit=5.0),
        replace(BASE, sensor=SensorConfig(quantization=1e-7)),
        replace(BASE, sensor=SensorConfig(noise_color_hz=50.0)),
    ):
        with pytest.raises(PlantError, match='must share'):
            MirrorPlant(config=BASE, dt=DT, seeds=(0, 1), lane_configs=[BASE, other])


def test_set_noise_rms_turns_noise_on_and_off() -> None:
    quiet = replace(BASE, sensor=replace(BASE.sensor, noise_rms=0.0))
    for lane_configs in (None, [quiet]):
        plant = MirrorPlant(config=quiet, dt=DT, seeds=(0,), lane_configs=lane_configs)
        plant.step(np.zeros((1, 2)))
        assert np.array_equal(plant.measured, plant.measured_clean)
        plant.set_noise_rms(2e-6)
        y = np.array([plant.step(np.zeros((1, 2))).copy() for _ in range(4000)])
        assert np.std(y) == pytest.approx(2e-6, rel=0.05)
        with pytest.raises(PlantError):
            plant.set_noise_rms(-1.0)
