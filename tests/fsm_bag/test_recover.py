"""Recovery of bags whose recorder died: a real SIGKILL, and deterministic truncations."""

from __future__ import annotations

import re
import shutil
import signal
import struct
import sys
import time
from pathlib import Path

import pytest
import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from fsm_bag import BagWriterOptions, open_bag, recover
from fsm_bag.errors import BagError, IncompleteBagError
from fsm_bag.reader import check_file

SCRIPT = Path(__file__).with_name('kill_writer.py')
MARK = re.compile(r'DURABLE (\d+) MEASURED (\d+)')


def _summary_start(file: Path) -> int:
    """Offset where the data section ends (footer's summary_start)."""
    with open(file, 'rb') as handle:
        handle.seek(-37, 2)
        tail = handle.read(37)
    return int(struct.unpack_from('<Q', tail, 9)[0])


def _truncated_copy(src: Path, dst: Path, size: int, *, keep_metadata: bool) -> Path:
    shutil.copytree(src, dst)
    (file,) = dst.glob('*.mcap')
    with open(file, 'r+b') as handle:
        handle.truncate(size)
    if not keep_metadata:
        (dst / 'metadata.yaml').unlink()
    return file


@pytest.mark.parametrize(
    ('compression', 'max_size'), [('zstd', None), ('none', 48 * 1024)], ids=['zstd', 'split']
)
def test_sigkilled_recorder_is_recovered_with_everything_flushed(
    tmp_path, procs, kit, compression, max_size
):
    bag = tmp_path / 'killed'
    argv = [sys.executable, str(SCRIPT), str(bag), '2000', '0.1', compression]
    if max_size:
        argv.append(str(max_size))
    proc = procs.start(argv, name='kill-writer')
    deadline = time.monotonic() + 30
    marks: list[tuple[int, int]] = []
    while time.monotonic() < deadline and len(marks) < 6:
        assert proc.poll() is None, procs.output(proc)
        marks = [(int(a), int(b)) for a, b in MARK.findall(procs.output(proc))]
        time.sleep(0.05)
    assert len(marks) >= 6, procs.output(proc)
    time.sleep(0.13)  # mid-interval: messages in memory, maybe a chunk half written
    procs.stop(proc, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    durable, measured = [(int(a), int(b)) for a, b in MARK.findall(procs.output(proc))][-1]

    files = kit.mcap_files(bag)
    # (a new file gets its header on disk at once; 0 bytes only if killed within microseconds
    # of a split, which recover drops)
    with pytest.raises(IncompleteBagError if files[-1].stat().st_size else BagError):
        check_file(files[-1])
    if max_size:
        assert len(files) >= 2  # earlier files were closed by the split

    report = recover(bag)
    assert report.changed
    assert report.files[-1].status in ('rebuilt', 'dropped')
    assert report.message_count >= durable
    assert all(f.status == 'complete' for f in report.files[:-1] if f.status != 'dropped')
    kept = [f.source.name for f in report.files if f.status != 'dropped']

    # all three independent readers open the recovered bag and agree
    by_rosbags, rosbags_counts = kit.read_rosbags(bag)
    by_mcap, mcap_counts = kit.read_mcap(bag)
    by_rclpy = kit.read_rclpy(bag)
    assert rosbags_counts == mcap_counts
    assert sum(rosbags_counts.values()) == report.message_count
    assert by_rosbags == by_mcap == by_rclpy

    # nothing corrupted: exactly the first n samples, values as written
    samples = by_rclpy[kit.MEASURED]
    assert len(samples) >= measured
    for i, (log, msg) in enumerate(samples):
        stamp = i * round(1e9 / 2000)
        assert log == 10**9 + stamp
        assert msg['vector'] == {'x': float(i), 'y': -float(i), 'z': 0.5}
        assert msg['header']['stamp'] == {'sec': stamp // 10**9, 'nanosec': stamp % 10**9}
        assert msg['header']['frame_id'] == 'fsm_mirror'
    accel = by_rclpy[kit.BASE_ACCEL]
    assert [m['accel']['linear']['x'] for _, m in accel] == [10.0 * k for k in range(len(accel))]
    # accel k follows measured 10k; the kill may fall between the two
    assert (len(samples) + 9) // 10 - 1 <= len(accel) <= (len(samples) + 9) // 10

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == report.message_count
    assert meta['relative_file_paths'] == kept
    assert (bag / f'{files[-1].name}.damaged').is_file()
    # a second run finds nothing to do
    again = recover(bag)
    assert not again.changed


@pytest.fixture
def complete_bag(tmp_path, kit):
    sent = kit.make_stream(300)
    path = tmp_path / 'src'
    options = BagWriterOptions(compression='none', chunk_size=4096, custom_data={'run': '42'})
    kit.write_bag(path, sent, options)
    return path, sent


def test_truncation_anywhere_keeps_a_prefix_of_the_messages(tmp_path, complete_bag, kit):
    src, sent = complete_bag
    (file,) = src.glob('*.mcap')
    data_end = _summary_start(file)
    want = [s.data for s in sent]
    previous = -1
    sizes = [9, 40, *range(600, data_end, max(1, data_end // 23)), data_end - 1, data_end]
    for n, size in enumerate(sizes):
        dst = tmp_path / f'cut{n}'
        _truncated_copy(src, dst, size, keep_metadata=n % 2 == 0)
        report = recover(dst)
        with open_bag(dst) as bag:
            got = [m.data for m in bag.messages()]
        assert got == want[: len(got)], size  # a prefix, bit-exact
        assert len(got) == report.message_count
        assert len(got) >= previous, size  # more bytes never lose messages
        previous = len(got)
        meta = yaml.safe_load((dst / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        if n % 2 == 0 or got:  # from the old metadata.yaml, or the mcap record before the data
            assert meta['custom_data']['run'] == '42'
        if report.files[0].status != 'complete':  # and it says the bag was rebuilt
            assert 'rebuilt by fsm-bag recover' in meta['custom_data']['recovered']
        assert meta['message_count'] == len(got)
    assert previous == len(sent)


def test_cut_off_chunk_gives_up_its_complete_records(tmp_path, complete_bag):
    src, sent = complete_bag
    (file,) = src.glob('*.mcap')
    size = _summary_start(file) - 1500  # inside the last chunks
    dst = tmp_path / 'cut'
    _truncated_copy(src, dst, size, keep_metadata=False)
    salvaged = recover(dst, tmp_path / 'out-salvage').files[0]
    strict = recover(dst, tmp_path / 'out-strict', salvage_partial=False).files[0]
    assert salvaged.partial_chunk_messages > 0
    assert salvaged.message_count == strict.message_count + salvaged.partial_chunk_messages
    with open_bag(tmp_path / 'out-salvage') as bag:
        got = [m.data for m in bag.messages()]
    assert got == [s.data for s in sent][: len(got)]


def _chunks(file: Path) -> list[tuple[int, int, list[bytes]]]:
    """(offset, length, message payloads) of every chunk, read with the mcap library."""
    out = []
    with open(file, 'rb') as handle:
        summary = make_reader(handle).get_summary()
        assert summary is not None
        for index in summary.chunk_indexes:
            handle.seek(index.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(handle))
            payloads = [r.data for r in breakup_chunk(chunk) if isinstance(r, Message)]
            out.append((index.chunk_start_offset, index.chunk_length, payloads))
    return out


def test_corrupt_chunks_are_dropped_and_the_rest_kept(tmp_path, complete_bag):
    src, _ = complete_bag
    (file,) = src.glob('*.mcap')
    chunks = _chunks(file)
    assert len(chunks) > 6
    dst = tmp_path / 'bad'
    damaged = _truncated_copy(src, dst, _summary_start(file), keep_metadata=True)
    raw = bytearray(damaged.read_bytes())
    bad = (0, 4)  # the first chunk also holds every schema and channel
    for k in bad:
        offset, length, _ = chunks[k]
        raw[offset + length - 20] ^= 0xFF  # inside its last message
    damaged.write_bytes(bytes(raw))
    report = recover(dst)
    assert report.files[0].dropped_chunks == len(bad)
    with open_bag(dst) as bag:
        got = [m.data for m in bag.messages()]
    survivors = [d for k, (_, _, payloads) in enumerate(chunks) if k not in bad for d in payloads]
    assert got == survivors  # exactly the intact chunks, bit-exact, in order


def test_recover_to_out_leaves_the_source_untouched(tmp_path, complete_bag, kit):
    src, _sent = complete_bag
    (file,) = src.glob('*.mcap')
    dst = tmp_path / 'cut'
    cut = _truncated_copy(src, dst, _summary_start(file) - 10, keep_metadata=False)
    before = cut.read_bytes()
    report = recover(dst, tmp_path / 'fixed')
    assert cut.read_bytes() == before
    assert not (dst / 'metadata.yaml').exists()
    assert report.output == tmp_path / 'fixed'
    with open_bag(tmp_path / 'fixed') as bag:
        assert bag.message_count == report.message_count > 0
    with pytest.raises(BagError, match='already exists'):
        recover(dst, tmp_path / 'fixed')


def test_complete_bag_is_left_alone_and_missing_metadata_regenerated(tmp_path, complete_bag):
    src, sent = complete_bag
    (file,) = src.glob('*.mcap')
    before = file.read_bytes()
    report = recover(src)
    assert not report.changed
    assert file.read_bytes() == before
    (src / 'metadata.yaml').unlink()
    report = recover(src)
    assert report.metadata_rewritten
    assert report.files[0].status == 'complete'
    assert file.read_bytes() == before
    meta = yaml.safe_load((src / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(sent)
    assert meta['ros_distro'] == 'jazzy'
    assert meta['custom_data'] == {'run': '42'}


def test_discard_damaged_and_empty_files(tmp_path, kit):
    sent = kit.make_stream(200)
    path = tmp_path / 'split'
    kit.write_bag(path, sent, BagWriterOptions(max_file_duration_s=0.02, compression='none'))
    files = kit.mcap_files(path)
    assert len(files) == 2
    with open(files[-1], 'r+b') as handle:
        handle.truncate(_summary_start(files[-1]) - 100)
    empty = path / f'{path.name}_2.mcap'  # killed right after opening the next file
    empty.write_bytes(b'')
    report = recover(path, keep_damaged=False)
    assert [f.status for f in report.files] == ['complete', 'rebuilt', 'dropped']
    assert not list(path.glob('*.damaged'))
    assert not empty.exists()
    with open_bag(path) as bag:
        got = [m.data for m in bag.messages()]
    assert got == [s.data for s in sent][: len(got)]
    assert len(got) > len(sent) // 2


def test_nothing_to_recover(tmp_path):
    with pytest.raises(BagError, match='no such file'):
        recover(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match=r'no \.mcap files'):
        recover(tmp_path / 'empty')
    zero = tmp_path / 'zero'
    zero.mkdir()
    (zero / 'zero_0.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='nothing to recover'):
        recover(zero)
    text = tmp_path / 'text'
    text.mkdir()
    (text / 'notes.mcap').write_text('not a bag\n')
    with pytest.raises(BagError, match='not an MCAP file'):
        recover(text)
    ros1 = tmp_path / 'ros1'
    ros1.mkdir()
    (ros1 / 'old.mcap').write_bytes(b'#ROSBAG V2.0\n' + bytes(64))
    with pytest.raises(BagError, match='ROS 1 bag'):
        recover(ros1)


@pytest.mark.parametrize('thread', [True, False], ids=['flush-thread', 'flush-on-write'])
def test_periodic_flush_puts_old_messages_on_disk(tmp_path, kit, thread):
    """While the writer is still open, everything older than the interval is in the file."""
    sent = kit.make_stream(20)
    options = BagWriterOptions(flush_interval_s=0.05, flush_thread=thread, compression='zstd')
    writer = kit.BagWriter(tmp_path / 'live', options=options)
    try:
        for topic, msgtype in kit.TYPES.items():
            writer.add_topic(topic, msgtype)
        for s in sent:
            writer.write(s.topic, s.log_time_ns, s.data)
        time.sleep(0.2)
        if not thread:  # without the thread, the next write() flushes what is due
            writer.write(sent[0].topic, sent[-1].log_time_ns + 1, sent[0].data)
        assert writer.durable_message_count >= len(sent)
        # a copy of the open bag, as a SIGKILL would leave it, recovers completely
        shutil.copytree(tmp_path / 'live', tmp_path / 'snapshot')
        report = recover(tmp_path / 'snapshot')
        assert report.message_count >= len(sent)
        with open_bag(tmp_path / 'snapshot') as bag:
            got = [m.data for m in bag.messages()][: len(sent)]
        assert got == [s.data for s in sent]
    finally:
        writer.close()
