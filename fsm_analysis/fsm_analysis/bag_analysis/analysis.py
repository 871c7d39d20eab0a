"""The analysis of a recorded run: the error per sample, segmented, and the metrics per case."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from fsm_analysis import paper
from fsm_analysis.bag_analysis.labels import _condition_labels, _mode_labels, _reference
from fsm_analysis.bag_analysis.results import (
    _NS,
    URAD,
    AnalysisOptions,
    BagAnalysis,
    CaseResult,
    FloatArray,
)
from fsm_analysis.errors import AnalysisError
from fsm_analysis.metrics import error_metrics, mean_metrics, spectrum
from fsm_analysis.segments import (
    Segment,
    dedupe_stamps,
    split,
)
from fsm_bag import BagReader, open_bag, read_vector3
from fsm_msgs_py import topics


def _case(
    condition: str,
    mode: str,
    segs: Sequence[Segment],
    error: FloatArray,
    dt: float,
    nperseg: int | None,
) -> CaseResult:
    records = tuple(
        np.ascontiguousarray(np.concatenate([error[s.first : s.stop, axis] for s in segs]))
        for axis in range(error.shape[1])
    )
    per_axis = tuple(error_metrics(r).scaled(URAD) for r in records)
    return CaseResult(
        condition=condition,
        mode=mode,
        segments=tuple(s.index for s in segs),
        metrics=mean_metrics(list(records)).scaled(URAD),
        per_axis=per_axis,
        spectrum=spectrum(list(records), dt, nperseg=nperseg),
        records=records,
        dt=dt,
    )


def _order(key: tuple[str, str]) -> tuple[int, int, str]:
    cond, mode = key
    c = paper.CONDITIONS.index(cond) if cond in paper.CONDITIONS else 9
    m = paper.MODES.index(mode) if mode in paper.MODES else 9
    return (c, m, mode)


def analyze(bag: BagReader, options: AnalysisOptions | None = None) -> BagAnalysis:
    """Analyze an open bag (see module docstring)."""
    opts = options or AnalysisOptions()
    ns = opts.namespace
    notes: list[str] = []
    meas_topic = topics.resolve(topics.MEASURED.name, ns)
    info = bag.topics.get(meas_topic)
    if info is None:
        have = ', '.join(sorted(bag.topics)) or 'none'
        msg = f'{bag.path}: no {meas_topic} topic to analyze (topics: {have}; wrong --namespace?)'
        raise AnalysisError(msg)
    if info.msgtype != topics.MEASURED.type:
        msg = f'{bag.path}: {meas_topic} carries {info.msgtype}, not {topics.MEASURED.type}'
        raise AnalysisError(msg)
    if info.count < 2:
        msg = f'{bag.path}: {meas_topic} has {info.count} messages: nothing to analyze'
        raise AnalysisError(msg)
    meas = read_vector3(bag, meas_topic)
    keep, repeats, older = dedupe_stamps(meas.stamp_ns)
    if repeats:
        notes.append(f'{repeats} repeated measured stamps (lock-step re-sends) counted once')
    if older:
        notes.append(
            f'{older} measured samples with stamps older than earlier ones ignored (plant restarted?)'
        )
    stamps = meas.stamp_ns[keep]
    log_ns = meas.log_time_ns[keep]
    if stamps.size < 2:
        msg = f'{bag.path}: fewer than 2 distinct measured samples: nothing to analyze'
        raise AnalysisError(msg)
    steps = np.diff(stamps)
    dt_ns = int(np.median(steps))
    dt = dt_ns * 1e-9
    gaps = int(np.count_nonzero(steps > 1.5 * dt_ns))
    if gaps:
        notes.append(
            f'{gaps} gaps in the measured stamps (lost samples or pauses); spectra assume '
            f'uniform sampling at {1 / dt:g} Hz'
        )
    measured = meas.vector[keep][:, :2]
    reference = _reference(bag, stamps, ns)
    error = (0.0 - measured) if reference is None else reference - measured
    modes = _mode_labels(bag, stamps, log_ns, opts, notes)
    conditions = _condition_labels(bag, stamps, log_ns, dt, opts, notes)
    segs = split(stamps, modes, conditions, settle_ns=round(opts.settle_s * _NS), dt_ns=dt_ns)
    groups: dict[tuple[str, str], list[Segment]] = {}
    for s in segs:
        if not s.excluded:
            groups.setdefault(s.key, []).append(s)
    if not groups:
        msg = (
            f'{bag.path}: no segment is longer than the settling time ({opts.settle_s:g} s; '
            f'the run has {stamps.size} samples, {stamps.size * dt:.3f} s): try a smaller --settle'
        )
        raise AnalysisError(msg)
    cases = tuple(
        _case(cond, mode, groups[(cond, mode)], error, dt, opts.nperseg)
        for cond, mode in sorted(groups, key=_order)
    )
    return BagAnalysis(
        path=str(bag.path),
        options=opts,
        dt=dt,
        stamps_ns=stamps,
        error=np.ascontiguousarray(error),
        segments=tuple(segs),
        cases=cases,
        mode_source=modes.source,
        condition_source=conditions.source,
        notes=tuple(notes),
        topic_counts={name: t.count for name, t in bag.topics.items()},
    )


def analyze_bag(
    path: str | Path, options: AnalysisOptions | None = None, **changes: Any
) -> BagAnalysis:
    """Open and analyze a bag; keyword arguments override `options` (e.g. settle_s=0.5)."""
    opts = options or AnalysisOptions()
    if changes:
        opts = replace(opts, **changes)
    with open_bag(path) as bag:
        return analyze(bag, opts)
