"""Discrete building blocks: Tustin-discretized filters as vectorized biquad cascades."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from fsm_control.errors import ConfigError

FloatArray = NDArray[np.float64]


def lowpass_pole(cutoff_hz: float, dt: float) -> float:
    """Pole of the first-order low-pass y_k = a y_{k-1} + (1 - a) x_k (matched pole)."""
    return math.exp(-2.0 * math.pi * cutoff_hz * dt)


def tustin_sos(
    num: Sequence[float] | FloatArray,
    den: Sequence[float] | FloatArray,
    dt: float,
    *,
    prewarp_hz: float | None = None,
) -> FloatArray:
    """Continuous num/den (highest power first) -> second-order sections by Tustin.

    With `prewarp_hz` the bilinear map is exact at that frequency, which keeps a filter's
    cutoff where it was designed even when it is a sizeable fraction of the Nyquist frequency.
    """
    z, p, k = signal.tf2zpk(np.asarray(num, float), np.asarray(den, float))
    if prewarp_hz is None:
        fs = 1.0 / dt
    else:
        w0 = 2.0 * math.pi * prewarp_hz
        if not 0 < w0 * dt < math.pi:
            msg = f'prewarp frequency {prewarp_hz} Hz must lie below the Nyquist frequency'
            raise ConfigError(msg)
        fs = w0 / (2.0 * math.tan(w0 * dt / 2.0))
    zd, pd, kd = signal.bilinear_zpk(z, p, k, fs)
    if np.any(np.abs(pd) >= 1.0):
        msg = 'discretized filter is unstable (a pole on or outside the unit circle)'
        raise ConfigError(msg)
    return np.asarray(signal.zpk2sos(zd, pd, kd), dtype=float)


def sos_dc_gain(sos: FloatArray) -> float:
    """Gain of a section cascade at z = 1."""
    return float(np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)))


class SosFilter:
    """Biquad cascade (transposed direct form II) applied elementwise to arrays of `shape`.

    The states live in one array `state` of shape (sections, 2, *shape) so that the owner can
    snapshot, restore and probe them with the rest of its state.
    """

    def __init__(self, sos: FloatArray, shape: tuple[int, ...]) -> None:
        sos = np.asarray(sos, dtype=float)
        if sos.ndim != 2 or sos.shape[1] != 6:
            msg = f'sos must have shape (n, 6), got {sos.shape}'
            raise ConfigError(msg)
        # Normalise a0 = 1 and keep plain floats: scalar * array is the fastest numpy path.
        sos = sos / sos[:, 3:4]
        self.sos = sos
        self._coef = [tuple(float(c) for c in row) for row in sos]
        self.state = np.zeros((len(sos), 2, *shape))
        # Views of the two state rows of each section (the state array is only ever mutated in
        # place, so they stay valid), and a scratch array.
        self._rows = [(self.state[i, 0], self.state[i, 1]) for i in range(len(sos))]
        self._tmp = np.zeros(shape)

    def step(self, x: FloatArray) -> FloatArray:
        """Filter one sample (per element) and advance the state; returns a new array."""
        tmp = self._tmp
        y = x
        for (b0, b1, b2, _a0, a1, a2), (s0, s1) in zip(self._coef, self._rows, strict=True):
            out = y * b0  # out = b0 y + s0
            out += s0
            np.multiply(out, a1, out=tmp)  # s0 = b1 y - a1 out + s1
            np.multiply(y, b1, out=s0)
            s0 -= tmp
            s0 += s1
            np.multiply(out, a2, out=tmp)  # s1 = b2 y - a2 out
            np.multiply(y, b2, out=s1)
            s1 -= tmp
            y = out
        return y

    def set_steady(self, x: FloatArray) -> FloatArray:
        """Put every section at its DC steady state for a constant input `x`; return output."""
        y = np.asarray(x, dtype=float)
        for i, (b0, b1, b2, _a0, a1, a2) in enumerate(self._coef):
            g = (b0 + b1 + b2) / (1.0 + a1 + a2)
            out = g * y
            self.state[i, 1] = b2 * y - a2 * out
            self.state[i, 0] = b1 * y - a1 * out + self.state[i, 1]
            y = out
        return y

    @property
    def dc_gain(self) -> float:
        """Gain at DC."""
        return sos_dc_gain(self.sos)
