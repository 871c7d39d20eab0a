"""Fixed-block streaming shared by the synthetic and the replayed sources.

The bitwise streaming guarantee rests on one rule: every computation (noise draws, FFT
convolution, tones, mount filter, interpolation) happens on fixed internal blocks whose
boundaries depend only on the configuration, never on the caller's request sizes. A request
only slices the buffered blocks, so `next(3)`, `next(1000)` and one `generate(N)` return the
same floats to the last bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from fsm_vibration.errors import VibrationError

FloatArray = NDArray[np.float64]


def check_dt(dt: float) -> float:
    """`dt` as a float; rejects non-finite and non-positive sample times."""
    if isinstance(dt, bool) or not isinstance(dt, int | float | np.floating | np.integer):
        msg = f'dt must be a number of seconds, got {type(dt).__name__}'
        raise VibrationError(msg)
    value = float(dt)
    if not math.isfinite(value) or value <= 0.0:
        msg = f'dt must be a finite sample time > 0 s, got {dt!r}'
        raise VibrationError(msg)
    return value


def check_count(n: int, what: str = 'n') -> int:
    """A sample count as an int >= 0 (bools and floats are rejected, not truncated)."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        msg = f'{what} must be an integer sample count, got {type(n).__name__}'
        raise VibrationError(msg)
    if n < 0:
        msg = f'{what} must be >= 0, got {n}'
        raise VibrationError(msg)
    return int(n)


def check_n_axes(n_axes: int) -> int:
    """The number of axes as an int >= 1."""
    if isinstance(n_axes, bool) or not isinstance(n_axes, int | np.integer) or n_axes < 1:
        msg = f'n_axes must be an integer >= 1, got {n_axes!r}'
        raise VibrationError(msg)
    return int(n_axes)


class BlockQueue:
    """Serves arbitrary request sizes from a producer of fixed internal blocks.

    `produce()` returns the next block, shape (rows, width). Requests copy slices of those
    blocks and never recompute anything. A finite stream (a non-looping replay) checks the
    samples left before it asks, so the producer is never called past the end.
    """

    def __init__(self, produce: Callable[[], FloatArray], width: int) -> None:
        self._produce = produce
        self._width = width
        self._block: FloatArray = np.empty((0, width))
        self._offset = 0

    def take(self, n: int) -> FloatArray:
        """The next `n` rows, shape (n, width)."""
        n = check_count(n)
        pieces: list[FloatArray] = []
        have = 0
        while have < n:
            if self._offset == self._block.shape[0]:
                self._block, self._offset = self._produce(), 0
                continue
            step = min(n - have, self._block.shape[0] - self._offset)
            pieces.append(self._block[self._offset : self._offset + step])
            self._offset += step
            have += step
        if not pieces:
            return np.empty((0, self._width))
        return pieces[0].copy() if len(pieces) == 1 else np.concatenate(pieces, axis=0)
