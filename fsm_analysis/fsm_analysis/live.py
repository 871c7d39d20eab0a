"""Live error statistics of the analysis node, without rclpy.

The node hands over batches of raw CDR `measured` and `reference` messages (what its raw
subscriptions deliver); `LiveErrorAnalysis` decodes them vectorized, forms the error
e = reference - measured per axis (the reference is held: the latest reference sample at or
before each measured stamp, 0 before the first one), and keeps the last few seconds of it by
*stamp* time. From that window it gives

- `stats()`: rolling MAX, MEAN (of |e|) and RMS per axis over the last `window_s`, a 2x3
  matrix (rows tip, tilt; columns max, mean, rms; rad), the paper's metrics on a window;
- `asd()`: the Welch amplitude spectral density of the error over the last `asd_window_s`, a
  3xF matrix (rows frequency [Hz], tip, tilt [rad/sqrt(Hz)]).

A measured stamp more than the window older than the last one (a restarted plant counts
from 0 again) starts a new window.

Both are laid out for `fsm_msgs_py.convert.matrix_to_multiarray` (topics `ERROR_STATS`,
`ERROR_SPECTRUM`). Repeated stamps (a lock-step sample the plant sent again) count once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from fsm_analysis.errors import AnalysisError
from fsm_msgs_py.cdr import decode_stamped
from fsm_msgs_py.errors import ContractError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

STATS_LABELS: Final = ('axis: tip, tilt', 'metric: max, mean, rms')
ASD_LABELS: Final = ('row: frequency_hz, tip, tilt', 'bin')
_NS: Final = 1e9


@dataclass(frozen=True, kw_only=True)
class LiveSettings:
    """Windows of the live analysis (stamp time)."""

    window_s: float = 1.0
    asd_window_s: float = 2.0
    asd_nperseg: int = 1024

    def __post_init__(self) -> None:
        for name in ('window_s', 'asd_window_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                msg = f'{name} must be > 0, got {value}'
                raise AnalysisError(msg)
        if self.asd_nperseg < 8:
            msg = f'asd_nperseg must be >= 8, got {self.asd_nperseg}'
            raise AnalysisError(msg)


class LiveErrorAnalysis:
    """Rolling error window fed with CDR batches (see module docstring)."""

    def __init__(self, settings: LiveSettings | None = None) -> None:
        self.settings = settings or LiveSettings()
        self._horizon_ns = round(max(self.settings.window_s, self.settings.asd_window_s) * _NS)
        self._stamps: IntArray = np.zeros(0, dtype=np.int64)
        self._error: FloatArray = np.zeros((0, 2))
        self._ref_stamps: IntArray = np.zeros(0, dtype=np.int64)
        self._ref_xy: FloatArray = np.zeros((0, 2))
        self._last_stamp: int | None = None
        #: Measured samples taken in so far (after de-duplication).
        self.samples = 0
        #: Repeated or out-of-order measured stamps skipped.
        self.skipped = 0
        #: Messages that could not be decoded.
        self.malformed = 0
        #: Times the stamps jumped back by more than the window (window restarted).
        self.restarts = 0

    # -- input ----------------------------------------------------------------------------------

    def add_reference_cdr(self, data: Sequence[bytes]) -> None:
        """A batch of raw `geometry_msgs/Vector3Stamped` reference messages."""
        series = self._decode(data)
        if series is None:
            return
        self.add_reference(series[0], series[1])

    def add_measured_cdr(self, data: Sequence[bytes]) -> None:
        """A batch of raw `geometry_msgs/Vector3Stamped` measured messages."""
        series = self._decode(data)
        if series is None:
            return
        self.add_measured(series[0], series[1])

    def add_reference(self, stamps: IntArray, xy: FloatArray) -> None:
        """Reference samples (stamp ns, (N, 2) rad)."""
        if stamps.size == 0:
            return
        order = np.argsort(stamps, kind='stable')
        self._ref_stamps = np.concatenate([self._ref_stamps, stamps[order]])
        self._ref_xy = np.concatenate([self._ref_xy, xy[order]])
        if self._ref_stamps.size > 1 and np.any(np.diff(self._ref_stamps) < 0):
            order = np.argsort(self._ref_stamps, kind='stable')
            self._ref_stamps, self._ref_xy = self._ref_stamps[order], self._ref_xy[order]

    def add_measured(self, stamps: IntArray, xy: FloatArray) -> None:
        """Measured samples (stamp ns, (N, 2) rad), in arrival order."""
        if stamps.size == 0:
            return
        last = self._last_stamp
        if last is not None and int(stamps[0]) < last - self._horizon_ns:
            # the stamps started again (a restarted plant): a new window
            self.clear()
            self.restarts += 1
            last = None
        keep = np.ones(stamps.size, dtype=bool)
        # strictly increasing: drop repeats (lock-step re-sends) and anything out of order
        running = np.maximum.accumulate(stamps)
        keep[1:] = stamps[1:] > running[:-1]
        if last is not None:
            keep &= stamps > last
        self.skipped += int(stamps.size - np.count_nonzero(keep))
        stamps, xy = stamps[keep], xy[keep]
        if stamps.size == 0:
            return
        self._last_stamp = int(stamps[-1])
        error = self._reference_at(stamps) - xy
        self._stamps = np.concatenate([self._stamps, stamps])
        self._error = np.concatenate([self._error, error])
        self.samples += int(stamps.size)
        self._trim()

    # -- output ---------------------------------------------------------------------------------

    @property
    def window_samples(self) -> int:
        """Samples currently inside the stats window."""
        return int(self._select(self.settings.window_s).shape[0])

    def rate_hz(self) -> float:
        """Sample rate estimated from the stamps (median interval), NaN with < 2 samples."""
        if self._stamps.size < 2:
            return math.nan
        step = float(np.median(np.diff(self._stamps)))
        return _NS / step if step > 0 else math.nan

    def stats(self) -> FloatArray | None:
        """2x3: rows tip, tilt; columns MAX |e|, MEAN |e|, RMS (rad). None without data."""
        e = self._select(self.settings.window_s)
        if e.shape[0] == 0:
            return None
        a = np.abs(e)
        return np.stack([a.max(axis=0), a.mean(axis=0), np.sqrt(np.mean(e * e, axis=0))], axis=1)

    def asd(self) -> FloatArray | None:
        """3xF: frequency [Hz], ASD tip, ASD tilt [rad/sqrt(Hz)]. None with < 16 samples."""
        e = self._select(self.settings.asd_window_s)
        fs = self.rate_hz()
        if e.shape[0] < 16 or not math.isfinite(fs):
            return None
        nperseg = min(self.settings.asd_nperseg, e.shape[0])
        f, p = signal.welch(e, fs=fs, nperseg=nperseg, detrend=False, axis=0)
        return np.vstack([f, np.sqrt(p).T])

    def clear(self) -> None:
        """Forget the window (after a restart of the plant: its stamps start again)."""
        self._stamps = np.zeros(0, dtype=np.int64)
        self._error = np.zeros((0, 2))
        self._ref_stamps = np.zeros(0, dtype=np.int64)
        self._ref_xy = np.zeros((0, 2))
        self._last_stamp = None

    # -- internals ------------------------------------------------------------------------------

    def _decode(self, data: Sequence[bytes]) -> tuple[IntArray, FloatArray] | None:
        if not data:
            return None
        try:
            block = decode_stamped(data, 3, 'Vector3Stamped')
        except ContractError:
            good = [d for d in data if _plausible(d)]
            self.malformed += len(data) - len(good)
            if not good:
                return None
            block = decode_stamped(good, 3, 'Vector3Stamped')
        values = block.values[:, :2]
        finite = np.all(np.isfinite(values), axis=1)
        if not np.all(finite):
            self.malformed += int(np.count_nonzero(~finite))
            return block.stamp_ns[finite], values[finite]
        return block.stamp_ns, values

    def _reference_at(self, stamps: IntArray) -> FloatArray:
        if self._ref_stamps.size == 0:
            return np.zeros((stamps.size, 2))
        idx = np.searchsorted(self._ref_stamps, stamps, side='right') - 1
        out = self._ref_xy[np.maximum(idx, 0)]
        out[idx < 0] = 0.0
        return out

    def _select(self, seconds: float) -> FloatArray:
        if self._stamps.size == 0:
            return self._error
        lo = self._stamps[-1] - round(seconds * _NS)
        start = int(np.searchsorted(self._stamps, lo, side='right'))
        return self._error[start:]

    def _trim(self) -> None:
        lo = self._stamps[-1] - self._horizon_ns
        start = int(np.searchsorted(self._stamps, lo, side='right'))
        if start:
            self._stamps = self._stamps[start:]
            self._error = self._error[start:]
        # keep the reference samples still needed: those inside the window and the one before
        if self._ref_stamps.size > 1:
            first = int(np.searchsorted(self._ref_stamps, self._stamps[0], side='right')) - 1
            if first > 0:
                self._ref_stamps = self._ref_stamps[first:]
                self._ref_xy = self._ref_xy[first:]


def _plausible(data: bytes) -> bool:
    """A single message the vectorized decoder can take (checked one by one on failure)."""
    try:
        decode_stamped([data], 3, 'Vector3Stamped')
    except ContractError:
        return False
    return True


def format_stats(stats: FloatArray) -> str:
    """One log line of a stats matrix, in urad."""
    u = stats * 1e6
    return (
        f'error [urad] tip max {u[0, 0]:.3f} mean {u[0, 1]:.3f} rms {u[0, 2]:.3f} | '
        f'tilt max {u[1, 0]:.3f} mean {u[1, 1]:.3f} rms {u[1, 2]:.3f}'
    )


def asd_peak(asd: FloatArray, *, f_min: float = 1.0) -> tuple[float, float]:
    """(frequency [Hz], ASD [rad/sqrt(Hz)]) of the largest ASD value (either axis) >= f_min."""
    f = asd[0]
    mask = f >= f_min
    if not np.any(mask):
        return math.nan, math.nan
    both = np.maximum(asd[1][mask], asd[2][mask])
    i = int(np.argmax(both))
    return float(f[mask][i]), float(both[i])
