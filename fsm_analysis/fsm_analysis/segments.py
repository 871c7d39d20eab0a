"""Splitting a recorded run into segments of constant control mode and condition.

Everything here works on arrays, one entry per measured sample (in stamp order); the bag
reading is in `fsm_analysis.bag_analysis`. A `Labels` object says, for each sample, which
mode (or condition) was in effect and where that came from:

- from per-sample data (`labels_from_samples`): `controller/state` carries the mode of every
  sample, `base_accel` the acceleration of every sample; the label of a sample is that of the
  latest labelled stamp at or before it (the first label before the first one);
- from events (`labels_from_events`): `controller/mode` and `/parameter_events` say when a
  mode or the vibration changed, by log (receive) time; each event is placed at the first
  measured sample received at or after it, which holds whatever clock the recorder used;
- a constant, when the bag says nothing (`constant_labels`).

`split()` cuts where either label changes and discards the first `settle` of each segment
(and of the recording): the switch transient of a law (estimators converging, the
integrator re-balancing) and the start-up of the loop are not steady-state performance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.errors import AnalysisError

IntArray = NDArray[np.int64]
IndexArray = NDArray[np.intp]
FloatArray = NDArray[np.float64]

STATIC: Final = 'static'
VIBRATION: Final = 'vibration'
CONDITIONS: Final = (STATIC, VIBRATION)


@dataclass(frozen=True, kw_only=True, eq=False)
class Labels:
    """A label per sample: `names[index[i]]` is the label of sample i."""

    names: tuple[str, ...]
    index: IndexArray
    source: str

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def at(self, i: int) -> str:
        """Label of sample i."""
        return self.names[int(self.index[i])]

    def values(self) -> list[str]:
        """Label of every sample (for tests and small records)."""
        return [self.names[int(i)] for i in self.index]

    def changes(self) -> list[int]:
        """Sample indexes where the label differs from the previous sample."""
        if len(self) == 0:
            return []
        return [int(i) + 1 for i in np.flatnonzero(np.diff(self.index) != 0)]


def _intern(labels: Sequence[str]) -> tuple[tuple[str, ...], IndexArray]:
    names: dict[str, int] = {}
    index = np.fromiter(
        (names.setdefault(str(v), len(names)) for v in labels), dtype=np.intp, count=len(labels)
    )
    return tuple(names), index


def constant_labels(n: int, name: str, *, source: str) -> Labels:
    """The same label for all n samples."""
    return Labels(names=(name,), index=np.zeros(n, dtype=np.intp), source=source)


def labels_from_samples(
    stamps: IntArray,
    label_stamps: IntArray,
    labels: Sequence[str],
    *,
    source: str,
) -> Labels:
    """Hold per-sample labels (`label_stamps` with `labels`) over the measured `stamps`."""
    if len(label_stamps) != len(labels):
        msg = f'{len(label_stamps)} label stamps for {len(labels)} labels'
        raise AnalysisError(msg)
    if len(labels) == 0:
        msg = f'{source}: no labels'
        raise AnalysisError(msg)
    order = np.argsort(label_stamps, kind='stable')
    sorted_stamps = np.asarray(label_stamps, dtype=np.int64)[order]
    names, index = _intern([labels[int(i)] for i in order])
    pos = np.searchsorted(sorted_stamps, stamps, side='right') - 1
    return Labels(names=names, index=index[np.maximum(pos, 0)], source=source)


def labels_from_events(
    sample_log_ns: IntArray,
    events: Sequence[tuple[int, str]],
    *,
    source: str,
    initial: str | None = None,
) -> Labels:
    """Per-sample labels from (log time, label) events, placed by the samples' log times.

    Samples received before the first event get `initial` if given, else the first event's
    label (a latched topic delivers its value when the recorder connects, after the fact).
    """
    if not events and initial is None:
        msg = f'{source}: no events'
        raise AnalysisError(msg)
    ordered = sorted(events, key=lambda e: e[0])
    first = initial if initial is not None else ordered[0][1]
    names, index = _intern([first, *(label for _, label in ordered)])
    times = np.array([t for t, _ in ordered], dtype=np.int64)
    # event j takes effect at the first sample received at or after it
    log = np.maximum.accumulate(np.asarray(sample_log_ns, dtype=np.int64))
    starts = np.searchsorted(log, times, side='left')
    out = np.full(len(log), index[0], dtype=np.intp)
    for j, start in enumerate(starts.tolist()):
        out[start:] = index[j + 1]
    return Labels(names=names, index=out, source=source)


def merge_short_runs(index: IndexArray, min_run: int) -> IndexArray:
    """Runs shorter than `min_run` samples take the label of the run before (or after)."""
    if min_run <= 1 or index.size == 0:
        return index
    out = index.copy()
    for _ in range(3):  # merging can join neighbours; a few passes settle it
        edges = np.flatnonzero(np.diff(out) != 0) + 1
        starts = np.concatenate([[0], edges])
        stops = np.concatenate([edges, [out.size]])
        short = [
            (a, b) for a, b in zip(starts.tolist(), stops.tolist(), strict=True) if b - a < min_run
        ]
        if not short or len(starts) == 1:
            break
        for a, b in short:
            out[a:b] = out[a - 1] if a > 0 else out[b] if b < out.size else out[a]
    return out


def condition_from_accel(
    stamps: IntArray,
    accel_stamps: IntArray,
    accel_xy: FloatArray,
    *,
    threshold: float,
    min_run: int,
    source: str = 'base_accel',
) -> Labels:
    """Static where the base acceleration is ~0 (every axis <= threshold), else vibration.

    Quiet or active stretches shorter than `min_run` acceleration samples do not count (a
    zero crossing of a random vibration is not a static condition).
    """
    if len(accel_stamps) == 0:
        msg = f'{source}: no samples'
        raise AnalysisError(msg)
    order = np.argsort(accel_stamps, kind='stable')
    a_stamps = np.asarray(accel_stamps, dtype=np.int64)[order]
    active = np.max(np.abs(np.asarray(accel_xy)[order]), axis=1) > threshold
    index = merge_short_runs(active.astype(np.intp), min_run)
    pos = np.searchsorted(a_stamps, stamps, side='right') - 1
    return Labels(
        names=(STATIC, VIBRATION), index=index[np.maximum(pos, 0)].astype(np.intp), source=source
    )


@dataclass(frozen=True, kw_only=True)
class Segment:
    """Samples [start, stop) of one mode and condition; [first, stop) are analyzed."""

    index: int
    mode: str
    condition: str
    start: int
    stop: int
    first: int
    start_ns: int
    stop_ns: int
    first_ns: int
    excluded: str = ''

    @property
    def n_samples(self) -> int:
        return self.stop - self.start

    @property
    def n_analyzed(self) -> int:
        return 0 if self.excluded else self.stop - self.first

    @property
    def duration_s(self) -> float:
        return (self.stop_ns - self.start_ns) * 1e-9

    @property
    def key(self) -> tuple[str, str]:
        """(condition, mode): the table cell this segment contributes to."""
        return (self.condition, self.mode)

    def as_dict(self, origin_ns: int = 0) -> dict[str, object]:
        """JSON form; times in seconds from `origin_ns`."""
        return {
            'index': self.index,
            'mode': self.mode,
            'condition': self.condition,
            'start_s': (self.start_ns - origin_ns) * 1e-9,
            'settled_s': (self.first_ns - origin_ns) * 1e-9,
            'end_s': (self.stop_ns - origin_ns) * 1e-9,
            'samples': self.n_samples,
            'analyzed_samples': self.n_analyzed,
            'excluded': self.excluded,
        }


def split(
    stamps: IntArray,
    modes: Labels,
    conditions: Labels,
    *,
    settle_ns: int,
    dt_ns: int,
    min_samples: int = 16,
) -> list[Segment]:
    """Segments of constant (mode, condition), each without its first `settle_ns`."""
    n = len(stamps)
    if len(modes) != n or len(conditions) != n:
        msg = f'{n} samples but {len(modes)} mode and {len(conditions)} condition labels'
        raise AnalysisError(msg)
    if n == 0:
        return []
    combined = modes.index.astype(np.int64) * (len(conditions.names) + 1) + conditions.index
    edges = np.flatnonzero(np.diff(combined) != 0) + 1
    starts = np.concatenate([[0], edges]).tolist()
    stops = np.concatenate([edges, [n]]).tolist()
    out = []
    for i, (a, b) in enumerate(zip(starts, stops, strict=True)):
        start_ns = int(stamps[a])
        stop_ns = int(stamps[b]) if b < n else int(stamps[b - 1]) + dt_ns
        first = a + int(np.searchsorted(stamps[a:b], start_ns + settle_ns, side='left'))
        first = min(first, b)
        excluded = ''
        if b - first < min_samples:
            excluded = (
                f'shorter than the settling time plus {min_samples} samples '
                f'({(stop_ns - start_ns) * 1e-9:.3f} s)'
            )
        out.append(
            Segment(
                index=i,
                mode=modes.at(a),
                condition=conditions.at(a),
                start=a,
                stop=b,
                first=first,
                start_ns=start_ns,
                stop_ns=stop_ns,
                first_ns=int(stamps[first]) if first < b else stop_ns,
                excluded=excluded,
            )
        )
    return out


def dedupe_stamps(stamps: IntArray) -> tuple[IndexArray, int, int]:
    """Indexes (arrival order) of samples whose stamp exceeds every earlier one.

    Returns (kept indexes, repeated stamps dropped, older stamps dropped): a lock-step plant
    re-sends an unanswered sample with the same stamp; a restarted one starts again at 0.
    """
    s = np.asarray(stamps, dtype=np.int64)
    if s.size == 0:
        return np.zeros(0, dtype=np.intp), 0, 0
    running = np.maximum.accumulate(s)
    keep = np.ones(s.size, dtype=bool)
    keep[1:] = s[1:] > running[:-1]
    repeats = int(np.count_nonzero(s[1:] == running[:-1]))
    older = int(s.size - np.count_nonzero(keep)) - repeats
    return np.flatnonzero(keep), repeats, older
