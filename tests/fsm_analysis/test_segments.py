"""Segmentation of a run by mode and condition (pure functions, no bag)."""

from __future__ import annotations

import numpy as np
import pytest

from fsm_analysis.errors import AnalysisError
from fsm_analysis.segments import (
    STATIC,
    VIBRATION,
    condition_from_accel,
    constant_labels,
    dedupe_stamps,
    labels_from_events,
    labels_from_samples,
    merge_short_runs,
    split,
)

DT = 200_000


def test_labels_from_samples_hold_the_latest_and_backfill() -> None:
    stamps = np.arange(10) * DT
    labels = labels_from_samples(stamps, np.array([2, 5]) * DT, ['pid', 'arc'], source='state')
    assert labels.values() == ['pid'] * 5 + ['arc'] * 5
    assert labels.changes() == [5]
    unsorted = labels_from_samples(stamps, np.array([5, 2]) * DT, ['arc', 'pid'], source='s')
    assert unsorted.values() == labels.values()


def test_labels_from_events_use_receive_order() -> None:
    log = np.array([10, 20, 30, 40, 50])  # any clock: only the order matters
    labels = labels_from_events(log, [(31, 'dob'), (0, 'pid')], source='mode')
    assert labels.values() == ['pid', 'pid', 'pid', 'dob', 'dob']
    late = labels_from_events(log, [(25, 'arc')], source='mode')
    assert late.values() == ['arc'] * 5  # a latched value describes the samples before it too
    init = labels_from_events(log, [(25, 'arc')], source='mode', initial='pid')
    assert init.values() == ['pid', 'pid', 'arc', 'arc', 'arc']
    with pytest.raises(AnalysisError):
        labels_from_events(log, [], source='mode')


def test_condition_from_accel_ignores_zero_crossings() -> None:
    stamps = np.arange(1000) * DT
    rng = np.random.default_rng(0)
    a = rng.normal(0.0, 10.0, size=(1000, 2))
    a[:400] = 0.0
    a[700, :] = 0.0  # a single quiet sample inside the vibration
    labels = condition_from_accel(stamps, stamps, a, threshold=1e-6, min_run=50)
    values = labels.values()
    assert values[:400] == [STATIC] * 400
    assert values[400:] == [VIBRATION] * 600


def test_merge_short_runs() -> None:
    index = np.array([0, 0, 0, 1, 0, 0, 1, 1, 1, 1], dtype=np.intp)
    assert merge_short_runs(index, 2).tolist() == [0, 0, 0, 0, 0, 0, 1, 1, 1, 1]
    assert merge_short_runs(np.array([1, 0, 0, 0], dtype=np.intp), 2).tolist() == [0, 0, 0, 0]
    assert merge_short_runs(index, 1).tolist() == index.tolist()


def test_split_discards_settling_after_every_switch() -> None:
    n = 100
    stamps = np.arange(n) * DT
    modes = labels_from_samples(stamps, np.array([0, 50]) * DT, ['pid', 'arc'], source='s')
    cond = constant_labels(n, STATIC, source='c')
    segs = split(stamps, modes, cond, settle_ns=10 * DT, dt_ns=DT, min_samples=5)
    assert [(s.mode, s.start, s.first, s.stop) for s in segs] == [
        ('pid', 0, 10, 50),
        ('arc', 50, 60, 100),
    ]
    assert segs[1].stop_ns == n * DT
    assert segs[0].n_analyzed == 40
    d = segs[1].as_dict(origin_ns=0)
    assert d['settled_s'] == pytest.approx(60 * DT * 1e-9)
    # a segment shorter than the settling time is excluded, with the reason
    short = split(stamps, modes, cond, settle_ns=48 * DT, dt_ns=DT, min_samples=5)
    assert all(s.excluded for s in short)
    assert short[0].n_analyzed == 0


def test_split_on_condition_changes_too() -> None:
    n = 60
    stamps = np.arange(n) * DT
    modes = constant_labels(n, 'dob', source='m')
    a = np.zeros((n, 2))
    a[30:] = 1.0
    cond = condition_from_accel(stamps, stamps, a, threshold=1e-6, min_run=1)
    segs = split(stamps, modes, cond, settle_ns=0, dt_ns=DT)
    assert [(s.condition, s.start, s.stop) for s in segs] == [(STATIC, 0, 30), (VIBRATION, 30, 60)]
    with pytest.raises(AnalysisError):
        split(stamps[:-1], modes, cond, settle_ns=0, dt_ns=DT)


def test_dedupe_stamps() -> None:
    keep, repeats, older = dedupe_stamps(np.array([0, 1, 1, 2, 0, 3, 3, 4]))
    assert keep.tolist() == [0, 1, 3, 5, 7]
    assert (repeats, older) == (2, 1)
