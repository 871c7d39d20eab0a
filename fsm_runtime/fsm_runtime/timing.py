"""Loop statistics the nodes report in their diagnostics, over the whole run.

A histogram of 1-us bins (up to `RANGE_S`, beyond it one overflow bin and the exact maximum)
costs one array increment per sample, so the plant can time every 5-kHz tick without sorting
anything, and the percentiles cover every sample since the start, not a recent window (a
cumulative sum of 20 001 bins per diagnostics message: tens of microseconds).
"""

from __future__ import annotations

import math
import time
from typing import Final

import numpy as np

#: Bin width [s] and the span of the histogram; longer intervals land in the last bin.
BIN_S: Final = 1e-6
RANGE_S: Final = 0.02


class IntervalStats:
    """Intervals or latencies (seconds) of a whole run: count, mean, max, percentiles."""

    def __init__(self) -> None:
        self._bins = np.zeros(round(RANGE_S / BIN_S) + 1, dtype=np.int64)
        self._top = len(self._bins) - 1
        self.count = 0
        self._sum = 0.0
        self._max = 0.0
        self._last: float | None = None

    @property
    def last(self) -> float | None:
        """Time of the previous tick (None before the first)."""
        return self._last

    def tick(self, now: float | None = None) -> None:
        """Record the interval since the previous tick."""
        t = time.perf_counter() if now is None else now
        if self._last is not None:
            self.add(t - self._last)
        self._last = t

    def add(self, value: float) -> None:
        """Record one value (negative values count as 0)."""
        v = max(0.0, value)
        i = int(v / BIN_S)
        self._bins[i if i < self._top else self._top] += 1
        self.count += 1
        self._sum += v
        if v > self._max:
            self._max = v

    def percentile(self, q: float) -> float:
        """The value below which a fraction `q` of the samples lie (bin upper edge) [s]."""
        if not self.count:
            return math.nan
        cumulative = np.cumsum(self._bins)
        i = int(np.searchsorted(cumulative, q * self.count))
        if i >= self._top:
            return self._max  # beyond the histogram: the maximum is the honest bound
        return min((i + 1) * BIN_S, self._max)

    def summary(self, prefix: str) -> dict[str, float]:
        """p50, p99, max, mean in microseconds (empty before the first value)."""
        if not self.count:
            return {}
        return {
            f'{prefix}_p50_us': 1e6 * self.percentile(0.5),
            f'{prefix}_p99_us': 1e6 * self.percentile(0.99),
            f'{prefix}_max_us': 1e6 * self._max,
            f'{prefix}_mean_us': 1e6 * self._sum / self.count,
            f'{prefix}_count': self.count,
        }
