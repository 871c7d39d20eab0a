"""Metrics as the paper defines them, spectra and Parseval."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fsm_analysis.metrics import error_metrics, mean_metrics, periodogram_cumulative, spectrum


def test_sine_metrics() -> None:
    t = np.arange(100000) / 5000.0
    a = 3e-6
    m = error_metrics(a * np.sin(2 * np.pi * 25.0 * t))  # peak falls on a sample
    assert m.max == pytest.approx(a, rel=1e-6)
    assert m.mean == pytest.approx(2 * a / math.pi, rel=1e-4)
    assert m.rms == pytest.approx(a / math.sqrt(2), rel=1e-6)


@settings(max_examples=30, deadline=None)
@given(x=arrays(np.float64, st.integers(16, 3000), elements=st.floats(-1e3, 1e3)))
def test_parseval_exact(x: np.ndarray) -> None:
    _, cum = periodogram_cumulative(x, 2e-4)
    assert math.sqrt(cum[-1]) == pytest.approx(math.sqrt(np.mean(x * x)), rel=1e-9, abs=1e-12)


def test_spectrum_peak_and_band() -> None:
    rng = np.random.default_rng(0)
    dt = 2e-4
    t = np.arange(50000) * dt
    x = 1e-6 * rng.standard_normal(t.size) + 5e-6 * np.sin(2 * np.pi * 200.0 * t)
    sp = spectrum([x], dt)
    assert sp.peak_frequency(f_min=10.0) == pytest.approx(200.0, abs=1.5)
    assert sp.peaks(1)[0] == pytest.approx(200.0, abs=1.5)
    # the tone's power sits in a narrow band around it
    assert sp.band_rms(195.0, 205.0) == pytest.approx(5e-6 / math.sqrt(2), rel=0.05)
    assert sp.cumulative_rms[-1] == pytest.approx(math.sqrt(np.mean(x * x)), rel=1e-9)
    # Welch integral is close to the variance too (not exact: windowed segments)
    assert math.sqrt(np.trapezoid(sp.psd, sp.f_hz)) == pytest.approx(np.std(x), rel=0.03)


def test_mean_over_realizations() -> None:
    m = mean_metrics([np.array([1.0, -1.0]), np.array([3.0, -3.0])])
    assert (m.max, m.mean, m.rms) == (2.0, 2.0, 2.0)
    with pytest.raises(ValueError, match='non-empty'):
        error_metrics(np.array([]))
