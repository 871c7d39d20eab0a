"""PSD profiles: exact integrals against quadrature, interpolation, files, named profiles."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from fsm_vibration import (
    MountConfig,
    PsdProfile,
    get_profile,
    load_profile,
    mirror_rms_g,
    profile_names,
)
from fsm_vibration.errors import ProfileError, VibrationError


def reference_psd(breakpoints: tuple[tuple[float, float], ...], f: float) -> float:
    """Independent log-log interpolation: the power law through the enclosing breakpoints."""
    for (f1, p1), (f2, p2) in itertools.pairwise(breakpoints):
        if f1 <= f <= f2:
            return p1 * math.pow(f / f1, math.log(p2 / p1) / math.log(f2 / f1))
    return 0.0


def quad_ms(breakpoints: tuple[tuple[float, float], ...], lo: float, hi: float) -> float:
    fs = [f for f, _ in breakpoints if lo < f < hi]
    value, _ = integrate.quad(
        lambda f: reference_psd(breakpoints, f), lo, hi, points=fs or None, limit=200, epsrel=1e-11
    )
    return float(value)


SLOPE_MINUS_ONE = ((10.0, 1.0), (100.0, 0.1), (1000.0, 0.1))  # first segment exactly 1/f
PROFILES_UNDER_TEST = [
    ((20.0, 0.04), (1000.0, 0.04), (2000.0, 0.01)),
    ((5.0, 1e-4), (40.0, 0.05), (41.0, 0.05), (400.0, 1e-3)),
    ((1.0, 2.0), (3.0, 1e-6)),
    SLOPE_MINUS_ONE,
    ((10.0, 0.01), (20.0, 0.0100001), (30.0, 0.02)),
]


@pytest.mark.parametrize('bps', PROFILES_UNDER_TEST)
def test_rms_matches_numerical_integration(bps: tuple[tuple[float, float], ...]) -> None:
    profile = PsdProfile(breakpoints=bps)
    expected = quad_ms(bps, bps[0][0], bps[-1][0])
    assert profile.mean_square_g2() == pytest.approx(expected, rel=1e-9)
    assert profile.rms_g() == pytest.approx(math.sqrt(expected), rel=1e-9)


def test_slope_minus_one_is_the_logarithm() -> None:
    profile = PsdProfile(breakpoints=SLOPE_MINUS_ONE)
    # 1/f from 10 Hz: integral p1 f1 ln(f2/f1) = 10 ln 10; then flat 0.1 over 900 Hz.
    assert profile.mean_square_g2(10.0, 100.0) == pytest.approx(10.0 * math.log(10.0), rel=1e-13)
    assert profile.mean_square_g2() == pytest.approx(10.0 * math.log(10.0) + 90.0, rel=1e-13)


@settings(max_examples=60, deadline=None)
@given(
    freqs=st.lists(
        st.floats(min_value=1.0, max_value=3000.0), min_size=2, max_size=6, unique=True
    ).map(sorted),
    levels=st.lists(st.floats(min_value=1e-6, max_value=1.0), min_size=6, max_size=6),
    band=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)).map(sorted),
)
def test_band_integral_matches_quadrature(
    freqs: list[float], levels: list[float], band: list[float]
) -> None:
    if any(b / a < 1.05 for a, b in itertools.pairwise(freqs)):
        return  # near-coincident breakpoints (huge slopes) make quad, not the closed form, weak
    bps = tuple(zip(freqs, levels, strict=False))
    profile = PsdProfile(breakpoints=bps)
    lo = freqs[0] * (freqs[-1] / freqs[0]) ** band[0]
    hi = freqs[0] * (freqs[-1] / freqs[0]) ** band[1]
    expected = quad_ms(bps, lo, hi) if hi > lo else 0.0
    assert profile.mean_square_g2(lo, hi) == pytest.approx(expected, rel=1e-7)


def test_log_log_interpolation_at_known_points() -> None:
    profile = PsdProfile(breakpoints=((10.0, 0.01), (100.0, 1.0), (1000.0, 1.0), (2000.0, 0.25)))
    # +20 dB/decade on the first segment: a decade of frequency, two decades of PSD.
    assert profile.psd(10.0) == pytest.approx(0.01, rel=1e-12)
    assert profile.psd(math.sqrt(10.0) * 10.0) == pytest.approx(0.1, rel=1e-12)
    assert profile.psd(50.0) == pytest.approx(0.01 * 5.0**2, rel=1e-12)
    assert profile.psd(500.0) == pytest.approx(1.0, rel=1e-12)
    # f^-2 on the last segment: half a factor of two in f is a factor 2 in PSD.
    assert profile.psd(1000.0 * math.sqrt(2.0)) == pytest.approx(0.5, rel=1e-12)
    assert profile.psd(2000.0) == pytest.approx(0.25, rel=1e-12)
    assert profile.psd(9.999) == 0.0
    assert profile.psd(2000.001) == 0.0
    got = profile.psd(np.array([1.0, 10.0, 31.6227766016838, 5000.0]))
    np.testing.assert_allclose(got, [0.0, 0.01, 0.1, 0.0], rtol=1e-12)
    assert profile.slopes_db_per_octave[1] == 0.0
    assert profile.slopes_db_per_octave[2] == pytest.approx(-10 * math.log10(4.0), rel=1e-12)


def test_scaled_and_truncated() -> None:
    base = PsdProfile(breakpoints=((20.0, 0.04), (1000.0, 0.04), (2000.0, 0.01)), name='x')
    scaled = base.scaled_to(2.0)
    assert scaled.rms_g() == pytest.approx(2.0, rel=1e-13)
    assert scaled.psd(500.0) / base.psd(500.0) == pytest.approx(4.0 / base.rms_g() ** 2)
    cut = base.truncated(1500.0)
    assert cut.f_max_hz == 1500.0
    assert cut.mean_square_g2() == pytest.approx(base.mean_square_g2(None, 1500.0), rel=1e-12)
    assert base.truncated(3000.0) is base
    with pytest.raises(ProfileError, match='band starts'):
        base.truncated(10.0)
    with pytest.raises(ProfileError, match='target RMS'):
        base.scaled_to(0.0)


@pytest.mark.parametrize(
    ('bps', 'match'),
    [
        (((10.0, 1.0),), 'at least 2'),
        (((10.0, 1.0), (10.0, 2.0)), 'strictly increase'),
        (((20.0, 1.0), (10.0, 2.0)), 'strictly increase'),
        (((0.0, 1.0), (10.0, 2.0)), 'frequency must be finite and > 0'),
        (((1.0, 1.0), (10.0, 0.0)), 'PSD must be finite and > 0'),
        (((1.0, math.nan), (10.0, 1.0)), 'PSD must be finite'),
        (((1.0, 1.0), (math.inf, 1.0)), 'frequency must be finite'),
        (((1.0, 1.0, 3.0), (10.0, 1.0)), 'pair of numbers'),
        ('10,1', 'sequence of'),
    ],
)
def test_invalid_breakpoints(bps: object, match: str) -> None:
    with pytest.raises(ProfileError, match=match):
        PsdProfile(breakpoints=bps)  # type: ignore[arg-type]


def test_errors_are_value_errors() -> None:
    assert issubclass(ProfileError, VibrationError)
    assert issubclass(VibrationError, ValueError)


# -- files --------------------------------------------------------------------------------


def test_csv_round_trip(tmp_path: Path) -> None:
    path = tmp_path / 'spec.csv'
    path.write_text(
        '# my table spec\nfrequency_hz, psd_g2_per_hz\n10, 0.001\n100, 0.05  # plateau\n\n'
        '500,0.05\n2000, 0.002\n'
    )
    profile = load_profile(path)
    assert profile.name == 'spec'
    assert profile.breakpoints == ((10.0, 0.001), (100.0, 0.05), (500.0, 0.05), (2000.0, 0.002))
    ws = tmp_path / 'ws.txt'
    ws.write_text('10 0.001\n100 0.05\n')
    assert load_profile(ws).breakpoints == ((10.0, 0.001), (100.0, 0.05))


def test_yaml_round_trip(tmp_path: Path) -> None:
    path = tmp_path / 'spec.yaml'
    path.write_text(
        'name: rig-7\ndescription: measured on rig 7\nbreakpoints:\n'
        '  - [20, 0.04]\n  - [1000, 0.04]\n  - [2000, 0.01]\n'
    )
    profile = get_profile(str(path))
    assert (profile.name, profile.description) == ('rig-7', 'measured on rig 7')
    assert profile.breakpoints == ((20.0, 0.04), (1000.0, 0.04), (2000.0, 0.01))
    assert get_profile(path) == profile


@pytest.mark.parametrize(
    ('name', 'content', 'match'),
    [
        ('a.csv', '', 'no breakpoints'),
        ('a.csv', 'f,psd\n', 'no breakpoints'),
        ('a.csv', '10,1\nx,2\n', r'a\.csv:2: not a number'),
        ('a.csv', '10,1,3\n20,1,3\n', 'expected 2 columns'),
        ('a.csv', '10,1\n5,1\n', 'strictly increase'),
        ('a.csv', '10,1\n20,nan\n', 'PSD must be finite'),
        ('a.yaml', 'breakpoints: [[10, 1]]\n', 'at least 2'),
        ('a.yaml', '- [10, 1]\n', 'mapping with a `breakpoints`'),
        ('a.yaml', 'breakpoints: [[10, 1], [20, 1]]\nunits: g\n', 'unknown keys'),
        ('a.yaml', 'breakpoints: [[10, 1], [20, 1]\n', 'not valid YAML'),
        ('a.json', '{}', 'unknown format'),
    ],
)
def test_bad_profile_files(tmp_path: Path, name: str, content: str, match: str) -> None:
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(ProfileError, match=match):
        load_profile(path)


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match='cannot read profile file'):
        get_profile(str(tmp_path / 'nope.csv'))
    with pytest.raises(ProfileError, match=r'unknown vibration profile .*paper-table'):
        get_profile('paper_table')


# -- named profiles -------------------------------------------------------------------------


def test_registry_names_and_alias() -> None:
    assert {'paper-table', 'airborne', 'mil-std-810h-cat24'} <= set(profile_names())
    assert get_profile('mil-std-810h-cat24') is get_profile('airborne')
    for name in profile_names():
        profile = get_profile(name)
        assert profile.description, name
        assert profile.f_min_hz >= 5.0
        assert profile.f_max_hz <= 2000.0


def test_paper_table_profile() -> None:
    profile = get_profile('paper-table')
    assert profile.rms_g() == pytest.approx(5.0, rel=1e-12)
    # Stated rule: +6 dB/oct 5-50 Hz, flat 50-300 Hz, -6 dB/oct to 2000 Hz.
    assert [f for f, _ in profile.breakpoints] == [5.0, 50.0, 300.0, 2000.0]
    np.testing.assert_allclose(profile.slopes_db_per_octave, [6.0, 0.0, -6.0], atol=1e-12)
    # Paper section 5.1: 5 g at the table, 1.8 g at the FSM behind the fixture.
    assert mirror_rms_g(profile, MountConfig()) == pytest.approx(1.8, rel=0.02)
    # Mean level on the plateau above the roll-off's, and a modest level at the 22 Hz mount.
    assert profile.mean_square_g2(50, 300) / 250 > 5 * profile.mean_square_g2(300, 2000) / 1700
    assert profile.psd(22.0) < 0.25 * profile.psd(100.0)


def test_airborne_profile_is_mil_std_810h_category_24() -> None:
    profile = get_profile('airborne')
    assert profile.psd(20.0) == pytest.approx(0.04)
    assert profile.psd(1000.0) == pytest.approx(0.04)
    assert profile.psd(2000.0) == pytest.approx(0.04 / 10**0.6, rel=1e-12)  # -6 dB/oct
    assert profile.rms_g() == pytest.approx(7.7, abs=0.01)
    assert 'MIL-STD-810H' in profile.description
    assert 'Category 24' in profile.description
