"""Typed series of the contract's message types, read from bags into numpy.

`Vector3Series`, `AccelSeries`, `JointStateSeries` and `ControllerStateSeries` hold every
sample of a topic, in log-time order. The bytes are decoded by the contract's CDR module
(`fsm_msgs_py.cdr`, vectorized for the stamped types); a message that does not decode is a
`BagError` naming it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_bag.errors import BagError
from fsm_bag.reader import BagReader
from fsm_msgs_py import cdr
from fsm_msgs_py.errors import ContractError
from fsm_msgs_py.topics import MODE_PREFIX, TopicSpec, resolve
from fsm_msgs_py.units import AXES, N_AXES

VECTOR3_STAMPED: Final = 'geometry_msgs/msg/Vector3Stamped'
ACCEL_STAMPED: Final = 'geometry_msgs/msg/AccelStamped'
JOINT_STATE: Final = 'sensor_msgs/msg/JointState'


@dataclass(frozen=True, kw_only=True, eq=False)
class Vector3Series:
    """geometry_msgs/Vector3Stamped samples: x tip, y tilt, z (see the topic contract)."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    vector: NDArray[np.float64]  # (N, 3)
    frame_ids: tuple[str, ...]
    frame_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    @property
    def x(self) -> NDArray[np.float64]:
        return self.vector[:, 0]

    @property
    def y(self) -> NDArray[np.float64]:
        return self.vector[:, 1]

    @property
    def z(self) -> NDArray[np.float64]:
        return self.vector[:, 2]


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelSeries:
    """geometry_msgs/AccelStamped samples."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    linear: NDArray[np.float64]  # (N, 3)
    angular: NDArray[np.float64]  # (N, 3)
    frame_ids: tuple[str, ...]
    frame_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


@dataclass(frozen=True, kw_only=True, eq=False)
class JointStateSeries:
    """sensor_msgs/JointState samples; arrays NaN-padded to the longest message."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    name_sets: tuple[tuple[str, ...], ...]
    name_index: NDArray[np.intp]
    position: NDArray[np.float64]  # (N, W)
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    frame_ids: tuple[str, ...]
    frame_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


@dataclass(frozen=True, kw_only=True, eq=False)
class ControllerStateSeries:
    """`controller/state` in the contract layout (`fsm_msgs_py.topics.CONTROLLER_STATE`)."""

    log_time_ns: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    error: NDArray[np.float64]  # (N, 2) rad: tip, tilt
    velocity: NDArray[np.float64]  # (N, 2) rad/s
    disturbance: NDArray[np.float64]  # (N, 2) V, input-equivalent
    mode_id: NDArray[np.int64]
    modes: tuple[str, ...]
    mode_index: NDArray[np.intp]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    @property
    def mode(self) -> NDArray[np.str_]:
        """Mode name per sample."""
        return np.asarray(self.modes, dtype=np.str_)[self.mode_index]


# -- vectorized stamped types -----------------------------------------------------------------


def _log_times(log_time_ns: ArrayLike | None, n: int) -> NDArray[np.int64]:
    if log_time_ns is None:
        return np.zeros(n, dtype=np.int64)
    out = np.asarray(log_time_ns, dtype=np.int64).reshape(-1)
    if out.shape[0] != n:
        msg = f'{out.shape[0]} log times for {n} messages'
        raise BagError(msg)
    return out


def _decode_stamped(data: Sequence[bytes], n_doubles: int, what: str) -> cdr.StampedBlock:
    try:
        return cdr.decode_stamped(data, n_doubles, what)
    except ContractError as exc:
        raise BagError(str(exc)) from exc


def decode_vector3_stamped(
    data: Sequence[bytes], log_time_ns: ArrayLike | None = None
) -> Vector3Series:
    """CDR geometry_msgs/Vector3Stamped messages -> `Vector3Series`."""
    stamps, values, frame_ids, frame_index = _decode_stamped(data, 3, 'Vector3Stamped')
    return Vector3Series(
        log_time_ns=_log_times(log_time_ns, len(data)),
        stamp_ns=stamps,
        vector=values,
        frame_ids=frame_ids,
        frame_index=frame_index,
    )


def decode_accel_stamped(
    data: Sequence[bytes], log_time_ns: ArrayLike | None = None
) -> AccelSeries:
    """CDR geometry_msgs/AccelStamped messages -> `AccelSeries`."""
    stamps, values, frame_ids, frame_index = _decode_stamped(data, 6, 'AccelStamped')
    return AccelSeries(
        log_time_ns=_log_times(log_time_ns, len(data)),
        stamp_ns=stamps,
        linear=values[:, :3].copy(),
        angular=values[:, 3:].copy(),
        frame_ids=frame_ids,
        frame_index=frame_index,
    )


# -- JointState -------------------------------------------------------------------------------


def decode_joint_state(
    data: Sequence[bytes], log_time_ns: ArrayLike | None = None
) -> JointStateSeries:
    """CDR sensor_msgs/JointState messages -> `JointStateSeries` (any array lengths)."""
    n = len(data)
    stamps = np.zeros(n, dtype=np.int64)
    frames: dict[str, int] = {}
    frame_index = np.zeros(n, dtype=np.intp)
    name_sets: dict[tuple[str, ...], int] = {}
    name_index = np.zeros(n, dtype=np.intp)
    rows: list[tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = []
    width = 0
    for i, raw in enumerate(data):
        try:
            stamp, frame, names, pos, vel, eff = cdr.decode_joint_state(
                raw, f'JointState message {i}'
            )
        except ContractError as exc:
            raise BagError(str(exc)) from exc
        stamps[i] = stamp
        frame_index[i] = frames.setdefault(frame, len(frames))
        name_index[i] = name_sets.setdefault(names, len(name_sets))
        rows.append((pos, vel, eff))
        width = max(width, len(pos), len(vel), len(eff))
    arrays = [np.full((n, width), np.nan, dtype=np.float64) for _ in range(3)]
    for i, fields in enumerate(rows):
        for array, values in zip(arrays, fields, strict=True):
            if values:
                array[i, : len(values)] = values
    return JointStateSeries(
        log_time_ns=_log_times(log_time_ns, n),
        stamp_ns=stamps,
        name_sets=tuple(name_sets),
        name_index=name_index,
        position=arrays[0],
        velocity=arrays[1],
        effort=arrays[2],
        frame_ids=tuple(frames),
        frame_index=frame_index,
    )


def controller_state(series: JointStateSeries) -> ControllerStateSeries:
    """Interpret JointState samples in the controller-state layout, validating it.

    Layout: name = [tip, tilt, mode/<mode>], position = [error tip, error tilt, mode id],
    velocity = [velocity estimate tip, tilt, 0], effort = [disturbance tip, tilt, 0].
    """
    n_entries = N_AXES + 1
    modes: dict[str, int] = {}
    set_mode: list[int] = []
    for names in series.name_sets:
        if (
            len(names) != n_entries
            or names[:N_AXES] != AXES
            or not names[N_AXES].startswith(MODE_PREFIX)
        ):
            msg = f'controller state names must be [{", ".join(AXES)}, mode/<mode>], got {names}'
            raise BagError(msg)
        set_mode.append(modes.setdefault(names[N_AXES][len(MODE_PREFIX) :], len(modes)))
    if len(series) and series.position.shape[1] != n_entries:
        msg = f'controller state arrays need {n_entries} entries, got {series.position.shape[1]}'
        raise BagError(msg)
    cols = slice(0, N_AXES)
    block = np.stack([series.position, series.velocity, series.effort])
    if len(series) and not np.all(np.isfinite(block)):
        msg = 'controller state values must be finite and complete (3 entries per array)'
        raise BagError(msg)
    mode_of_set = np.asarray(set_mode, dtype=np.intp)
    return ControllerStateSeries(
        log_time_ns=series.log_time_ns,
        stamp_ns=series.stamp_ns,
        error=series.position[:, cols].copy(),
        velocity=series.velocity[:, cols].copy(),
        disturbance=series.effort[:, cols].copy(),
        mode_id=np.rint(series.position[:, N_AXES]).astype(np.int64)
        if len(series)
        else np.zeros(0, dtype=np.int64),
        modes=tuple(modes),
        mode_index=mode_of_set[series.name_index] if len(series) else np.zeros(0, dtype=np.intp),
    )


# -- from a bag -------------------------------------------------------------------------------


def topic_for(bag: BagReader, spec: TopicSpec, namespace: str | None = None) -> str:
    """The bag's topic of a contract topic: under `namespace`, or under any namespace.

    Without a namespace the topic must be unique: one topic of the spec's type whose last
    name elements are the spec's name (`/fsm/base_accel`, `/payload/fsm/base_accel`, ...).
    """
    if namespace is not None:
        name = resolve(spec.name, namespace)
        if name not in bag.topics:
            msg = f'topic {name} is not in bag {bag.path}'
            raise BagError(msg)
        return name
    tail = spec.name if spec.name.startswith('/') else '/' + spec.name
    found = [
        t.name
        for t in bag.topics.values()
        if (t.name == tail or t.name.endswith(tail)) and t.msgtype == spec.type
    ]
    if len(found) != 1:
        what = f'several ({", ".join(sorted(found))})' if found else 'no'
        msg = f'bag {bag.path} has {what} {spec.type} topic named */{spec.name.lstrip("/")}'
        raise BagError(msg)
    return found[0]


def _collect(bag: BagReader, topic: str, msgtype: str) -> tuple[list[bytes], list[int]]:
    info = bag.topics.get(topic)
    if info is None:
        msg = f'topic {topic} is not in bag {bag.path}'
        raise BagError(msg)
    if info.msgtype != msgtype:
        msg = f'topic {topic} carries {info.msgtype}, not {msgtype}'
        raise BagError(msg)
    times, data = bag.topic_data(topic)
    return data, times


def read_vector3(bag: BagReader, topic: str) -> Vector3Series:
    """All Vector3Stamped samples of `topic`, in log-time order."""
    data, times = _collect(bag, topic, VECTOR3_STAMPED)
    return decode_vector3_stamped(data, times)


def read_accel(bag: BagReader, topic: str) -> AccelSeries:
    """All AccelStamped samples of `topic`, in log-time order."""
    data, times = _collect(bag, topic, ACCEL_STAMPED)
    return decode_accel_stamped(data, times)


def read_joint_state(bag: BagReader, topic: str) -> JointStateSeries:
    """All JointState samples of `topic`, in log-time order."""
    data, times = _collect(bag, topic, JOINT_STATE)
    return decode_joint_state(data, times)


def read_controller_state(bag: BagReader, topic: str) -> ControllerStateSeries:
    """`controller/state` samples of `topic` in the contract layout."""
    return controller_state(read_joint_state(bag, topic))
