"""Tustin second-order sections and the vectorized biquad cascade."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from fsm_control.blocks import SosFilter, lowpass_pole, sos_dc_gain, tustin_sos
from fsm_control.errors import ConfigError

DT = 2e-4


def test_lowpass_pole() -> None:
    assert lowpass_pole(1000.0, DT) == pytest.approx(math.exp(-2 * math.pi * 0.2))
    assert lowpass_pole(0.0, DT) == 1.0


@pytest.mark.parametrize('prewarp', [None, 300.0])
def test_tustin_matches_scipy_bilinear(prewarp) -> None:
    wq = 2 * math.pi * 300.0
    num = [wq**3]
    den = np.poly([-wq, -wq, -wq])
    sos = tustin_sos(num, den, DT, prewarp_hz=prewarp)
    fs = 1 / DT if prewarp is None else wq / (2 * math.tan(wq * DT / 2))
    b, a = signal.bilinear(num, den, fs=fs)
    w = np.linspace(0.0, math.pi * 0.99, 50)
    _, h_sos = signal.sosfreqz(sos, worN=w)
    _, h_ba = signal.freqz(b, a, worN=w)
    np.testing.assert_allclose(h_sos, h_ba, rtol=1e-9, atol=1e-12)
    assert sos_dc_gain(sos) == pytest.approx(1.0)
    if prewarp is not None:  # exact at the prewarp frequency: |(1/(1+j))^3| = 2^-1.5
        _, h = signal.sosfreqz(sos, worN=[2 * math.pi * prewarp * DT])
        _, hc = signal.freqs(num, den, worN=[wq])
        assert h[0] == pytest.approx(hc[0], rel=1e-12)


def test_tustin_rejects_bad_prewarp() -> None:
    with pytest.raises(ConfigError, match='below the Nyquist frequency'):
        tustin_sos([1.0], [1.0, 1.0], DT, prewarp_hz=2500.0)


def test_sos_filter_matches_sosfilt_elementwise() -> None:
    sos = tustin_sos([1.0, 0.0, 4e5], np.poly([-300.0, -700.0, -2000.0, -5000.0]) / 1e3, DT)
    assert len(sos) == 2
    filt = SosFilter(sos, (3, 2))
    x = np.random.default_rng(0).standard_normal((400, 3, 2))
    y = np.array([filt.step(xk) for xk in x])
    np.testing.assert_allclose(y, signal.sosfilt(sos, x, axis=0), rtol=1e-12, atol=1e-15)
    assert filt.dc_gain == pytest.approx(sos_dc_gain(sos))


def test_set_steady_is_the_dc_steady_state() -> None:
    sos = tustin_sos([2.0e4], [1.0, 200.0, 1.0e4], DT)
    filt = SosFilter(sos, (2,))
    x = np.array([0.3, -1.0])
    out = filt.set_steady(x)
    np.testing.assert_allclose(out, filt.dc_gain * x)
    for _ in range(5):
        np.testing.assert_allclose(filt.step(x), out, rtol=1e-12)


def test_step_returns_new_arrays() -> None:
    filt = SosFilter(tustin_sos([1.0], [1e-3, 1.0], DT), (2,))
    a = filt.step(np.ones(2))
    b = filt.step(np.ones(2))
    assert a is not b
    assert not np.shares_memory(a, filt.state)
    assert not np.shares_memory(b, filt.state)
