"""Analysis of a recorded run: segments by mode and condition, the paper's tables, spectra.

    result = analyze_bag('runs/demo_bag', settle_s=1.0)
    result.tables()            # tables[condition][mode][max|mean|rms] in urad
    write_outputs(result, Path('runs/demo_report'))   # PNG figures + report.md
    result_document(result)    # the shared JSON layout (fsm-experiment's keys)

The error is the *measured* error e = reference - measured per axis (the reference held at
each measured stamp; 0 without a reference topic), exactly what fsm-experiment tabulates.
Samples are ordered by their header stamp (sample time), repeated stamps (lock-step re-sends)
count once. Modes come from `controller/state` (per sample), else `controller/mode`, else
`/parameter_events` of the controller's `mode`; the condition from `base_accel` (static where
it is ~0), else `/parameter_events` of the vibration node's `enabled`. After each switch, and
at the start of the recording, `settle_s` is discarded (see `fsm_analysis.segments`).

Per (condition, mode) the metrics are those of fsm-experiment: MAX, MEAN (of |e|), RMS per
axis, averaged over the two axes (each axis is one realization). A cell that several
segments feed is pooled: the segments' analyzed samples are concatenated per axis (so
segments weigh by their length) before the metrics and spectra.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from fsm_analysis import paper
from fsm_analysis.bag import BagReader, open_bag, read_accel, read_vector3
from fsm_analysis.bag.decode import MODE_PREFIX
from fsm_analysis.bag.definitions import jazzy_typestore
from fsm_analysis.errors import AnalysisError, BagError
from fsm_analysis.metrics import ErrorMetrics, Spectrum, error_metrics, mean_metrics, spectrum
from fsm_analysis.recording import header_stamps
from fsm_analysis.report import markdown_tables, result_json
from fsm_analysis.segments import (
    STATIC,
    VIBRATION,
    Labels,
    Segment,
    condition_from_accel,
    constant_labels,
    dedupe_stamps,
    labels_from_events,
    labels_from_samples,
    split,
)
from fsm_msgs_py import topics
from fsm_msgs_py.units import AXES

FloatArray = NDArray[np.float64]
URAD: Final = 1e6
_NS: Final = 1_000_000_000


@dataclass(frozen=True, kw_only=True)
class AnalysisOptions:
    """How a bag is analyzed.

    namespace: where the suite's topics live (`/fsm`).
    settle_s: discarded after the start of the recording and after every switch of mode or
        condition (default 1 s, the scenarios' settle_s: the start-up transient of the loop;
        the add-ons' estimators converge within ~0.2 s of a switch).
    accel_threshold: |base acceleration| at or below which a sample is static [m/s^2].
    accel_min_run_s: quiet/active stretches of base_accel shorter than this do not switch
        the condition.
    mode, condition: what to assume when the bag says nothing about it.
    nperseg: Welch segment length (default ~1 Hz bins, as fsm-experiment).
    """

    namespace: str = topics.DEFAULT_NAMESPACE
    settle_s: float = 1.0
    accel_threshold: float = 1e-6
    accel_min_run_s: float = 0.01
    mode: str | None = None
    condition: str | None = None
    nperseg: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            msg = f'settle time must be >= 0 s, got {self.settle_s}'
            raise AnalysisError(msg)
        if not (math.isfinite(self.accel_threshold) and self.accel_threshold >= 0):
            msg = f'acceleration threshold must be >= 0, got {self.accel_threshold}'
            raise AnalysisError(msg)
        if self.condition is not None and self.condition not in (STATIC, VIBRATION):
            msg = f'condition must be {STATIC!r} or {VIBRATION!r}, got {self.condition!r}'
            raise AnalysisError(msg)
        if self.nperseg is not None and self.nperseg < 16:
            msg = f'nperseg must be >= 16, got {self.nperseg}'
            raise AnalysisError(msg)


@dataclass(frozen=True, kw_only=True, eq=False)
class CaseResult:
    """One table cell: a condition under a mode, pooled over its segments."""

    condition: str
    mode: str
    segments: tuple[int, ...]
    metrics: ErrorMetrics  # urad, mean over the two axes
    per_axis: tuple[ErrorMetrics, ...]  # urad, tip and tilt
    spectrum: Spectrum  # rad^2/Hz; cumulative RMS in rad
    records: tuple[FloatArray, ...]  # analyzed error per axis [rad], segments concatenated
    dt: float

    @property
    def n_samples(self) -> int:
        return int(self.records[0].shape[0])

    @property
    def pooled(self) -> bool:
        return len(self.segments) > 1

    @property
    def time_rms(self) -> float:
        """Quadratic mean over the axes of the time-domain RMS [urad] (Parseval's other side)."""
        return float(math.sqrt(np.mean([np.mean(r * r) for r in self.records]))) * URAD

    @property
    def cumulative_rms_top(self) -> float:
        """Cumulative RMS at the top frequency [urad]."""
        return float(self.spectrum.cumulative_rms[-1]) * URAD

    def peaks(self, count: int = 3) -> list[float]:
        """Most prominent ASD peaks [Hz]."""
        return self.spectrum.peaks(count)


@dataclass(frozen=True, kw_only=True, eq=False)
class BagAnalysis:
    """Everything `fsm-analyze` reports about one bag."""

    path: str
    options: AnalysisOptions
    dt: float
    stamps_ns: NDArray[np.int64]
    error: FloatArray  # (N, 2) rad, every sample in stamp order
    segments: tuple[Segment, ...]
    cases: tuple[CaseResult, ...]
    mode_source: str
    condition_source: str
    notes: tuple[str, ...]
    topic_counts: Mapping[str, int] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return int(self.stamps_ns.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_samples * self.dt

    @property
    def origin_ns(self) -> int:
        return int(self.stamps_ns[0]) if self.n_samples else 0

    def tables(self) -> dict[str, dict[str, dict[str, float]]]:
        """tables[condition][mode][max|mean|rms] in urad (fsm-experiment's layout)."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for c in self.cases:
            out.setdefault(c.condition, {})[c.mode] = c.metrics.as_dict()
        return out

    def case(self, condition: str, mode: str) -> CaseResult:
        """The cell of a condition and mode."""
        for c in self.cases:
            if c.condition == condition and c.mode == mode:
                return c
        msg = f'no {condition}/{mode} segment in {self.path}'
        raise KeyError(msg)

    def pooled_notes(self) -> list[str]:
        """One sentence per pooled cell."""
        out = []
        for c in self.cases:
            if c.pooled:
                ids = ', '.join(str(i) for i in c.segments)
                out.append(
                    f'{c.condition}/{c.mode} pools segments {ids} '
                    f'({c.n_samples} samples, concatenated per axis)'
                )
        return out


# -- reading ----------------------------------------------------------------------------------


def decode_message(data: bytes, msgtype: str) -> Any:
    """Any Jazzy message from CDR via rosbags' typestore, tolerant of Fast CDR's end padding.

    rosbags' `deserialize_cdr` refuses more than 3 bytes after the last field, but rclpy pads
    messages to 8 bytes (docs/bags.md); the generated deserializer itself is fine.
    """
    store = jazzy_typestore()
    if len(data) < 4 or data[:2] != b'\x00\x01':
        msg = f'{msgtype}: not little-endian XCDR1'
        raise BagError(msg)
    try:
        msgdef = store.get_msgdef(msgtype)
        message, pos = msgdef.deserialize_cdr_le(data[4:], 0, msgdef.cls, store)
    except (KeyError, struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
        msg = f'cannot decode {msgtype}: {type(exc).__name__}: {exc}'
        raise BagError(msg) from exc
    if len(data) - 4 - pos >= 8:
        msg = f'{msgtype}: {len(data) - 4 - pos} unexpected bytes after the message'
        raise BagError(msg)
    return message


def _param_value(value: Any) -> Any:
    """rcl_interfaces/ParameterValue -> Python (bool, int, float, str; None otherwise)."""
    kind = int(value.type)
    return {
        1: value.bool_value,
        2: value.integer_value,
        3: value.double_value,
        4: value.string_value,
    }.get(kind)


def parameter_changes(bag: BagReader, node: str, name: str) -> list[tuple[int, Any, bool]]:
    """(log time, value, declared) of every new or changed value of `name` of node `node`.

    `declared` is True for a new parameter (the node declared it), False for a change.
    """
    topic = topics.PARAMETER_EVENTS.name
    info = bag.topics.get(topic)
    if info is None or info.count == 0:
        return []
    out = []
    times, data = bag.topic_data(topic)
    for log_ns, raw in zip(times, data, strict=True):
        try:
            event = decode_message(raw, info.msgtype)
        except BagError:
            continue
        if str(event.node) != node:
            continue
        for declared, params in ((True, event.new_parameters), (False, event.changed_parameters)):
            for param in params:
                if param.name == name:
                    value = _param_value(param.value)
                    if value is not None:
                        out.append((int(log_ns), value, declared))
    return out


_U32 = struct.Struct('<I')


def _names_end(data: bytes) -> tuple[int, tuple[str, ...]]:
    """Offset after the `name` sequence of a JointState CDR, and the names."""
    pos = 12
    (length,) = _U32.unpack_from(data, pos)
    pos += 4 + length  # frame_id
    pos += (-(pos - 4)) % 4
    (count,) = _U32.unpack_from(data, pos)
    pos += 4
    names = []
    for _ in range(count):
        pos += (-(pos - 4)) % 4
        (length,) = _U32.unpack_from(data, pos)
        if length < 1 or pos + 4 + length > len(data):
            msg = 'JointState name does not fit the message'
            raise BagError(msg)
        names.append(data[pos + 4 : pos + 3 + length].decode('utf-8'))
        pos += 4 + length
    return pos, tuple(names)


def controller_modes(data: Sequence[bytes]) -> tuple[NDArray[np.int64], list[str]]:
    """Stamps and mode names of `controller/state` messages, without decoding the arrays.

    Messages of one mode share the bytes from the frame id to the end of the names, so each
    distinct prefix is parsed (and its layout checked) once; the rest is a dictionary lookup.
    The values themselves are not needed to segment a run.
    """
    known: dict[int, dict[bytes, str]] = {}
    modes: list[str] = []
    for i, d in enumerate(data):
        if len(d) < 16 or d[:2] != b'\x00\x01':
            msg = f'controller state message {i}: not little-endian XCDR1'
            raise BagError(msg)
        for end, table in known.items():
            mode = table.get(d[12:end])
            if mode is not None:
                modes.append(mode)
                break
        else:
            try:
                end, names = _names_end(d)
            except (struct.error, UnicodeDecodeError) as exc:
                msg = f'controller state message {i} is malformed: {exc}'
                raise BagError(msg) from exc
            if len(names) != 3 or names[:2] != AXES or not names[2].startswith(MODE_PREFIX):
                msg = f'controller state names must be [tip, tilt, mode/<mode>], got {list(names)}'
                raise BagError(msg)
            mode = names[2][len(MODE_PREFIX) :]
            known.setdefault(end, {})[d[12:end]] = mode
            modes.append(mode)
    return header_stamps(data), modes


def _strings(bag: BagReader, topic: str) -> list[tuple[int, str]]:
    info = bag.topics[topic]
    times, data = bag.topic_data(topic)
    out = []
    for log_ns, raw in zip(times, data, strict=True):
        try:
            out.append((int(log_ns), str(decode_message(raw, info.msgtype).data)))
        except BagError:
            continue
    return out


def _has(bag: BagReader, topic: str, msgtype: str | None = None) -> bool:
    info = bag.topics.get(topic)
    return info is not None and info.count > 0 and (msgtype is None or info.msgtype == msgtype)


def _mode_labels(
    bag: BagReader,
    stamps: NDArray[np.int64],
    log_ns: NDArray[np.int64],
    options: AnalysisOptions,
    notes: list[str],
) -> Labels:
    ns = options.namespace
    state_topic = topics.resolve(topics.CONTROLLER_STATE.name, ns)
    if _has(bag, state_topic, topics.CONTROLLER_STATE.type):
        try:
            s_stamps, s_modes = controller_modes(bag.topic_data(state_topic)[1])
            keep, _, _ = dedupe_stamps(s_stamps)
            names = [s_modes[int(i)] for i in keep]
            return labels_from_samples(
                stamps, s_stamps[keep], names, source=topics.CONTROLLER_STATE.name
            )
        except AnalysisError as exc:
            notes.append(f'{state_topic} not usable for the mode ({exc}); trying the next source')
    mode_topic = topics.resolve(topics.CONTROLLER_MODE.name, ns)
    if _has(bag, mode_topic, topics.CONTROLLER_MODE.type):
        events = _strings(bag, mode_topic)
        if events:
            return labels_from_events(log_ns, events, source=topics.CONTROLLER_MODE.name)
    changes = parameter_changes(bag, topics.resolve('controller', ns), 'mode')
    if changes:
        events = [(t, str(v)) for t, v, _ in changes]
        return labels_from_events(log_ns, events, source='/parameter_events (controller mode)')
    if options.mode:
        return constant_labels(len(stamps), options.mode, source='--mode (no mode in the bag)')
    notes.append('the bag says nothing about the control mode: reported as "unknown" (use --mode)')
    return constant_labels(len(stamps), 'unknown', source='none (no mode in the bag)')


def _condition_labels(
    bag: BagReader,
    stamps: NDArray[np.int64],
    log_ns: NDArray[np.int64],
    dt: float,
    options: AnalysisOptions,
    notes: list[str],
) -> Labels:
    ns = options.namespace
    accel_topic = topics.resolve(topics.BASE_ACCEL.name, ns)
    if _has(bag, accel_topic, topics.BASE_ACCEL.type):
        accel = read_accel(bag, accel_topic)
        keep, _, _ = dedupe_stamps(accel.stamp_ns)
        a_stamps = accel.stamp_ns[keep]
        overlap = a_stamps[0] <= stamps[-1] and a_stamps[-1] >= stamps[0]
        if not overlap:
            # stamps on another clock than the plant's: place by receive time instead
            notes.append(
                f'{accel_topic} stamps do not overlap the measured ones: placed by log time'
            )
            a_stamps = _log_to_stamps(accel.log_time_ns[keep], log_ns, stamps)
        accel_dt = float(np.median(np.diff(a_stamps))) * 1e-9 if a_stamps.size > 1 else dt
        min_run = max(1, round(options.accel_min_run_s / max(accel_dt, 1e-12)))
        return condition_from_accel(
            stamps,
            a_stamps,
            accel.linear[keep][:, :2],
            threshold=options.accel_threshold,
            min_run=min_run,
            source=topics.BASE_ACCEL.name,
        )
    changes = parameter_changes(bag, topics.resolve('vibration', ns), 'enabled')
    if changes:
        events = [(t, VIBRATION if bool(v) else STATIC) for t, v, _ in changes]
        first = min(changes, key=lambda c: c[0])
        # a change of a bool says what it was before; a declaration is the start
        initial = None if first[2] else (STATIC if bool(first[1]) else VIBRATION)
        return labels_from_events(
            log_ns, events, source='/parameter_events (vibration enabled)', initial=initial
        )
    if options.condition:
        return constant_labels(
            len(stamps), options.condition, source='--condition (no base_accel in the bag)'
        )
    notes.append(f'no {accel_topic} in the bag: the run is taken as static (use --condition)')
    return constant_labels(len(stamps), STATIC, source='assumed (no base_accel in the bag)')


def _log_to_stamps(
    event_log: NDArray[np.int64], log_ns: NDArray[np.int64], stamps: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Stamp of the first measured sample received at or after each log time."""
    log = np.maximum.accumulate(log_ns)
    pos = np.minimum(np.searchsorted(log, event_log, side='left'), len(stamps) - 1)
    return stamps[pos]


def _reference(bag: BagReader, stamps: NDArray[np.int64], ns: str) -> FloatArray | None:
    topic = topics.resolve(topics.REFERENCE.name, ns)
    if not _has(bag, topic, topics.REFERENCE.type):
        return None
    ref = read_vector3(bag, topic)
    order = np.argsort(ref.stamp_ns, kind='stable')
    r_stamps = ref.stamp_ns[order]
    r_xy = ref.vector[order][:, :2]
    pos = np.searchsorted(r_stamps, stamps, side='right') - 1
    out = r_xy[np.maximum(pos, 0)].copy()
    out[pos < 0] = 0.0
    return out


# -- analysis ---------------------------------------------------------------------------------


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


# -- output -----------------------------------------------------------------------------------


def result_document(result: BagAnalysis, files: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The JSON document: fsm-experiment's `tables/paper/ratios` plus the bag's segments."""
    origin = result.origin_ns
    pooled: dict[str, dict[str, list[int]]] = {c.condition: {} for c in result.cases}
    spectra: dict[str, dict[str, Any]] = {c.condition: {} for c in result.cases}
    for c in result.cases:
        pooled[c.condition][c.mode] = list(c.segments)
        spectra[c.condition][c.mode] = {
            'peaks_hz': c.peaks(3),
            'cumulative_rms_urad': c.cumulative_rms_top,
            'time_rms_urad': c.time_rms,
            'samples': c.n_samples,
            'per_axis': {
                axis: m.as_dict() for axis, m in zip(('tip', 'tilt'), c.per_axis, strict=True)
            },
        }
    return result_json(
        result.tables(),
        extra={
            'source': 'fsm-analyze',
            'bag': result.path,
            'namespace': result.options.namespace,
            'settle_s': result.options.settle_s,
            'dt': result.dt,
            'samples': result.n_samples,
            'duration_s': result.duration_s,
            'mode_source': result.mode_source,
            'condition_source': result.condition_source,
            'segments': [s.as_dict(origin) for s in result.segments],
            'pooled': pooled,
            'pooled_notes': result.pooled_notes(),
            'spectra': spectra,
            'notes': list(result.notes),
            'topics': dict(result.topic_counts),
            'files': dict(files or {}),
        },
    )


def text_segments(result: BagAnalysis) -> str:
    """The segment list for the terminal."""
    origin = result.origin_ns
    lines = [
        f'{result.path}: {result.n_samples} samples at {1 / result.dt:g} Hz '
        f'({result.duration_s:.3f} s); mode from {result.mode_source}, condition from '
        f'{result.condition_source}; {result.options.settle_s:g} s settling discarded after '
        'the start and each switch',
        f'  {"#":>3s} {"condition":10s} {"mode":8s} {"from [s]":>9s} {"settled":>9s} {"to [s]":>9s} {"analyzed":>9s}',
    ]
    for s in result.segments:
        d = s.as_dict(origin)
        tail = f'  excluded: {s.excluded}' if s.excluded else ''
        lines.append(
            f'  {s.index:3d} {s.condition:10s} {s.mode:8s} {d["start_s"]:9.3f} '
            f'{d["settled_s"]:9.3f} {d["end_s"]:9.3f} {s.n_analyzed:9d}{tail}'
        )
    for note in [*result.pooled_notes(), *result.notes]:
        lines.append(f'  note: {note}')
    return '\n'.join(lines)


def text_cases(result: BagAnalysis) -> str:
    """Per cell: samples, Parseval check and spectral peaks."""
    lines = ['Spectra (measured error):']
    for c in result.cases:
        peaks = ', '.join(f'{p:.1f}' for p in c.peaks(3))
        lines.append(
            f'  {c.condition:9s} {c.mode:6s} {c.n_samples:8d} samples  RMS {c.time_rms:9.3f} urad, '
            f'cumulative RMS at {c.spectrum.f_cum_hz[-1]:g} Hz {c.cumulative_rms_top:9.3f} urad; '
            f'ASD peaks {peaks} Hz'
        )
    return '\n'.join(lines)


def write_outputs(result: BagAnalysis, out: Path, *, plots: bool = True) -> dict[str, str]:
    """Figures (PNG) and report.md into `out`; returns name -> path."""
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    if plots:
        files.update(_figures(result, out))
    origin = result.origin_ns
    opts = result.options
    lines = [
        f'# Analysis of `{result.path}`',
        '',
        f'{result.n_samples} measured samples at {1 / result.dt:g} Hz ({result.duration_s:.3f} s). '
        f'Error = reference - measured (what the sensor sees), MAX / MEAN (of |e|) / RMS per '
        f'axis averaged over tip and tilt, as fsm-experiment. Mode from `{result.mode_source}`, '
        f'condition from `{result.condition_source}`; {opts.settle_s:g} s discarded after the '
        'start of the recording and after every switch.',
        '',
        '## Segments',
        '',
        '| # | condition | mode | from [s] | settled [s] | to [s] | analyzed samples | note |',
        '|---:|---|---|---:|---:|---:|---:|---|',
    ]
    for s in result.segments:
        d = s.as_dict(origin)
        lines.append(
            f'| {s.index} | {s.condition} | {s.mode} | {d["start_s"]:.3f} | {d["settled_s"]:.3f} | '
            f'{d["end_s"]:.3f} | {s.n_analyzed} | {s.excluded or ""} |'
        )
    lines += ['', '## Tables (urad, this bag | paper)', '', markdown_tables(result.tables())]
    pooled = result.pooled_notes()
    if pooled or result.notes:
        lines += ['## Notes', ''] + [f'- {n}' for n in [*pooled, *result.notes]] + ['']
    lines += [
        '## Per cell',
        '',
        '| condition | mode | segments | samples | RMS tip | RMS tilt | RMS (quadratic mean) | cumulative RMS at f_max | ASD peaks [Hz] |',
        '|---|---|---|---:|---:|---:|---:|---:|---|',
    ]
    for c in result.cases:
        peaks = ', '.join(f'{p:.1f}' for p in c.peaks(3))
        seg_ids = ', '.join(str(i) for i in c.segments)
        lines.append(
            f'| {c.condition} | {c.mode} | {seg_ids} | {c.n_samples} | {c.per_axis[0].rms:.3f} | '
            f'{c.per_axis[1].rms:.3f} | {c.time_rms:.3f} | {c.cumulative_rms_top:.3f} | {peaks} |'
        )
    if files:
        lines += ['', '## Figures', ''] + [f'- {k}: `{Path(v).name}`' for k, v in files.items()]
    report = out / 'report.md'
    report.write_text('\n'.join(lines) + '\n')
    files['report'] = str(report)
    return files


def _figures(result: BagAnalysis, out: Path) -> dict[str, str]:
    from fsm_analysis import plots as pl

    files: dict[str, str] = {'overview': str(overview_figure(result, out / 'overview.png'))}
    by: dict[str, dict[str, CaseResult]] = {}
    for c in result.cases:
        by.setdefault(c.condition, {})[c.mode] = c
    for cond, cases in by.items():
        files[f'{cond}_time'] = str(
            pl.time_figure(
                {m: c.records[0] for m, c in cases.items()},
                result.dt,
                out / f'{cond}_time.png',
                title=f'{cond.capitalize()}: measured error (tip), first second after settling',
            )
        )
        files[f'{cond}_asd'] = str(
            pl.asd_figure(
                {m: c.spectrum for m, c in cases.items()},
                out / f'{cond}_asd.png',
                title=f'{cond.capitalize()}: error spectrum (Welch ASD, both axes)',
            )
        )
    panels = [
        (cond.capitalize(), {m: c.spectrum for m, c in cases.items()}) for cond, cases in by.items()
    ]
    files['cumulative_rms'] = str(pl.cumulative_figure(panels, out / 'cumulative_rms.png'))
    return files


def overview_figure(result: BagAnalysis, path: Path) -> Path:
    """The whole run: error per axis over time, segments shaded, settling spans hatched."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from fsm_analysis.plots import COLORS

    t = (result.stamps_ns - result.origin_ns) * 1e-9
    step = max(1, result.n_samples // 20000)  # plot at most ~20k points per axis
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    for ax, axis, name in zip(axes, (0, 1), ('tip', 'tilt'), strict=True):
        ax.plot(t[::step], result.error[::step, axis] * URAD, lw=0.5, color='k')
        for s in result.segments:
            a = (s.start_ns - result.origin_ns) * 1e-9
            f = (s.first_ns - result.origin_ns) * 1e-9
            b = (s.stop_ns - result.origin_ns) * 1e-9
            color = COLORS.get(s.mode, '#888888')
            ax.axvspan(a, b, color=color, alpha=0.12 if s.condition == STATIC else 0.25, lw=0)
            ax.axvspan(a, f, facecolor='none', hatch='//', edgecolor='#999999', lw=0)
        ax.set_ylabel(f'{name} error [urad]')
        ax.grid(alpha=0.3)
    for s in result.segments:
        mid = ((s.start_ns + s.stop_ns) / 2 - result.origin_ns) * 1e-9
        axes[0].annotate(
            f'{s.mode}/{s.condition[:3]}',
            (mid, 1.0),
            xycoords=('data', 'axes fraction'),
            ha='center',
            va='bottom',
            fontsize=8,
        )
    axes[-1].set_xlabel('time from the first sample [s]')
    fig.suptitle(f'{Path(result.path).name}: segments (shaded by mode, hatched: settling)', y=0.995)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
