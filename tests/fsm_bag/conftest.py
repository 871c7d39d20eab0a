"""Shared helpers of the bag tests: a sample recording and three independent readers.

The three readers never share code with the writer under test:
- rosbags: `rosbags.highlevel.AnyReader` for the bag, rosbags' CDR deserializer for values;
- mcap: `mcap.reader.make_reader` with `mcap_ros2.decoder.DecoderFactory`, file by file;
- rclpy: `rclpy.serialization.deserialize_message` with the real message classes.

rosbags' `deserialize_cdr` rejects messages with more than 3 bytes of trailing padding, but
rclpy (Fast CDR 2) pads serialized messages to 8 bytes; the helper calls rosbags' generated
deserializer directly and checks that only padding is left over.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
import types
from array import array
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterValue
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock

from fsm_bag import BagWriter, BagWriterOptions, QosProfile, contract_qos
from fsm_bag.stored_qos import INFINITE, Durability, Reliability
from fsm_msgs_py.convert import ControllerState, accel_to_msg, array_to_vector3, state_to_msg

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000
PERIOD = 200_000  # 5 kHz

MEASURED = '/fsm/measured'
REFERENCE = '/fsm/reference'
BASE_ACCEL = '/fsm/base_accel'
STATE = '/fsm/controller/state'
CLOCK = '/clock'
DIAG = '/diagnostics'
PARAMS = '/parameter_events'

TYPES = {
    MEASURED: 'geometry_msgs/msg/Vector3Stamped',
    REFERENCE: 'geometry_msgs/msg/Vector3Stamped',
    BASE_ACCEL: 'geometry_msgs/msg/AccelStamped',
    STATE: 'sensor_msgs/msg/JointState',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    DIAG: 'diagnostic_msgs/msg/DiagnosticArray',
    PARAMS: 'rcl_interfaces/msg/ParameterEvent',
}
QOS = {
    MEASURED: contract_qos('stream'),
    REFERENCE: contract_qos('stream'),
    BASE_ACCEL: QosProfile(depth=5, reliability=Reliability.BEST_EFFORT),
    STATE: contract_qos('stream'),
    CLOCK: contract_qos('clock'),
    DIAG: QosProfile(
        depth=100, deadline=INFINITE, lifespan=INFINITE, liveliness_lease_duration=INFINITE
    ),
    PARAMS: QosProfile(depth=1000, durability=Durability.TRANSIENT_LOCAL),
}


@dataclass(frozen=True)
class Sent:
    """One message as written: topic, type, log time, rclpy object, CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any
    data: bytes


def make_stream(n: int) -> list[Sent]:
    """A deterministic mixed recording: n control samples plus the slow topics."""
    out: list[Sent] = []

    def add(topic: str, log: int, msg: Any) -> None:
        out.append(Sent(topic, TYPES[topic], log, msg, serialize_message(msg)))

    for i in range(n):
        t = T0 + i * PERIOD
        stamp = i * PERIOD
        add(MEASURED, t, array_to_vector3([1e-6 * i, -2e-6 * i], stamp_ns=stamp))
        ref = Vector3Stamped()
        ref.header.stamp = Time(sec=stamp // 10**9, nanosec=stamp % 10**9)
        ref.header.frame_id = '' if i % 2 else 'los_tracker/a/much/longer/frame_id_' + 'x' * (i % 7)
        ref.vector.x, ref.vector.y, ref.vector.z = 0.25 * i, -0.5, float(i % 3)
        add(REFERENCE, t + 1, ref)
        if i % 5 == 0:
            add(
                BASE_ACCEL,
                t + 2,
                accel_to_msg(
                    [0.1 * i, -0.2 * i, 9.81],
                    [0.01, 0.02, 0.0],
                    stamp_ns=stamp,
                    frame_id='fsm_base',
                ),
            )
        mode = 'pid' if i < n // 2 else 'arc'
        state = ControllerState(
            stamp_ns=stamp,
            mode=mode,
            mode_id=0 if mode == 'pid' else 2,
            error=np.array([1e-7 * i, -1e-7 * i]),
            velocity=np.array([1e-3, 2e-3 * i]),
            disturbance=np.array([0.5, -0.5 * i]),
        )
        add(STATE, t + 3, state_to_msg(state))
        if i % 10 == 0:
            add(CLOCK, t + 4, Clock(clock=Time(sec=stamp // 10**9, nanosec=stamp % 10**9)))
        if i % 25 == 0:
            diag = DiagnosticArray()
            diag.header.stamp = Time(sec=1, nanosec=i)
            diag.status = [
                DiagnosticStatus(
                    level=DiagnosticStatus.WARN if i % 50 else DiagnosticStatus.OK,
                    name='fsm/controller: loop',
                    message=f'period error {i} µs',
                    hardware_id='fsm-0',
                    values=[KeyValue(key='rms_urad', value=f'{0.1 * i:.3f}')],
                )
            ]
            add(DIAG, t + 5, diag)
        if i % 40 == 0:
            value = ParameterValue(
                type=4,
                string_value=mode,
                integer_array_value=[i, -i],
                double_array_value=[0.5 * i],
                string_array_value=['a', 'bc'],
                byte_array_value=[b'\x01', b'\xff'],
            )
            event = ParameterEvent(node='/fsm/controller', stamp=Time(sec=2, nanosec=i))
            event.changed_parameters = [Parameter(name='mode', value=value)]
            add(PARAMS, t + 6, event)
    return out


def write_bag(path: Path, sent: list[Sent], options: BagWriterOptions | None = None) -> BagWriter:
    with BagWriter(path, options=options) as writer:
        for topic, msgtype in TYPES.items():
            writer.add_topic(topic, msgtype, qos=QOS[topic])
        for s in sent:
            writer.write(s.topic, s.log_time_ns, s.data)
    return writer


def normalize(value: Any) -> Any:
    """Plain Python form of a message from rclpy, rosbags or mcap_ros2."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {f: normalize(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: normalize(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if not f.name.startswith('__') and not f.name.isupper()  # skip constants
        }
    slots = getattr(type(value), '__slots__', None)
    if slots and type(value).__module__.startswith('mcap_ros2'):
        return {f: normalize(getattr(value, f)) for f in slots}
    if isinstance(value, bytes | bytearray):
        # rclpy: a `byte` field is bytes of length 1, a `byte[]` a list of those
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, np.ndarray) and value.dtype == np.int8:
        value = value.view(np.uint8)  # rosbags reads ROS `byte[]` as int8; others as octets
    if isinstance(value, np.ndarray | array | list | tuple):
        return [normalize(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def rosbags_decode(raw: bytes | memoryview, msgtype: str) -> Any:
    """rosbags' generated CDR deserializer, tolerant of Fast CDR's 8-byte end padding."""
    raw = bytes(raw)
    assert raw[:2] == b'\x00\x01', 'little-endian XCDR1 expected'
    msgdef = TYPESTORE.get_msgdef(msgtype)
    message, pos = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, TYPESTORE)
    assert len(raw) - 4 - pos < 8, f'{len(raw) - 4 - pos} bytes left after {msgtype}'
    return message


def rclpy_class(msgtype: str) -> Any:
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


Decoded = dict[str, list[tuple[int, Any]]]


def read_rosbags(path: Path) -> tuple[Decoded, dict[str, int]]:
    """Per topic (log time, normalized message) via AnyReader, and its connection counts."""
    out: Decoded = defaultdict(list)
    with AnyReader([path]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for conn, timestamp, raw in reader.messages():
            out[conn.topic].append((timestamp, normalize(rosbags_decode(raw, conn.msgtype))))
    return dict(out), counts


def mcap_files(path: Path) -> list[Path]:
    """The bag's storage files in split order (NAME_0, NAME_1, ..., NAME_10)."""
    return sorted(path.glob('*.mcap'), key=lambda p: (len(p.name), p.name))


def read_mcap(path: Path) -> tuple[Decoded, dict[str, int]]:
    """Per topic (log time, normalized message) via mcap + mcap_ros2, over every file."""
    out: Decoded = defaultdict(list)
    counts: dict[str, int] = defaultdict(int)
    for file in mcap_files(path):
        with open(file, 'rb') as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            assert summary is not None
            assert summary.statistics is not None
            for cid, count in summary.statistics.channel_message_counts.items():
                counts[summary.channels[cid].topic] += count
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                out[channel.topic].append((message.log_time, normalize(decoded)))
    return dict(out), dict(counts)


def read_rclpy(path: Path) -> Decoded:
    """Per topic (log time, normalized message): raw bytes from mcap, rclpy deserializes."""
    out: Decoded = defaultdict(list)
    for file in mcap_files(path):
        with open(file, 'rb') as handle:
            reader = make_reader(handle)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                assert schema is not None
                cls = rclpy_class(schema.name)
                out[channel.topic].append(
                    (message.log_time, normalize(deserialize_message(message.data, cls)))
                )
    return dict(out)


def expected(sent: list[Sent]) -> Decoded:
    out: Decoded = defaultdict(list)
    for s in sent:
        out[s.topic].append((s.log_time_ns, normalize(s.msg)))
    return dict(out)


def assert_three_readers(path: Path, sent: list[Sent]) -> None:
    """All three independent readers return exactly what was sent."""
    want = expected(sent)
    want_counts = {t: len(v) for t, v in want.items()}
    by_rosbags, rosbags_counts = read_rosbags(path)
    by_mcap, mcap_counts = read_mcap(path)
    by_rclpy = read_rclpy(path)
    assert {t: c for t, c in rosbags_counts.items() if c} == want_counts
    assert {t: c for t, c in mcap_counts.items() if c} == want_counts
    for name, got in (('rosbags', by_rosbags), ('mcap', by_mcap), ('rclpy', by_rclpy)):
        assert set(got) == set(want), name
        for topic, items in want.items():
            assert sorted(got[topic], key=lambda x: x[0]) == items, f'{name} {topic}'


@pytest.fixture(scope='session')
def kit() -> types.ModuleType:
    """This module: the tests call its helpers as `kit.assert_three_readers(...)`."""
    return sys.modules[__name__]


@pytest.fixture(scope='session')
def stream() -> list[Sent]:
    return make_stream(400)


@pytest.fixture
def bag_factory(tmp_path: Path) -> Iterator[Callable[..., Path]]:
    counter = iter(range(1000))

    def make(sent: list[Sent], options: BagWriterOptions | None = None) -> Path:
        path = tmp_path / f'bag{next(counter)}'
        write_bag(path, sent, options)
        return path

    return make


def pytest_configure(config: pytest.Config) -> None:
    # lark (mcap_ros2's message definition parser) imports the deprecated sre_parse
    config.addinivalue_line('filterwarnings', 'ignore::DeprecationWarning:lark.*')
