"""Chunk compression and file splitting: every file complete, all readers read everything."""

from __future__ import annotations

import pytest
import yaml
from mcap.reader import make_reader

from fsm_bag import BagWriterOptions, open_bag


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_chunk_compression_is_read_by_every_reader(bag_factory, stream, kit, compression):
    path = bag_factory(stream, BagWriterOptions(compression=compression, chunk_size=8 * 1024))
    kit.assert_three_readers(path, stream)
    with open(kit.mcap_files(path)[0], 'rb') as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) > 3
    want = '' if compression == 'none' else compression
    assert {c.compression for c in summary.chunk_indexes} == {want}
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    # storage (chunk) compression is not rosbag2 file/message compression
    assert (info['compression_format'], info['compression_mode']) == ('', '')


def test_zstd_makes_the_file_smaller(bag_factory, stream, kit):
    plain = bag_factory(stream, BagWriterOptions(compression='none'))
    packed = bag_factory(stream, BagWriterOptions(compression='zstd'))
    size = [kit.mcap_files(p)[0].stat().st_size for p in (plain, packed)]
    assert size[1] < size[0] / 2


@pytest.fixture(scope='module')
def long_stream(kit):
    return kit.make_stream(1200)


@pytest.mark.parametrize('compression', ['zstd', 'none'])
def test_split_by_size(bag_factory, long_stream, kit, compression):
    limit = 64 * 1024
    path = bag_factory(
        long_stream,
        BagWriterOptions(compression=compression, chunk_size=4 * 1024, max_file_size=limit),
    )
    files = kit.mcap_files(path)
    assert len(files) >= 3
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    names = [f'{path.name}_{i}.mcap' for i in range(len(files))]
    assert info['relative_file_paths'] == names
    assert [f['path'] for f in info['files']] == names
    total = len(long_stream)
    assert sum(f['message_count'] for f in info['files']) == total == info['message_count']
    for file in files:
        # the limit covers the whole file: data, rosbag2 records, summary and footer
        assert limit / 2 < file.stat().st_size <= limit or file == files[-1], file
    kit.assert_three_readers(path, long_stream)
    with open_bag(path) as bag:
        assert [m.data for m in bag.messages()] == [s.data for s in long_stream]
        assert [f.message_count for f in bag.files] == [f['message_count'] for f in info['files']]


def test_split_by_duration(bag_factory, stream, kit):
    span_s = 0.02  # 100 control samples of 200 us
    path = bag_factory(stream, BagWriterOptions(max_file_duration_s=span_s))
    files = kit.mcap_files(path)
    assert len(files) == 4
    for file in files:
        # each file is a complete, self-contained MCAP (own schemas, channels, summary)
        with open(file, 'rb') as handle:
            reader = make_reader(handle)
            summary = reader.get_summary()
            assert summary is not None
            assert summary.statistics is not None
            stats = summary.statistics
            assert stats.message_end_time - stats.message_start_time < span_s * 1e9
            assert len(summary.schemas) == len(set(kit.TYPES.values()))
            assert len(summary.channels) == len(kit.TYPES)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    starts = [f['starting_time']['nanoseconds_since_epoch'] for f in info['files']]
    assert starts == sorted(starts)
    assert starts[1] - starts[0] == pytest.approx(span_s * 1e9, abs=kit.PERIOD)
    kit.assert_three_readers(path, stream)


def test_split_by_size_and_duration_together(bag_factory, stream, kit):
    path = bag_factory(
        stream,
        BagWriterOptions(max_file_size=200 * 1024, max_file_duration_s=0.03, chunk_size=4096),
    )
    assert len(kit.mcap_files(path)) == 3
    kit.assert_three_readers(path, stream)
