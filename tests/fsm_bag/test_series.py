"""Fast numpy decoders against rclpy's own (de)serialization, for any frame_id length."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from fsm_bag import (
    BagWriter,
    decode_accel_stamped,
    decode_joint_state,
    decode_vector3_stamped,
    open_bag,
    read_accel,
    read_controller_state,
    read_joint_state,
    read_vector3,
)
from fsm_bag.errors import BagError
from fsm_bag.series import MODE_PREFIX, controller_state
from fsm_msgs_py import convert

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
frame_ids = st.text(
    alphabet=st.characters(codec='utf-8', exclude_categories=('Cs', 'Cc')), max_size=24
)
stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 10**9 - 1))


def _vector(frame: str, stamp: tuple[int, int], xyz: tuple[float, float, float]) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.vector.x, msg.vector.y, msg.vector.z = xyz
    return msg


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(frame_ids, stamps, st.tuples(finite, finite, finite)), max_size=40))
def test_vector3_stamped_any_frame_id(samples):
    msgs = [_vector(*s) for s in samples]
    series = decode_vector3_stamped([serialize_message(m) for m in msgs], range(len(msgs)))
    assert len(series) == len(msgs)
    assert series.log_time_ns.tolist() == list(range(len(msgs)))
    for i, (frame, (sec, nsec), xyz) in enumerate(samples):
        assert series.stamp_ns[i] == sec * 10**9 + nsec
        assert tuple(series.vector[i]) == xyz
        assert series.frame_ids[series.frame_index[i]] == frame
    assert series.x.tolist() == [s[2][0] for s in samples]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(frame_ids, stamps, st.lists(finite, min_size=6, max_size=6)), max_size=30)
)
def test_accel_stamped_any_frame_id(samples):
    msgs = []
    for frame, stamp, values in samples:
        msg = AccelStamped()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        a = msg.accel
        a.linear.x, a.linear.y, a.linear.z, a.angular.x, a.angular.y, a.angular.z = values
        msgs.append(msg)
    series = decode_accel_stamped([serialize_message(m) for m in msgs])
    for i, (frame, (sec, nsec), values) in enumerate(samples):
        assert series.stamp_ns[i] == sec * 10**9 + nsec
        assert series.linear[i].tolist() == values[:3]
        assert series.angular[i].tolist() == values[3:]
        assert series.frame_ids[series.frame_index[i]] == frame


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            frame_ids,
            stamps,
            st.lists(frame_ids, max_size=4),
            st.lists(finite, max_size=4),
            st.lists(finite, max_size=4),
            st.lists(finite, max_size=4),
        ),
        max_size=20,
    )
)
def test_joint_state_any_lengths(samples):
    msgs = []
    for frame, stamp, names, pos, vel, eff in samples:
        msg = JointState()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        msg.name, msg.position, msg.velocity, msg.effort = names, pos, vel, eff
        msgs.append(msg)
    series = decode_joint_state([serialize_message(m) for m in msgs])
    for i, (frame, (sec, nsec), names, pos, vel, eff) in enumerate(samples):
        assert series.stamp_ns[i] == sec * 10**9 + nsec
        assert series.frame_ids[series.frame_index[i]] == frame
        assert series.name_sets[series.name_index[i]] == tuple(names)
        for got, want in ((series.position, pos), (series.velocity, vel), (series.effort, eff)):
            row = got[i].tolist()
            assert row[: len(want)] == want
            assert all(math.isnan(v) for v in row[len(want) :])


def test_series_from_a_bag_match_the_contract_converters(tmp_path, stream, kit):
    path = kit.write_bag(tmp_path / 'b', stream).path
    with open_bag(path) as bag:
        measured = read_vector3(bag, kit.MEASURED)
        reference = read_vector3(bag, kit.REFERENCE)
        accel = read_accel(bag, kit.BASE_ACCEL)
        joint = read_joint_state(bag, kit.STATE)
        state = read_controller_state(bag, kit.STATE)
        with pytest.raises(BagError, match='carries'):
            read_vector3(bag, kit.BASE_ACCEL)
        with pytest.raises(BagError, match='not in bag'):
            read_vector3(bag, '/fsm/nope')
    sent = {t: [s for s in stream if s.topic == t] for t in kit.TYPES}
    for series, topic in ((measured, kit.MEASURED), (reference, kit.REFERENCE)):
        assert series.log_time_ns.tolist() == [s.log_time_ns for s in sent[topic]]
        for i, s in enumerate(sent[topic]):
            stamp, _ = convert.vector3_to_array(s.msg)
            assert series.stamp_ns[i] == stamp
            assert series.vector[i].tolist() == [s.msg.vector.x, s.msg.vector.y, s.msg.vector.z]
            assert series.frame_ids[series.frame_index[i]] == s.msg.header.frame_id
    assert len(reference.frame_ids) == 8  # '' and seven lengths of the long frame id
    for i, s in enumerate(sent[kit.BASE_ACCEL]):
        stamp, lin, ang = convert.msg_to_accel(s.msg)
        assert accel.stamp_ns[i] == stamp
        assert accel.linear[i].tolist() == lin.tolist()
        assert accel.angular[i].tolist() == ang.tolist()
    assert len(joint) == len(state) == len(sent[kit.STATE])
    assert state.modes == ('pid', 'arc')
    for i, s in enumerate(sent[kit.STATE]):
        want = convert.msg_to_state(s.msg)
        assert state.stamp_ns[i] == want.stamp_ns
        assert state.error[i].tolist() == want.error.tolist()
        assert state.velocity[i].tolist() == want.velocity.tolist()
        assert state.disturbance[i].tolist() == want.disturbance.tolist()
        assert state.mode_id[i] == want.mode_id
        assert state.mode[i] == want.mode
    assert MODE_PREFIX == convert.MODE_PREFIX


def test_controller_state_rejects_other_layouts():
    msg = JointState(name=['a', 'b'], position=[1.0, 2.0], velocity=[], effort=[])
    with pytest.raises(BagError, match='names must be'):
        controller_state(decode_joint_state([serialize_message(msg)]))


def test_malformed_payloads_are_clear_errors():
    msg = _vector('fsm_mirror', (1, 2), (1.0, 2.0, 3.0))
    big_endian = bytes(
        TYPESTORE.serialize_cdr(
            TYPESTORE.deserialize_cdr(serialize_message(msg), 'geometry_msgs/msg/Vector3Stamped'),
            'geometry_msgs/msg/Vector3Stamped',
            little_endian=False,
        )
    )
    # one endianness policy with the hot path (fsm_msgs_py.cdr): big-endian decodes too
    both = decode_vector3_stamped([big_endian, serialize_message(msg)])
    assert both.stamp_ns.tolist() == [1_000_000_002, 1_000_000_002]
    assert both.vector.tolist() == [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]
    assert both.frame_ids == ('fsm_mirror',)
    xcdr2 = b'\x00\x07' + serialize_message(msg)[2:]
    with pytest.raises(BagError, match='not XCDR1'):
        decode_vector3_stamped([xcdr2])
    with pytest.raises(BagError, match='truncated'):
        decode_vector3_stamped([serialize_message(msg)[:30]])
    with pytest.raises(BagError, match='truncated'):
        decode_vector3_stamped([b'\x00\x01\x00\x00'])
    with pytest.raises(BagError, match='malformed'):
        decode_joint_state([serialize_message(JointState(name=['x']))[:22]])
    empty = decode_vector3_stamped([])
    assert len(empty) == 0
    assert empty.vector.shape == (0, 3)


def test_vector3_decoding_is_fast(tmp_path):
    n = 100_000
    msg = _vector('fsm_mirror', (0, 0), (0.0, 0.0, 0.0))
    data = []
    for i in range(n):
        msg.vector.x = float(i)
        data.append(serialize_message(msg))
    with BagWriter(tmp_path / 'fast') as writer:
        writer.add_topic('/fsm/measured', 'geometry_msgs/msg/Vector3Stamped')
        for i, raw in enumerate(data):
            writer.write('/fsm/measured', i, raw)
    start = time.perf_counter()
    with open_bag(tmp_path / 'fast') as bag:
        series = read_vector3(bag, '/fsm/measured')
    elapsed = time.perf_counter() - start
    assert np.array_equal(series.x, np.arange(n, dtype=float))
    assert elapsed < 10.0, f'{n / elapsed:.0f} messages/s'
