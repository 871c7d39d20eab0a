"""Mount transmissibility: analytic values, discrete response, streamed mirror RMS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, signal

from fsm_vibration import (
    G0,
    MountConfig,
    MountFilter,
    PsdProfile,
    VibrationConfig,
    VibrationSource,
    get_profile,
    mirror_ms_g2,
    mirror_rms_g,
)
from fsm_vibration.errors import NyquistError, VibrationError

FS = 5000.0
DT = 1.0 / FS


def test_analytic_transmissibility_known_values() -> None:
    mount = MountConfig(f_n_hz=22.0, zeta=0.05)
    assert complex(mount.transmissibility(0.0)) == 1.0
    # At resonance T = 1 - j/(2 zeta): |T| = sqrt(1 + 4 zeta^2) / (2 zeta) = 10.05.
    t_n = complex(mount.transmissibility(22.0))
    assert t_n == pytest.approx(1.0 - 1j / 0.1, rel=1e-12)
    # Crossover to isolation at sqrt(2) f_n, whatever the damping.
    assert abs(complex(mount.transmissibility(22.0 * math.sqrt(2.0)))) == pytest.approx(1.0)
    r = 10.0
    expected = math.sqrt((1 + (2 * 0.05 * r) ** 2) / ((1 - r**2) ** 2 + (2 * 0.05 * r) ** 2))
    assert abs(complex(mount.transmissibility(220.0))) == pytest.approx(expected, rel=1e-12)


def test_discrete_response_matches_analytic() -> None:
    mount = MountConfig()
    b, a = mount.discrete(DT)
    f = np.linspace(0.1, 500.0, 5000)
    _, h = signal.freqz(b, a, worN=f, fs=FS)
    t = mount.transmissibility(f)
    rel = np.abs(h / t - 1.0)
    # Within 1 % (complex, so magnitude and phase) up to 270 Hz, where |T| is -40 dB ...
    assert rel[f <= 270.0].max() < 0.01
    # ... and up to 500 Hz it is exactly T times the linear-interpolation droop sinc^2(f dt)
    # of the triangle-hold discretization (3.3 % at 500 Hz, where |T| = -46 dB).
    np.testing.assert_allclose(h, t * np.sinc(f * DT) ** 2, rtol=1e-3)
    # In absolute terms (fraction of the table input) the error stays below 0.1 %.
    assert np.abs(h - t).max() < 1e-3
    assert np.sum(b) / np.sum(a) == pytest.approx(1.0, rel=1e-12)  # DC gain
    # Poles are exact: z = exp(p dt) for the continuous poles p.
    wn, z = mount.omega_n, mount.zeta
    exact = np.exp(DT * wn * (-z + 1j * math.sqrt(1 - z * z)))
    poles = np.roots(a)
    assert np.min(np.abs(poles - exact)) < 1e-12
    assert np.min(np.abs(poles - np.conj(exact))) < 1e-12


def test_mirror_rms_frequency_domain_against_dense_quadrature() -> None:
    mount = MountConfig()
    for name in ('paper-table', 'airborne'):
        profile = get_profile(name)
        f = np.concatenate(
            (
                np.linspace(profile.f_min_hz, 60.0, 400_001),
                np.linspace(60.0, profile.f_max_hz, 200_001)[1:],
            )
        )
        ref = integrate.trapezoid(profile.psd(f) * np.abs(mount.transmissibility(f)) ** 2, f)
        assert mirror_ms_g2(profile, mount) == pytest.approx(ref, rel=1e-6), name
    paper = mirror_rms_g(get_profile('paper-table'), mount)
    assert paper == pytest.approx(1.786, abs=0.001)  # paper: 1.8 g at the FSM


def test_narrow_profile_at_resonance_is_amplified_by_t_squared() -> None:
    mount = MountConfig()
    profile = PsdProfile(breakpoints=((21.99, 1.0), (22.01, 1.0)))
    ratio = mirror_ms_g2(profile, mount) / profile.mean_square_g2()
    assert ratio == pytest.approx(abs(complex(mount.transmissibility(22.0))) ** 2, rel=1e-4)


def test_streamed_mirror_rms_matches_prediction() -> None:
    source = VibrationSource(config=VibrationConfig(profile='paper-table', seed=11), dt=DT)
    block = source.generate(2**20)
    table_rms = float(np.sqrt(np.mean((block.table / G0) ** 2)))
    mirror_rms = float(np.sqrt(np.mean((block.mirror / G0) ** 2)))
    assert table_rms == pytest.approx(5.0, rel=0.02)
    # The mirror RMS sits in a 2 Hz wide resonance: 210 s x 2 axes give about 1 % scatter.
    assert mirror_rms == pytest.approx(
        mirror_rms_g(get_profile('paper-table'), MountConfig()), rel=0.05
    )
    # Through the mount the spectrum peaks at f_n.
    f, pxx = signal.welch(block.mirror[:, 0], fs=FS, nperseg=8192)
    assert f[np.argmax(pxx)] == pytest.approx(22.0, abs=1.0)


def test_mount_is_stationary_from_sample_zero() -> None:
    source = VibrationSource(config=VibrationConfig(profile='paper-table', seed=5), dt=DT)
    mirror = source.generate(2**18).mirror / G0
    # The first decay time (0.145 s) is as energetic as the rest: no start transient from 0.
    head = np.sqrt(np.mean(mirror[:2000] ** 2))
    tail = np.sqrt(np.mean(mirror[50_000:] ** 2))
    assert 0.6 < head / tail < 1.6


def test_mount_filter_streams_and_starts_in_steady_state() -> None:
    filt = MountFilter(MountConfig(), dt=DT, n_axes=2)
    x = np.random.default_rng(0).standard_normal((5000, 2))
    whole = filt.process(x)
    filt.reset()
    parts = np.concatenate([filt.process(x[:1234]), filt.process(x[1234:])])
    np.testing.assert_allclose(parts, whole, rtol=0, atol=1e-12)
    filt.reset(initial=np.array([9.80665, -1.0]))
    held = filt.process(np.tile([9.80665, -1.0], (100, 1)))
    np.testing.assert_allclose(held, np.tile([9.80665, -1.0], (100, 1)), rtol=1e-12)
    assert filt.warmup_samples == math.ceil(10 / (0.05 * 2 * math.pi * 22.0) * FS)
    with pytest.raises(VibrationError, match='shape'):
        filt.process(np.zeros((10, 3)))


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'f_n_hz': 0.0}, 'natural frequency'),
        ({'f_n_hz': math.inf}, 'natural frequency'),
        ({'zeta': 0.0}, 'damping ratio'),
        ({'zeta': math.nan}, 'damping ratio'),
    ],
)
def test_invalid_mount(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(VibrationError, match=match):
        MountConfig(**kwargs)


def test_mount_resonance_above_nyquist() -> None:
    with pytest.raises(NyquistError, match='mount resonance'):
        MountConfig(f_n_hz=3000.0).discrete(DT)


def test_overdamped_mount_decays_with_its_slow_pole() -> None:
    mount = MountConfig(f_n_hz=10.0, zeta=2.0)
    slow = mount.omega_n * (2.0 - math.sqrt(3.0))
    assert mount.decay_time_s == pytest.approx(1.0 / slow)
