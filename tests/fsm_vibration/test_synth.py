"""Synthesized random vibration: PSD and RMS against the profile, tones, FIR, band checks."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy import integrate, signal

from fsm_vibration import G0, PsdProfile, RandomVibration, Tone, design_fir, get_profile
from fsm_vibration.errors import NyquistError, VibrationError

FS = 5000.0
DT = 1.0 / FS
N_LONG = 2**20  # 210 s at 5 kHz


def fractional_octave_bands(lo: float, hi: float, per_octave: int) -> list[tuple[float, float]]:
    ratio = 2.0 ** (1.0 / per_octave)
    edges = [lo]
    while edges[-1] * ratio < hi * 0.999:
        edges.append(edges[-1] * ratio)
    edges.append(hi)
    return list(itertools.pairwise(edges))


def band_power(f: NDArray[np.float64], pxx: NDArray[np.float64], lo: float, hi: float) -> float:
    """Integral of a Welch PSD over [lo, hi], each bin covering f_k +- df/2 (partial overlap)."""
    df = f[1] - f[0]
    overlap = np.clip(np.minimum(f + df / 2, hi) - np.maximum(f - df / 2, lo), 0.0, None)
    return float(np.sum(pxx * overlap))


def welch_g2(x_ms2: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One-sided Welch PSD [g^2/Hz], averaged over the axes."""
    f, pxx = signal.welch(x_ms2 / G0, fs=FS, nperseg=8192, axis=0)
    return f, pxx.mean(axis=1)


@pytest.fixture(scope='module', params=['paper-table', 'airborne'])
def long_run(request: pytest.FixtureRequest) -> tuple[PsdProfile, NDArray[np.float64]]:
    profile = get_profile(request.param)
    synth = RandomVibration(profile, dt=DT, n_axes=2, seed=7)
    return profile, synth.generate(N_LONG)


@pytest.mark.parametrize('per_octave', [1, 3])
def test_welch_psd_matches_profile_per_band(
    long_run: tuple[PsdProfile, NDArray[np.float64]], per_octave: int
) -> None:
    profile, x = long_run
    f, pxx = welch_g2(x)
    bands = fractional_octave_bands(profile.f_min_hz, profile.f_max_hz, per_octave)
    if per_octave == 3:
        # The first third-octave (5-6.3 Hz: 2 design bins) is within the ~1 Hz resolution of
        # the band edge, where the profile jumps from 0; it holds about 75 % of its power.
        bands = bands[1:]
    for lo, hi in bands:
        # Target band power by quadrature of the profile's own log-log interpolation.
        target, _ = integrate.quad(profile.psd, lo, hi, limit=200)
        measured = band_power(f, pxx, lo, hi)
        assert measured == pytest.approx(target, rel=0.10), f'{profile.name} {lo:g}-{hi:g} Hz'


def test_rms_matches_profile(long_run: tuple[PsdProfile, NDArray[np.float64]]) -> None:
    profile, x = long_run
    rms = np.sqrt(np.mean((x / G0) ** 2, axis=0))
    np.testing.assert_allclose(rms, profile.rms_g(), rtol=0.02)
    assert abs(float(np.mean(x))) < 0.01 * profile.rms_g() * G0
    # Nothing outside the band: below 0.5 f_min and above 1.1 f_max the PSD is leakage only.
    f, pxx = welch_g2(x)
    peak = pxx.max()
    assert pxx[(f > 1.1 * profile.f_max_hz)].max() < 1e-4 * peak
    assert pxx[(f > 0) & (f < 0.5 * profile.f_min_hz)].max() < 1e-3 * peak


def test_fir_is_linear_phase_and_carries_the_profile_energy() -> None:
    profile = get_profile('paper-table')
    taps = design_fir(profile, dt=DT)
    assert len(taps) % 2 == 1
    assert len(taps) >= FS / 1.0  # <= 1 Hz design resolution at 5 kHz
    np.testing.assert_array_equal(taps, taps[::-1])
    assert float(np.sum(taps**2)) == pytest.approx(profile.mean_square_g2(), rel=1e-12)
    # |H|^2 * 2/fs is the output PSD for unit white noise: the profile inside the band.
    probe = np.array([12.0, 22.0, 50.0, 120.0, 300.0, 900.0, 1800.0])
    _, h = signal.freqz(taps, worN=probe, fs=FS)
    np.testing.assert_allclose(np.abs(h) ** 2 * 2.0 / FS, profile.psd(probe), rtol=0.01)


def test_tone_shows_up_with_its_frequency_amplitude_and_phase() -> None:
    profile = get_profile('paper-table').scaled_to(0.2)  # quiet floor under a 1.5 g tone
    tone = Tone(frequency_hz=137.5, amplitude_g=1.5, phase_rad=0.7, axes=(1,))
    synth = RandomVibration(profile, dt=DT, n_axes=2, seed=3, tones=(tone,))
    x = synth.generate(2**17) / G0
    k = np.arange(x.shape[0])
    # Lock-in at the tone frequency: 2 mean(x e^{-j w t}) is the complex amplitude of a sine
    # A sin(w t + phi) = A cos(w t + phi - pi/2).
    z = 2.0 * np.mean(x * np.exp(-2j * np.pi * tone.frequency_hz * DT * k)[:, None], axis=0)
    assert abs(z[1]) == pytest.approx(1.5, rel=0.01)
    assert np.angle(z[1]) + np.pi / 2 == pytest.approx(0.7, abs=0.01)
    assert abs(z[0]) < 0.02  # the tone is on axis 1 only
    f, pxx = signal.welch(x[:, 1], fs=FS, nperseg=8192)
    assert f[np.argmax(pxx)] == pytest.approx(137.5, abs=FS / 8192)


def test_tone_phase_is_kept_over_long_indices() -> None:
    tone = Tone(frequency_hz=123.456, amplitude_g=1.0)
    synth = RandomVibration(
        get_profile('airborne').scaled_to(1e-9), dt=DT, n_axes=1, seed=0, tones=(tone,)
    )
    x = synth.generate(3 * synth.block_size)[:, 0] / G0
    k = np.arange(x.shape[0])
    np.testing.assert_allclose(x, np.sin(2 * math.pi * 123.456 * DT * k), atol=1e-8)


def test_band_above_nyquist_is_an_error() -> None:
    airborne = get_profile('airborne')  # 20-2000 Hz
    with pytest.raises(NyquistError, match=r'partly above the Nyquist frequency 1000 Hz'):
        RandomVibration(airborne, dt=1 / 2000.0)
    with pytest.raises(NyquistError, match='entirely above'):
        RandomVibration(airborne, dt=1 / 30.0)
    cut = RandomVibration(airborne.truncated(1000.0), dt=1 / 2000.0)
    assert cut.profile.f_max_hz == 1000.0
    with pytest.raises(NyquistError, match='tone at 2500 Hz'):
        RandomVibration(airborne, dt=DT, tones=(Tone(frequency_hz=2500.0, amplitude_g=1.0),))


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'dt': 0.0}, 'dt must be a finite sample time'),
        ({'dt': math.nan}, 'dt must be a finite sample time'),
        ({'dt': DT, 'n_axes': 0}, 'n_axes'),
        ({'dt': DT, 'seed': -1}, 'seed must be an integer'),
        ({'dt': DT, 'seed': 1.5}, 'seed must be an integer'),
        ({'dt': DT, 'resolution_hz': 0.0}, 'resolution_hz'),
        ({'dt': DT, 'tones': (Tone(frequency_hz=10.0, amplitude_g=1.0, axes=(2,)),)}, 'axes'),
    ],
)
def test_invalid_synth_arguments(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(VibrationError, match=match):
        RandomVibration(get_profile('paper-table'), **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'frequency_hz': 0.0, 'amplitude_g': 1.0}, 'frequency'),
        ({'frequency_hz': 10.0, 'amplitude_g': -1.0}, 'amplitude'),
        ({'frequency_hz': 10.0, 'amplitude_g': 1.0, 'phase_rad': math.inf}, 'phase'),
        ({'frequency_hz': 10.0, 'amplitude_g': 1.0, 'axes': ()}, 'axes'),
        ({'frequency_hz': 10.0, 'amplitude_g': 1.0, 'axes': (-1,)}, 'axes'),
    ],
)
def test_invalid_tones(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(VibrationError, match=match):
        Tone(**kwargs)  # type: ignore[arg-type]


def test_next_rejects_bad_counts() -> None:
    synth = RandomVibration(get_profile('paper-table'), dt=DT)
    assert synth.next(0).shape == (0, 2)
    for bad in (-1, 1.0, True):
        with pytest.raises(VibrationError, match='n must be'):
            synth.next(bad)  # type: ignore[arg-type]
