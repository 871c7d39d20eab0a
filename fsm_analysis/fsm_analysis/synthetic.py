"""Synthetic recordings: bags of the suite's topics written from arrays, without a ROS graph.

For tests, benchmarks and demos: `write_trace_bag` turns an offline-engine `Trace` (one lane)
into the bag a lock-step recording of the same run would be, with `measured`, `command`,
`controller/state`, `base_accel`, `controller/mode` (an event per switch) and `/clock`. The
per-sample types are encoded vectorized by the contract's CDR module (`fsm_msgs_py.cdr`); the
low-rate ones are serialized with rosbags.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike

from fsm_analysis.engine import Trace
from fsm_bag import BagWriter, BagWriterOptions, contract_qos
from fsm_bag.definitions import jazzy_typestore
from fsm_msgs_py import topics
from fsm_msgs_py.cdr import encode_accel_stamped, encode_controller_state, encode_vector3_stamped
from fsm_msgs_py.units import ACTUATOR_FRAME

_NS: Final = 1_000_000_000


def _time(ns: int) -> Any:
    store = jazzy_typestore()
    cls = store.types['builtin_interfaces/msg/Time']
    sec, nsec = divmod(int(ns), _NS)
    return cls(sec=sec, nanosec=nsec)


def _header(ns: int, frame_id: str) -> Any:
    store = jazzy_typestore()
    return store.types['std_msgs/msg/Header'](stamp=_time(ns), frame_id=frame_id)


def encode_string(text: str) -> bytes:
    """CDR `std_msgs/String`."""
    store = jazzy_typestore()
    msg = store.types['std_msgs/msg/String'](data=text)
    return bytes(store.serialize_cdr(msg, 'std_msgs/msg/String'))


def encode_clock(ns: int) -> bytes:
    """CDR `rosgraph_msgs/Clock`."""
    store = jazzy_typestore()
    msg = store.types['rosgraph_msgs/msg/Clock'](clock=_time(ns))
    return bytes(store.serialize_cdr(msg, 'rosgraph_msgs/msg/Clock'))


def encode_parameter_event(
    node: str, name: str, value: bool | int | float | str, *, new: bool = False
) -> bytes:
    """CDR `rcl_interfaces/ParameterEvent` with one new or changed parameter."""
    store = jazzy_typestore()
    types = store.types
    kind = {bool: 1, int: 2, float: 3, str: 4}[type(value)]
    fields: dict[str, Any] = {
        'type': kind,
        'bool_value': value if kind == 1 else False,
        'integer_value': value if kind == 2 else 0,
        'double_value': value if kind == 3 else 0.0,
        'string_value': value if kind == 4 else '',
        'byte_array_value': np.zeros(0, dtype=np.uint8),
        'bool_array_value': np.zeros(0, dtype=np.bool_),
        'integer_array_value': np.zeros(0, dtype=np.int64),
        'double_array_value': np.zeros(0, dtype=np.float64),
        'string_array_value': [],
    }
    param = types['rcl_interfaces/msg/Parameter'](
        name=name, value=types['rcl_interfaces/msg/ParameterValue'](**fields)
    )
    event = types['rcl_interfaces/msg/ParameterEvent'](
        stamp=_time(0),
        node=node,
        new_parameters=[param] if new else [],
        changed_parameters=[] if new else [param],
        deleted_parameters=[],
    )
    return bytes(store.serialize_cdr(event, 'rcl_interfaces/msg/ParameterEvent'))


def write_trace_bag(
    path: str | Path,
    trace: Trace,
    *,
    lane: int = 0,
    mode_names: Sequence[str] | None = None,
    accel: ArrayLike | None = None,
    namespace: str = topics.DEFAULT_NAMESPACE,
    state: bool = True,
    mode_topic: bool = True,
    clock_every: int = 1,
    log_offset_ns: int = 0,
    options: BagWriterOptions | None = None,
) -> Path:
    """The bag a lock-step recording of `trace` (lane `lane`) would be.

    Log time = stamp + `log_offset_ns` (a recorder on simulated time). `mode_names[i]` names
    the mode of sample i (default from the trace's mode ids); `accel` (N, 2) m/s^2 becomes
    `base_accel` (omitted when None).
    """
    from fsm_control.registry import mode_for_id

    n = trace.n_samples
    dt_ns = round(trace.dt * _NS)
    stamps = np.arange(n, dtype=np.int64) * dt_ns
    modes = (
        list(mode_names)
        if mode_names is not None
        else [mode_for_id(int(i)) for i in trace.mode_ids]
    )
    streams: list[tuple[str, str, list[int], list[bytes]]] = []

    def add(spec: topics.TopicSpec, times: Sequence[int], data: list[bytes]) -> None:
        streams.append((topics.resolve(spec.name, namespace), spec.type, list(times), data))

    log = (stamps + log_offset_ns).tolist()
    add(topics.MEASURED, log, encode_vector3_stamped(stamps, trace.measured[:, lane, :]))
    add(
        topics.COMMAND,
        [t + 1 for t in log],
        encode_vector3_stamped(stamps, trace.command[:, lane, :], ACTUATOR_FRAME),
    )
    if state:
        add(
            topics.CONTROLLER_STATE,
            [t + 2 for t in log],
            encode_controller_state(
                stamps,
                modes,
                trace.mode_ids,
                trace.error[:, lane, :],
                disturbance=trace.estimate[:, lane, :],
            ),
        )
    if accel is not None:
        a = np.asarray(accel, dtype=float).reshape(n, 2)
        add(topics.BASE_ACCEL, [t - 1 for t in log], encode_accel_stamped(stamps, a))
    if mode_topic:
        changes = [0] + [i for i in range(1, n) if modes[i] != modes[i - 1]]
        add(
            topics.CONTROLLER_MODE,
            [log[i] for i in changes],
            [encode_string(modes[i]) for i in changes],
        )
    if clock_every:
        idx = range(0, n, clock_every)
        add(topics.CLOCK, [log[i] + 3 for i in idx], [encode_clock(int(stamps[i])) for i in idx])
    merged = sorted(
        ((t, k, j) for k, (_, _, times, _) in enumerate(streams) for j, t in enumerate(times)),
    )
    with BagWriter(path, options=options or BagWriterOptions(fsync=False)) as writer:
        for name, msgtype, _, _ in streams:
            spec = topics.spec_for(name)
            writer.add_topic(name, msgtype, qos=contract_qos(spec.qos))
        for t, k, j in merged:
            writer.write(streams[k][0], max(int(t), 0), streams[k][3][j])
    return Path(path)
