"""Source configs, the block type, and the coupling into an input-equivalent disturbance."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import fsm_vibration
from fsm_vibration import (
    G0,
    Coupling,
    MountConfig,
    PsdProfile,
    ReplayConfig,
    Tone,
    VibrationConfig,
    VibrationSource,
    get_profile,
)
from fsm_vibration.errors import NyquistError, ProfileError, VibrationError

DT = 1.0 / 5000.0


def test_defaults_are_the_paper_setup() -> None:
    config = VibrationConfig()
    assert config.profile == 'paper-table'
    assert config.mount == MountConfig(f_n_hz=22.0, zeta=0.05)
    assert config.seed == 0
    assert config.resolved_profile() is get_profile('paper-table')


def test_rms_override_and_profile_object_and_file(tmp_path: Path) -> None:
    config = VibrationConfig(profile='airborne', rms_g=2.0)
    assert config.resolved_profile().rms_g() == pytest.approx(2.0)
    own = PsdProfile(breakpoints=((10.0, 0.01), (100.0, 0.01)), name='mine')
    assert VibrationConfig(profile=own).resolved_profile() is own
    path = tmp_path / 'p.csv'
    path.write_text('10,0.01\n100,0.01\n')
    source = VibrationSource(config=VibrationConfig(profile=path, mount=None), dt=DT)
    assert source.profile.breakpoints == own.breakpoints


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'profile': ''}, 'profile must be'),
        ({'profile': 3}, 'profile must be'),
        ({'rms_g': 0.0}, 'rms_g'),
        ({'rms_g': math.inf}, 'rms_g'),
        ({'tones': (1.0,)}, 'Tone instances'),
        ({'mount': 'soft'}, 'MountConfig'),
        ({'seed': -3}, 'seed'),
        ({'seed': True}, 'seed'),
        ({'resolution_hz': -1.0}, 'resolution_hz'),
    ],
)
def test_invalid_vibration_config(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(VibrationError, match=match):
        VibrationConfig(**kwargs)  # type: ignore[arg-type]


def test_config_is_frozen_and_keyword_only() -> None:
    config = VibrationConfig(tones=[Tone(frequency_hz=50.0, amplitude_g=1.0)])  # type: ignore[arg-type]
    assert isinstance(config.tones, tuple)
    with pytest.raises(AttributeError):
        config.seed = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        VibrationConfig('paper-table')  # type: ignore[call-arg]
    with pytest.raises(VibrationError, match='replay path'):
        ReplayConfig(path='')


def test_source_errors_are_early_and_typed() -> None:
    with pytest.raises(ProfileError, match='unknown vibration profile'):
        VibrationSource(config=VibrationConfig(profile='nope'), dt=DT)
    with pytest.raises(NyquistError, match='Nyquist'):
        VibrationSource(config=VibrationConfig(profile='airborne'), dt=1e-3)
    with pytest.raises(VibrationError, match='dt'):
        VibrationSource(config=VibrationConfig(), dt=0.0)


def test_block_shapes_and_units() -> None:
    source = VibrationSource(config=VibrationConfig(), dt=DT, n_axes=2)
    block = source.next(100)
    assert block.table.shape == block.mirror.shape == (100, 2)
    assert len(block) == 100
    assert block.table.dtype == np.float64
    # m/s^2: the 5 g table has an RMS near 49 m/s^2.
    assert 20.0 < float(np.std(source.generate(50_000).table)) / 1.0 < 80.0
    assert G0 == 9.80665


def test_coupling_maps_x_to_tip_and_y_to_tilt() -> None:
    coupling = Coupling(gain=(2e-3, -5e-4))
    accel = np.array([[1.0, 10.0, 99.0], [-2.0, 4.0, 99.0]])
    np.testing.assert_allclose(coupling.disturbance(accel), [[2e-3, -5e-3], [-4e-3, -2e-3]])
    np.testing.assert_allclose(coupling.disturbance([3.0, 4.0]), [6e-3, -2e-3])
    stack = np.ones((4, 5, 2))
    assert coupling.disturbance(stack).shape == (4, 5, 2)
    assert Coupling(gain=[1, 2]).gain == (1.0, 2.0)  # type: ignore[arg-type]


@pytest.mark.parametrize('gain', [(1.0,), (1.0, math.nan), 'ab', None])
def test_invalid_coupling(gain: object) -> None:
    with pytest.raises(VibrationError, match='coupling gain'):
        Coupling(gain=gain)  # type: ignore[arg-type]


def test_coupling_rejects_short_vectors() -> None:
    with pytest.raises(VibrationError, match='at least 2 components'):
        Coupling(gain=(1.0, 1.0)).disturbance(np.zeros((3, 1)))


def test_public_api_is_exported() -> None:
    for name in fsm_vibration.__all__:
        assert hasattr(fsm_vibration, name), name
    assert fsm_vibration.__doc__
    assert 'vibration' in fsm_vibration.__doc__.splitlines()[0]
