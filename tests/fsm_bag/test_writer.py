"""BagWriter output read back by three independent readers, and checked field by field
against rosbag2's metadata version 9 / mcap storage conventions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import IndexType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from fsm_bag import (
    BagWriter,
    BagWriterOptions,
    QosProfile,
    open_bag,
    qos_from_rclpy,
)
from fsm_bag.definitions import lookup_type
from fsm_bag.errors import BagError
from fsm_bag.stored_qos import INFINITE, contract_qos, dump_qos_profiles, parse_qos_profiles

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
SHARE = Path(__file__).resolve().parents[3] / '.venv' / 'share'

# Keys rosbag2's yaml-cpp decoder (rosbag2_storage/yaml.hpp) requires for version 9.
REQUIRED_TOP = {
    'version',
    'storage_identifier',
    'duration',
    'starting_time',
    'message_count',
    'topics_with_message_count',
    'compression_format',
    'compression_mode',
    'relative_file_paths',
    'files',
    'custom_data',
    'ros_distro',
}
REQUIRED_TOPIC = {
    'name',
    'type',
    'serialization_format',
    'offered_qos_profiles',
    'type_description_hash',
}
REQUIRED_QOS = {
    'history',
    'depth',
    'reliability',
    'durability',
    'deadline',
    'lifespan',
    'liveliness',
    'liveliness_lease_duration',
    'avoid_ros_namespace_conventions',
}


def test_three_independent_readers_agree_with_what_was_written(bag_factory, stream, kit):
    path = bag_factory(stream)
    kit.assert_three_readers(path, stream)


def test_own_reader_returns_the_exact_bytes_in_log_time_order(bag_factory, stream, kit):
    path = bag_factory(stream)
    with open_bag(path) as bag:
        got = list(bag.messages())
        assert [(m.topic, m.msgtype, m.log_time_ns, m.data) for m in got] == [
            (s.topic, s.msgtype, s.log_time_ns, s.data) for s in stream
        ]
        assert {n: t.count for n, t in bag.topics.items()} == {
            t: sum(1 for s in stream if s.topic == t) for t in kit.TYPES
        }
        assert bag.start_ns == stream[0].log_time_ns
        assert bag.end_ns == max(s.log_time_ns for s in stream)
        assert bag.duration_ns == bag.end_ns - bag.start_ns
        only = list(bag.messages([kit.MEASURED, kit.CLOCK]))
        assert [m.data for m in only] == [
            s.data for s in stream if s.topic in (kit.MEASURED, kit.CLOCK)
        ]
        window = list(
            bag.messages(
                kit.MEASURED, start_ns=kit.T0 + 10 * kit.PERIOD, end_ns=kit.T0 + 20 * kit.PERIOD
            )
        )
        assert len(window) == 10
        with pytest.raises(BagError, match='not in bag'):
            list(bag.messages('/nope'))


def test_metadata_yaml_has_every_field_rosbag2_requires(bag_factory, stream, kit):
    path = bag_factory(stream, BagWriterOptions(custom_data={'scenario': 'paper', 'seed': '7'}))
    doc = yaml.safe_load((path / 'metadata.yaml').read_text())
    assert set(doc) == {'rosbag2_bagfile_information'}
    info = doc['rosbag2_bagfile_information']
    assert set(info) == REQUIRED_TOP
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['compression_format'] == ''
    assert info['compression_mode'] == ''
    assert info['custom_data'] == {'scenario': 'paper', 'seed': '7'}
    assert info['relative_file_paths'] == [f'{path.name}_0.mcap']
    assert info['message_count'] == len(stream)
    start = stream[0].log_time_ns
    end = max(s.log_time_ns for s in stream)
    assert info['starting_time'] == {'nanoseconds_since_epoch': start}
    assert info['duration'] == {'nanoseconds': end - start}
    assert info['files'] == [
        {
            'path': f'{path.name}_0.mcap',
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': end - start},
            'message_count': len(stream),
        }
    ]
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(kit.TYPES)
    for name, entry in topics.items():
        meta = entry['topic_metadata']
        assert set(meta) == REQUIRED_TOPIC
        assert meta['type'] == kit.TYPES[name]
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == TYPESTORE.hash_rihs01(kit.TYPES[name])
        assert entry['message_count'] == sum(1 for s in stream if s.topic == name)
        # version 9: a YAML list of profiles with policy names, not a string of integers
        assert isinstance(meta['offered_qos_profiles'], list)
        for profile in meta['offered_qos_profiles']:
            assert set(profile) == REQUIRED_QOS
            assert isinstance(profile['reliability'], str)
        assert parse_qos_profiles(meta['offered_qos_profiles']) == (kit.QOS[name],)
    diag = topics[kit.DIAG]['topic_metadata']['offered_qos_profiles'][0]
    assert diag['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert topics[kit.PARAMS]['topic_metadata']['offered_qos_profiles'][0]['durability'] == (
        'transient_local'
    )
    assert (
        topics[kit.BASE_ACCEL]['topic_metadata']['offered_qos_profiles'][0]['reliability']
        == 'best_effort'
    )


def test_mcap_follows_the_ros2_profile_as_rosbag2_writes_it(bag_factory, stream, kit):
    path = bag_factory(stream)
    with open(path / f'{path.name}_0.mcap', 'rb') as handle:
        reader = make_reader(handle, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = list(reader.iter_metadata())
    assert header.profile == 'ros2'
    assert summary is not None
    assert summary.statistics is not None
    assert summary.statistics.message_count == len(stream)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == set(kit.TYPES.values())  # one schema per type, not per topic
    for name, schema in schemas.items():
        assert schema.encoding == 'ros2msg'
        definition, _ = TYPESTORE.generate_msgdef(name, ros_version=2)
        assert schema.data.decode() == definition
    assert '=' * 80 + '\nMSG: std_msgs/Header\n' in schemas[kit.TYPES[kit.MEASURED]].data.decode()
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert schemas[kit.TYPES[channel.topic]].id == channel.schema_id
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel.metadata['topic_type_hash'] == TYPESTORE.hash_rihs01(
            kit.TYPES[channel.topic]
        )
        # a YAML string (rosbag2's serialize_rclcpp_qos_vector), v9 policy names
        text = channel.metadata['offered_qos_profiles']
        assert text.startswith('- history: ')
        assert parse_qos_profiles(text) == (kit.QOS[channel.topic],)
    # the rosbag2 record: serialized metadata, written at open and again at close
    records = [m for m in metadata if m.name == 'rosbag2']
    assert len(records) == 2
    final = yaml.safe_load(records[-1].metadata['serialized_metadata'])
    on_disk = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert final == on_disk
    assert summary.chunk_indexes
    assert all(c.compression == 'zstd' for c in summary.chunk_indexes)


def test_type_hash_matches_rosbags_and_the_ros_generated_description():
    for msgtype in ('geometry_msgs/msg/Vector3Stamped', 'sensor_msgs/msg/JointState'):
        info = lookup_type(msgtype)
        assert info.type_hash == TYPESTORE.hash_rihs01(msgtype)
        pkg, _, name = msgtype.split('/')
        described = SHARE / pkg / 'msg' / f'{name}.json'
        if described.is_file():  # rosidl's own type description (independent of rosbags)
            hashes = json.loads(described.read_text())['type_hashes']
            assert hashes[0]['type_name'] == msgtype
            assert hashes[0]['hash_string'] == info.type_hash


def test_reads_a_bag_written_by_rosbags_own_writer(tmp_path, stream, kit):
    path = tmp_path / 'by_rosbags'
    conns = {}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, msgtype in kit.TYPES.items():
            conns[topic] = writer.add_connection(topic, msgtype, typestore=TYPESTORE)
        for s in stream:
            writer.write(conns[s.topic], s.log_time_ns, s.data)
    with open_bag(path) as bag:
        assert bag.message_count == len(stream)
        assert {n: t.msgtype for n, t in bag.topics.items()} == kit.TYPES
        got = [(m.topic, m.log_time_ns, m.data) for m in bag.messages()]
    assert got == [(s.topic, s.log_time_ns, s.data) for s in stream]


def test_the_rclpy_and_the_bag_adapters_of_the_qos_table_agree():
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile

    from fsm_msgs_py.topics import ALL_TOPICS
    from fsm_runtime import qos_profiles as contract

    for spec in ALL_TOPICS:
        assert qos_from_rclpy(contract.publisher_qos(spec)) == contract_qos(spec.qos), spec.name
    infinite = QoSProfile(depth=3, deadline=Duration(nanoseconds=2**63 - 1))
    assert qos_from_rclpy(infinite).deadline == INFINITE
    assert qos_from_rclpy(contract.STREAM_SUB_SENSOR).reliability == 'best_effort'
    with pytest.raises(BagError):
        qos_from_rclpy(object())


def test_qos_yaml_round_trip_and_v8_integers():
    profiles = (QosProfile(depth=7, deadline=INFINITE), contract_qos('latched'))
    assert parse_qos_profiles(dump_qos_profiles(profiles)) == profiles
    assert dump_qos_profiles(()) == ''
    v8 = '- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n  deadline: {sec: 0, nsec: 0}\n'
    (parsed,) = parse_qos_profiles(v8)
    assert (parsed.reliability, parsed.durability, parsed.depth) == (
        'best_effort',
        'transient_local',
        5,
    )


def test_writer_rejects_misuse(tmp_path):
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic('/a', 'std_msgs/String')  # pkg/Type is normalized
        assert writer.topics[0].msgtype == 'std_msgs/msg/String'
        with pytest.raises(BagError, match='not added'):
            writer.write('/b', 0, b'\x00\x01\x00\x00')
        with pytest.raises(BagError, match='already added'):
            writer.add_topic('/a', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='fully qualified'):
            writer.add_topic('relative', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='unknown to the Jazzy typestore'):
            writer.add_topic('/c', 'my_msgs/msg/Custom')
        with pytest.raises(BagError, match='timestamps'):
            writer.write('/a', -1, b'')
        with pytest.raises(TypeError):
            writer.write('/a', 1.5, b'')  # type: ignore[arg-type]
    with pytest.raises(BagError, match='closed'):
        writer.write('/a', 0, b'')
    with pytest.raises(BagError, match='already exists'):
        BagWriter(tmp_path / 'b')
    for bad in (
        {'compression': 'gzip'},
        {'max_file_size': 10},
        {'max_file_duration_s': 0.0},
        {'flush_interval_s': -1.0},
        {'chunk_size': 0},
    ):
        with pytest.raises(BagError):
            BagWriterOptions(**bad)  # type: ignore[arg-type]


def test_custom_type_with_explicit_definition(tmp_path):
    definition = 'float64 a\nstring b\n'
    with BagWriter(tmp_path / 'c') as writer:
        writer.add_topic(
            '/custom', 'my_msgs/msg/Thing', definition=definition, type_hash='RIHS01_x'
        )
        writer.write('/custom', 5, b'\x00\x01\x00\x00' + bytes(8) + b'\x01\x00\x00\x00\x00')
    with open_bag(tmp_path / 'c') as bag:
        info = bag.topics['/custom']
        assert (info.msgtype, info.definition, info.type_hash) == (
            'my_msgs/msg/Thing',
            definition,
            'RIHS01_x',
        )


def test_metadata_yaml_exists_while_recording(tmp_path):
    writer = BagWriter(tmp_path / 'live', options=BagWriterOptions(flush_interval_s=None))
    try:
        writer.add_topic('/a', 'std_msgs/msg/String')
        doc = yaml.safe_load((tmp_path / 'live' / 'metadata.yaml').read_text())
        assert doc['rosbag2_bagfile_information']['relative_file_paths'] == ['live_0.mcap']
    finally:
        writer.close()


def test_topic_data_bulk_path_matches_messages(bag_factory, stream, kit, tmp_path):
    path = bag_factory(stream, BagWriterOptions(chunk_size=2048, max_file_duration_s=0.03))
    lo, hi = kit.T0 + 37 * kit.PERIOD, kit.T0 + 301 * kit.PERIOD
    with open_bag(path) as bag:
        for topic in kit.TYPES:
            times, data = bag.topic_data(topic)
            want = [(m.log_time_ns, m.data) for m in bag.messages(topic)]
            assert list(zip(times, data, strict=True)) == want
            times, data = bag.topic_data(topic, start_ns=lo, end_ns=hi)
            want = [(m.log_time_ns, m.data) for m in bag.messages(topic, start_ns=lo, end_ns=hi)]
            assert list(zip(times, data, strict=True)) == want
        with pytest.raises(BagError, match='not in bag'):
            bag.topic_data('/nope')
    # a file without message indexes (chunk indexes only) is scanned instead
    bare = tmp_path / 'bare.mcap'
    with open(bare, 'wb') as handle:
        writer = McapWriter(handle, chunk_size=1024, index_types=IndexType.CHUNK)
        writer.start(profile='ros2', library='test')
        definition, _ = TYPESTORE.generate_msgdef(kit.TYPES[kit.MEASURED], ros_version=2)
        sid = writer.register_schema(kit.TYPES[kit.MEASURED], 'ros2msg', definition.encode())
        cid = writer.register_channel(kit.MEASURED, 'cdr', sid)
        sent = [s for s in stream if s.topic == kit.MEASURED]
        for s in sent:
            writer.add_message(cid, s.log_time_ns, s.data, s.log_time_ns)
        writer.finish()
    with open_bag(bare) as bag:
        assert bag.topic_data(kit.MEASURED)[1] == [s.data for s in sent]


def test_bag_io_does_not_import_rclpy():
    code = (
        'import sys, fsm_bag, fsm_bag.cli; '
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'geometry_msgs')); "
        'sys.exit(str(bad) if bad else 0)'
    )
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
