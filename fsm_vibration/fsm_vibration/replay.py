"""Replay of a recorded acceleration series, resampled to the simulation's `dt`.

File format: CSV with columns t [s], ax, ay[, az] [m/s^2], comma- or whitespace-separated,
'#' comments, one header line allowed. Columns are taken by position. Times must strictly
increase; they need not be uniform.

Resampling is linear interpolation at t[0] + k dt. There is no anti-alias filter: a recording
with content above the new Nyquist frequency should be low-passed before it is replayed at a
lower rate. Looping joins the end to the start over one mean recording interval, so the
seam is interpolated too (a recording that does not end where it starts has a step there).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from fsm_vibration._blocks import BlockQueue, FloatArray, check_count, check_dt, check_n_axes
from fsm_vibration.errors import ReplayError, ReplayExhaustedError

#: Internal block of the resampler; a fixed size keeps streaming bitwise equal to one run.
REPLAY_BLOCK: Final = 4096


@dataclass(frozen=True, kw_only=True, eq=False)
class Recording:
    """A recorded acceleration series: times `t` (n,) [s], `accel` (n, 2 or 3) [m/s^2]."""

    t: FloatArray
    accel: FloatArray
    source: str = '<memory>'

    # eq=False: array fields have no scalar truth value, identity is the only sane equality.

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=np.float64)
        accel = np.array(self.accel, dtype=np.float64)
        where = f'recording {self.source}'
        if t.ndim != 1:
            msg = f'{where}: t must be 1-D, got shape {t.shape}'
            raise ReplayError(msg)
        if accel.ndim != 2 or accel.shape[0] != t.shape[0] or accel.shape[1] not in (2, 3):
            msg = f'{where}: accel must have shape ({t.shape[0]}, 2 or 3), got {accel.shape}'
            raise ReplayError(msg)
        if t.shape[0] < 2:
            msg = f'{where}: needs at least 2 samples, got {t.shape[0]}'
            raise ReplayError(msg)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(accel))):
            row = int(np.flatnonzero(~(np.isfinite(t) & np.all(np.isfinite(accel), axis=1)))[0])
            msg = f'{where}: NaN or Inf in sample {row}'
            raise ReplayError(msg)
        steps = np.diff(t)
        if np.any(steps <= 0.0):
            row = int(np.flatnonzero(steps <= 0.0)[0]) + 1
            msg = f'{where}: times must strictly increase, sample {row} has t={t[row]!r} after {t[row - 1]!r}'
            raise ReplayError(msg)
        t.setflags(write=False)
        accel.setflags(write=False)
        object.__setattr__(self, 't', t)
        object.__setattr__(self, 'accel', accel)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def n_channels(self) -> int:
        """Acceleration columns (2: x, y; 3: x, y, z)."""
        return int(self.accel.shape[1])


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording CSV (see the module docstring); every defect is a `ReplayError`."""
    file = Path(path)
    try:
        text = file.read_text(encoding='utf-8')
    except OSError as exc:
        msg = f'cannot read recording {str(file)!r}: {exc.strerror or exc}'
        raise ReplayError(msg) from exc
    rows: list[list[float]] = []
    header_seen = False
    width = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        fields = [x.strip() for x in line.split(',')] if ',' in line else line.split()
        try:
            values = [float(x) for x in fields]
        except ValueError as exc:
            if not rows and not header_seen:
                header_seen = True  # one header line (t, ax, ay, az) before the data
                continue
            msg = f'{file}:{lineno}: not a number in {raw.strip()!r}'
            raise ReplayError(msg) from exc
        if len(values) not in (3, 4):
            msg = f'{file}:{lineno}: expected 3 or 4 columns (t, ax, ay[, az]), got {len(values)}'
            raise ReplayError(msg)
        if width and len(values) != width:
            msg = f'{file}:{lineno}: {len(values)} columns where earlier rows have {width}'
            raise ReplayError(msg)
        width = len(values)
        rows.append(values)
    if not rows:
        msg = f'recording {str(file)!r} holds no samples'
        raise ReplayError(msg)
    data = np.array(rows, dtype=np.float64)
    return Recording(t=data[:, 0], accel=data[:, 1:], source=str(file))


def write_recording(path: str | os.PathLike[str], recording: Recording) -> None:
    """Write `recording` as CSV with a header; floats round-trip exactly (repr precision)."""
    names = ['t', 'ax', 'ay', 'az'][: 1 + recording.n_channels]
    lines = [','.join(names)]
    lines.extend(
        ','.join(repr(float(v)) for v in (t, *a))
        for t, a in zip(recording.t, recording.accel, strict=True)
    )
    Path(path).write_text('\n'.join(lines) + '\n', encoding='utf-8')


class ReplayStream:
    """Streams a recording resampled to `dt`, shape (n, n_axes) [m/s^2] per request."""

    def __init__(
        self, recording: Recording, *, dt: float, n_axes: int = 2, loop: bool = False
    ) -> None:
        self.recording = recording
        self.dt = check_dt(dt)
        self.n_axes = check_n_axes(n_axes)
        self.loop = bool(loop)
        if self.n_axes > recording.n_channels:
            msg = f'{self.n_axes} axes requested but {recording.source} has {recording.n_channels} acceleration columns'
            raise ReplayError(msg)
        t = recording.t - recording.t[0]
        accel = recording.accel[:, : self.n_axes]
        if self.loop:
            # One mean interval closes the loop: the period of an evenly sampled recording.
            self.period_s: float | None = float(t[-1]) * len(t) / (len(t) - 1)
            self._t = np.append(t, self.period_s)
            self._a = np.vstack((accel, accel[:1]))
            self.total_samples: int | None = None
        else:
            self.period_s = None
            self._t, self._a = t, accel
            # Small tolerance so a duration that is a whole number of dt is not cut by rounding.
            self.total_samples = math.floor(float(t[-1]) / self.dt * (1.0 + 1e-12)) + 1
        self._samples_emitted = 0
        self._queue = self._new_queue()

    @property
    def samples_emitted(self) -> int:
        """Samples returned by `next` since construction or the last `reset`."""
        return self._samples_emitted

    @property
    def remaining(self) -> int | None:
        """Samples left before a non-looping replay ends (None when looping)."""
        if self.total_samples is None:
            return None
        return self.total_samples - self._samples_emitted

    def blocks(self) -> Iterator[FloatArray]:
        """Fixed internal blocks of `REPLAY_BLOCK` samples (the last one shorter if finite)."""
        start = 0
        while self.total_samples is None or start < self.total_samples:
            stop = start + REPLAY_BLOCK
            if self.total_samples is not None:
                stop = min(stop, self.total_samples)
            times = np.arange(start, stop, dtype=np.int64) * self.dt
            if self.period_s is not None:
                times = np.mod(times, self.period_s)
            out = np.empty((stop - start, self.n_axes))
            for axis in range(self.n_axes):
                out[:, axis] = np.interp(times, self._t, self._a[:, axis])
            yield out
            start = stop

    def _new_queue(self) -> BlockQueue:
        return BlockQueue(self.blocks().__next__, self.n_axes)

    def check_available(self, n: int, emitted: int) -> int:
        """`n` as a count; raises `ReplayExhaustedError` if fewer samples are left."""
        n = check_count(n)
        if self.total_samples is not None and emitted + n > self.total_samples:
            msg = (
                f'replay of {self.recording.source} has {self.total_samples - emitted} samples '
                f'left, {n} requested (enable looping to replay it continuously)'
            )
            raise ReplayExhaustedError(msg)
        return n

    def next(self, n: int) -> FloatArray:
        """The next `n` resampled samples; nothing is consumed if fewer are left."""
        n = self.check_available(n, self._samples_emitted)
        out = self._queue.take(n)
        self._samples_emitted += n
        return out

    def generate(self, n: int) -> FloatArray:
        """The first `n` resampled samples (the streaming position is not touched)."""
        n = self.check_available(n, 0)
        return self._new_queue().take(n)

    def reset(self) -> None:
        """Restart at the first sample."""
        self._queue = self._new_queue()
        self._samples_emitted = 0
