"""The direct CDR codecs against rclpy's serializer (the reference) and rosbags."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

from fsm_msgs_py import cdr, convert
from fsm_msgs_py.errors import FrameError, MessageTypeError, NonFiniteError, StampError

TS = get_typestore(Stores.ROS2_JAZZY)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
stamps = st.integers(min_value=0, max_value=(2**31 - 1) * 10**9 + 10**9 - 1)
frames = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=40)


@given(x=finite, y=finite, stamp=stamps, frame=frames)
def test_vector3_encode_is_what_rclpy_deserializes(
    x: float, y: float, stamp: int, frame: str
) -> None:
    data = cdr.Vector3Codec(frame).encode(x, y, stamp)
    msg = deserialize_message(data, Vector3Stamped)
    assert (msg.vector.x, msg.vector.y, msg.vector.z) == (x, y, 0.0)
    assert convert.time_to_ns(msg.header.stamp) == stamp
    assert msg.header.frame_id == frame
    assert len(data) == len(serialize_message(msg))
    other = TS.deserialize_cdr(data, 'geometry_msgs/msg/Vector3Stamped')
    assert (other.vector.x, other.vector.y) == (x, y)


@given(x=finite, y=finite, z=finite, stamp=stamps, frame=frames)
def test_vector3_decode_reads_rclpy_serialization(
    x: float, y: float, z: float, stamp: int, frame: str
) -> None:
    msg = convert.array_to_vector3([x, y], stamp_ns=stamp, frame_id=frame)
    msg.vector.z = z
    assert cdr.decode_vector3(serialize_message(msg)) == (stamp, x, y)


@given(x=finite, y=finite, z=finite, stamp=stamps, frame=frames)
def test_accel_round_trip(x: float, y: float, z: float, stamp: int, frame: str) -> None:
    data = cdr.AccelCodec(frame).encode(x, y, z, stamp)
    msg = deserialize_message(data, AccelStamped)
    assert (msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z) == (x, y, z)
    assert (msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z) == (0.0, 0.0, 0.0)
    assert msg.header.frame_id == frame
    ref = convert.accel_to_msg((x, y, z), None, stamp_ns=stamp, frame_id=frame)
    assert cdr.decode_accel(serialize_message(ref))[:3] == (stamp, x, y)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_is_rejected_like_convert(bad: float) -> None:
    with pytest.raises(NonFiniteError):
        cdr.Vector3Codec('f').encode(bad, 0.0, 0)
    msg = convert.array_to_vector3([0.0, 0.0], stamp_ns=1)
    msg.vector.y = bad
    data = serialize_message(msg)
    with pytest.raises(NonFiniteError):
        cdr.decode_vector3(data)
    assert math.isnan(cdr.decode_vector3_unchecked(data)[2]) or math.isinf(
        cdr.decode_vector3_unchecked(data)[2]
    )
    acc = convert.accel_to_msg((0.0, 0.0, 0.0), None, stamp_ns=1, frame_id='b')
    acc.accel.angular.z = bad
    with pytest.raises(NonFiniteError):
        cdr.decode_accel(serialize_message(acc))


def test_bad_stamps_and_malformed_bytes() -> None:
    with pytest.raises(StampError, match='>= 0'):
        cdr.Vector3Codec('f').encode(0.0, 0.0, -1)
    with pytest.raises(StampError, match='int32'):
        cdr.AccelCodec('f').encode(0.0, 0.0, 0.0, 2**31 * 10**9)
    msg = convert.array_to_vector3([0.0, 0.0], stamp_ns=0)
    msg.header.stamp.nanosec = 10**9
    with pytest.raises(StampError, match='nanosec'):
        cdr.decode_vector3(serialize_message(msg))
    good = serialize_message(convert.array_to_vector3([1.0, 2.0], stamp_ns=5))
    with pytest.raises(MessageTypeError, match='truncated'):
        cdr.decode_vector3(good[:-4])
    with pytest.raises(MessageTypeError, match='CDR'):
        cdr.decode_vector3(b'\x01' * 60)
    with pytest.raises(MessageTypeError):
        cdr.decode_accel(good)  # a Vector3Stamped is too short for an AccelStamped


@given(x=finite, y=finite, stamp=stamps, frame=frames)
def test_big_endian_cdr_from_a_second_serializer_decodes(
    x: float, y: float, stamp: int, frame: str
) -> None:
    sec, nanosec = divmod(stamp, 10**9)
    header = TS.types['std_msgs/msg/Header'](
        stamp=TS.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame
    )
    v3 = TS.types['geometry_msgs/msg/Vector3']
    vec = TS.types['geometry_msgs/msg/Vector3Stamped'](header=header, vector=v3(x=x, y=y, z=1.0))
    data = TS.serialize_cdr(vec, 'geometry_msgs/msg/Vector3Stamped', little_endian=False)
    assert data[:2] == b'\x00\x00'  # really big-endian
    assert cdr.decode_vector3(bytes(data)) == (stamp, x, y)
    acc = TS.types['geometry_msgs/msg/AccelStamped'](
        header=header,
        accel=TS.types['geometry_msgs/msg/Accel'](
            linear=v3(x=x, y=y, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)
        ),
    )
    data = TS.serialize_cdr(acc, 'geometry_msgs/msg/AccelStamped', little_endian=False)
    assert cdr.decode_accel(bytes(data))[:3] == (stamp, x, y)


def test_the_frame_is_checked_when_asked() -> None:
    data = cdr.Vector3Codec('fsm_mirror').encode(1.0, 2.0, 5)
    assert cdr.decode_vector3_unchecked(data, 'measured', b'fsm_mirror') == (5, 1.0, 2.0)
    assert cdr.decode_vector3_unchecked(data, 'measured') == (5, 1.0, 2.0)
    for other in ('fsm_actuator', 'fsm_mirror2', 'fsm_mirro', ''):
        wrong = cdr.Vector3Codec(other).encode(1.0, 2.0, 5)
        with pytest.raises(FrameError, match=f"frame '{other}', expected 'fsm_mirror'"):
            cdr.decode_vector3_unchecked(wrong, 'measured', b'fsm_mirror')


# -- the vectorized codecs and the JointState layout, against rosbags (both byte orders) -----

names = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), max_size=12)


def _rosbags_joint_state(stamp: int, frame: str, joint: list[str], arrays: list[list[float]]):
    sec, nanosec = divmod(stamp, 10**9)
    header = TS.types['std_msgs/msg/Header'](
        stamp=TS.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame
    )
    pos, vel, eff = (np.asarray(a, dtype=np.float64) for a in arrays)
    return TS.types['sensor_msgs/msg/JointState'](
        header=header, name=joint, position=pos, velocity=vel, effort=eff
    )


@given(
    rows=st.lists(st.tuples(stamps, st.tuples(finite, finite, finite)), min_size=1, max_size=20),
    frame=frames,
    little=st.booleans(),
)
def test_vectorized_stamped_codecs_agree_with_rosbags(rows, frame: str, little: bool) -> None:
    t = [r[0] for r in rows]
    xyz = np.array([r[1] for r in rows])
    encoded = cdr.encode_vector3_stamped(t, xyz, frame)
    for data, (stamp, v) in zip(encoded, rows, strict=True):
        msg = TS.deserialize_cdr(data, 'geometry_msgs/msg/Vector3Stamped')
        assert (msg.vector.x, msg.vector.y, msg.vector.z) == v
        assert msg.header.frame_id == frame
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
    # decode what rosbags writes, in either byte order
    theirs = [
        bytes(
            TS.serialize_cdr(
                TS.deserialize_cdr(d, 'geometry_msgs/msg/Vector3Stamped'),
                'geometry_msgs/msg/Vector3Stamped',
                little_endian=little,
            )
        )
        for d in encoded
    ]
    block = cdr.decode_stamped(theirs, 3, 'Vector3Stamped')
    assert block.stamp_ns.tolist() == t
    assert np.array_equal(block.values, xyz)
    assert [block.frame_ids[i] for i in block.frame_index] == [frame] * len(rows)
    assert cdr.header_stamps(theirs).tolist() == t
    assert [cdr.header_stamp(d) for d in theirs] == t


@given(
    stamp=stamps,
    frame=frames,
    joint=st.lists(names, max_size=5),
    little=st.booleans(),
    data=st.data(),
)
def test_joint_state_decoding_agrees_with_rosbags(stamp, frame, joint, little, data) -> None:
    arrays = [data.draw(st.lists(finite, max_size=6)) for _ in range(3)]
    msg = _rosbags_joint_state(stamp, frame, joint, arrays)
    raw = bytes(TS.serialize_cdr(msg, 'sensor_msgs/msg/JointState', little_endian=little))
    row = cdr.decode_joint_state(raw)
    assert row == (stamp, frame, tuple(joint), *(tuple(a) for a in arrays))


def test_joint_states_and_the_controller_state_encode_what_rosbags_reads() -> None:
    stamps_ns = [0, 200_000, 400_000, 600_000]
    modes = ['pid', 'pid', 'arc', 'pid']
    err = np.array([[1e-6, -2e-6], [3e-6, 4e-6], [5e-6, 6e-6], [7e-6, 8e-6]])
    dist = -err
    encoded = cdr.encode_controller_state(stamps_ns, modes, [0, 0, 2, 0], err, None, dist)
    for i, data in enumerate(encoded):
        msg = TS.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        assert list(msg.name) == ['tip', 'tilt', f'mode/{modes[i]}']
        assert msg.position.tolist() == [*err[i], [0, 0, 2, 0][i]]
        assert msg.velocity.tolist() == [0.0, 0.0, 0.0]
        assert msg.effort.tolist() == [*dist[i], 0.0]
        assert msg.header.frame_id == 'fsm_mirror'
        # and rclpy's message equals the contract converter's reading of it
        state = convert.msg_to_state(
            deserialize_message(data, convert.message_class('sensor_msgs/msg/JointState'))
        )
        assert state.mode == modes[i]
        assert state.stamp_ns == stamps_ns[i]
    got_stamps, got_modes = cdr.controller_modes(encoded)
    assert got_stamps.tolist() == stamps_ns
    assert got_modes == modes
    with pytest.raises(MessageTypeError, match='names must be'):
        cdr.controller_modes(cdr.encode_joint_states([0], [('a', 'b')], [[1, 2]], [[]], [[]]))


def test_shift_stamp_keeps_the_byte_order() -> None:
    data = cdr.encode_vector3_stamped([1_999_999_999], [[1.0, 2.0]])[0]
    assert cdr.header_stamp(cdr.shift_stamp(data, 1)) == 2_000_000_000
    big = bytes(
        TS.serialize_cdr(
            TS.deserialize_cdr(data, 'geometry_msgs/msg/Vector3Stamped'),
            'geometry_msgs/msg/Vector3Stamped',
            little_endian=False,
        )
    )
    moved = cdr.shift_stamp(big, 10**9)
    assert moved[:2] == b'\x00\x00'
    assert TS.deserialize_cdr(moved, 'geometry_msgs/msg/Vector3Stamped').header.stamp.sec == 2
    with pytest.raises(StampError, match='out of range'):
        cdr.shift_stamp(data, -(2 * 10**9))
    with pytest.raises(MessageTypeError, match='not XCDR1'):
        cdr.header_stamp(b'\x00\x07' + data[2:])


@given(
    stamp=stamps,
    mode=st.sampled_from(['pid', 'dob', 'arc', 'excite']),
    mode_id=st.integers(0, 9),
    values=st.tuples(*([finite] * 6)),
)
def test_the_controller_state_codec_is_what_the_converter_and_rclpy_say(
    stamp: int, mode: str, mode_id: int, values: tuple[float, ...]
) -> None:
    err, vel, dist = values[0:2], values[2:4], values[4:6]
    data = cdr.ControllerStateCodec().encode(stamp, mode, mode_id, err, vel, dist)
    ref = convert.state_to_msg(
        convert.ControllerState(
            stamp_ns=stamp,
            mode=mode,
            mode_id=mode_id,
            error=np.array(err),
            velocity=np.array(vel),
            disturbance=np.array(dist),
        )
    )
    # Fast CDR leaves padding bytes uninitialized: compare what every reader decodes
    assert len(data) == len(serialize_message(ref))
    back = convert.msg_to_state(deserialize_message(data, type(ref)))
    assert (back.stamp_ns, back.mode, back.mode_id) == (stamp, mode, mode_id)
    assert tuple(back.error) == err
    assert tuple(back.velocity) == vel
    assert tuple(back.disturbance) == dist
    theirs = TS.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
    assert theirs.position.tolist() == [*err, float(mode_id)]
    assert cdr.encode_controller_state([stamp], mode, mode_id, [err], [vel], [dist])[0] == data


def test_the_controller_state_codec_rejects_what_the_converter_rejects() -> None:
    codec = cdr.ControllerStateCodec()
    with pytest.raises(NonFiniteError):
        codec.encode(0, 'pid', 0, (math.nan, 0.0), (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(MessageTypeError, match='mode must be'):
        codec.encode(0, 'a/b', 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(StampError):
        codec.encode(-1, 'pid', 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


@given(lin=st.tuples(finite, finite), ang=st.tuples(finite, finite), stamp=stamps, frame=frames)
def test_accel_angular_round_trip(
    lin: tuple[float, float], ang: tuple[float, float], stamp: int, frame: str
) -> None:
    data = cdr.AccelCodec(frame).encode(lin[0], lin[1], 0.0, stamp, ang[0], ang[1])
    msg = deserialize_message(data, AccelStamped)
    assert (msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z) == (*ang, 0.0)
    assert cdr.decode_accel(data) == (stamp, *lin, *ang)
    assert cdr.decode_accel_unchecked(data, frame=frame.encode()) == (stamp, *lin, *ang)
    if frame != 'other':
        with pytest.raises(FrameError):
            cdr.decode_accel_unchecked(data, frame=b'other')


@given(x=finite, y=finite, stamp=stamps, frame=frames, little=st.booleans())
def test_imu_linear_acceleration_from_a_second_serializer(
    x: float, y: float, stamp: int, frame: str, little: bool
) -> None:
    # rosbags writes the sensor_msgs/Imu; the orientation etc. are filled with other numbers
    # so that an offset error would show.
    sec, nanosec = divmod(stamp, 10**9)
    header = TS.types['std_msgs/msg/Header'](
        stamp=TS.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame
    )
    v3 = TS.types['geometry_msgs/msg/Vector3']
    imu = TS.types['sensor_msgs/msg/Imu'](
        header=header,
        orientation=TS.types['geometry_msgs/msg/Quaternion'](x=0.1, y=0.2, z=0.3, w=0.9),
        orientation_covariance=np.arange(9, dtype=np.float64),
        angular_velocity=v3(x=7.0, y=8.0, z=9.0),
        angular_velocity_covariance=np.arange(9, dtype=np.float64) + 10,
        linear_acceleration=v3(x=x, y=y, z=-9.81),
        linear_acceleration_covariance=np.arange(9, dtype=np.float64) + 20,
    )
    data = bytes(TS.serialize_cdr(imu, 'sensor_msgs/msg/Imu', little_endian=little))
    assert cdr.decode_imu_accel_unchecked(data) == (stamp, x, y)
    assert cdr.decode_imu_accel_unchecked(data, frame=frame.encode()) == (stamp, x, y)
    with pytest.raises(MessageTypeError):
        cdr.decode_imu_accel_unchecked(data[:100])
