"""Loop statistics the nodes report in their diagnostics."""

from __future__ import annotations

import time
from collections import deque


class IntervalStats:
    """Rolling statistics of intervals or latencies (seconds), last `window` samples."""

    def __init__(self, window: int = 20000) -> None:
        self.samples: deque[float] = deque(maxlen=window)
        self.count = 0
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
        """Record one value."""
        self.samples.append(value)
        self.count += 1

    def summary(self, prefix: str) -> dict[str, float]:
        """p50, p99, max, mean in microseconds."""
        if not self.samples:
            return {}
        s = sorted(self.samples)
        n = len(s)
        return {
            f'{prefix}_p50_us': 1e6 * s[n // 2],
            f'{prefix}_p99_us': 1e6 * s[min(n - 1, int(0.99 * n))],
            f'{prefix}_max_us': 1e6 * s[-1],
            f'{prefix}_mean_us': 1e6 * sum(s) / n,
        }
