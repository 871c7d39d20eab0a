"""What a bag says about each sample besides the error: its mode, its condition, the reference.

Modes come from `controller/state` (per sample), else `controller/mode`, else
`/parameter_events` of the controller's `mode`; the condition from `base_accel` (static where
it is ~0), else `/parameter_events` of the vibration node's `enabled`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.bag_analysis.results import AnalysisOptions, FloatArray
from fsm_analysis.errors import AnalysisError
from fsm_analysis.segments import (
    STATIC,
    VIBRATION,
    Labels,
    condition_from_accel,
    constant_labels,
    dedupe_stamps,
    labels_from_events,
    labels_from_samples,
)
from fsm_bag import BagReader, read_accel, read_vector3
from fsm_bag.errors import BagError
from fsm_bag.messages import decode_message
from fsm_msgs_py import topics
from fsm_msgs_py.cdr import controller_modes
from fsm_msgs_py.errors import ContractError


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
        except (AnalysisError, ContractError) as exc:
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
