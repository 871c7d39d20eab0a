"""Writes rosbag2 bags (MCAP storage, metadata version 9) from already-serialized CDR messages.

No rclpy here: a raw rclpy subscription (`raw=True`) delivers exactly the CDR bytes `write()`
takes, and an offline producer serializes with rosbags or rclpy.

What a bag directory `<dir>/` holds (see docs/bags.md):

- `<dir>_0.mcap`, `<dir>_1.mcap`, ... (one file unless splitting), each a complete MCAP file
  with profile `ros2`: one Schema per message type (encoding `ros2msg`, the full definition
  with dependencies), one Channel per topic (message encoding `cdr`, metadata
  `offered_qos_profiles` and `topic_type_hash`), the messages in (optionally zstd/lz4
  compressed) chunks with message indexes, a `rosbag2` Metadata record with the serialized
  bag metadata (written at open and again at close), and the summary section (schemas,
  channels, statistics, chunk and metadata indexes) and footer.
- `metadata.yaml`, version 9, written when the bag opens, at every split and at close.

Durability: with `flush_interval_s` set, the chunk in progress is finished and written (and
fsync'ed with `fsync=True`) at least once per interval, by a background thread unless
`flush_thread=False` (then on the next `write()`). After a SIGKILL, at most the messages of
the last interval are lost; `fsm_bag.recover` rebuilds the summary, footer and
metadata.yaml from what reached the disk.
"""

from __future__ import annotations

import contextlib
import math
import operator
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Final, Literal, Self

from mcap.writer import CompressionType
from mcap.writer import Writer as _McapWriter

from fsm_bag.definitions import lookup_type, normalize_type_name, schema_encoding
from fsm_bag.errors import BagError
from fsm_bag.metadata import (
    MCAP_METADATA_KEY,
    MCAP_METADATA_NAME,
    ROS_DISTRO,
    BagMetadata,
    FileRecord,
    TopicRecord,
    write_metadata,
)
from fsm_bag.stored_qos import QosProfile, dump_qos_profiles, qos_list

Compression = Literal['none', 'zstd', 'lz4']

PROFILE: Final = 'ros2'
MESSAGE_ENCODING: Final = 'cdr'
#: Minimum split size rosbag2's mcap plugin accepts (`get_minimum_split_file_size`).
MIN_SPLIT_SIZE: Final = 1024
_MSG_OVERHEAD: Final = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, 2 times
_UINT64_MAX: Final = 2**64 - 1
_COMPRESSION: Final = {
    'none': CompressionType.NONE,
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
}


def _library() -> str:
    try:
        mcap_version = version('mcap')
    except PackageNotFoundError:  # pragma: no cover - mcap is a dependency
        mcap_version = '?'
    return f'fsm_bag (mcap-python {mcap_version})'


@dataclass(frozen=True, kw_only=True)
class BagWriterOptions:
    """How a bag is written.

    compression: MCAP chunk compression ('zstd' default, 'lz4', 'none'). This is storage
        compression, as rosbag2's mcap plugin does with `compression: Zstd` in its storage
        config: files stay indexed and seekable, and metadata.yaml keeps
        compression_format/compression_mode empty (those name rosbag2's file/message
        compression, which the mcap plugin does not use).
    chunk_size: uncompressed bytes after which a chunk is finished (1 MiB).
    max_file_size: start a new file when this file would grow past it (bytes, >= 1024).
    max_file_duration_s: start a new file when a message is this much later than the file's
        first message (log time).
    flush_interval_s: finish and write the chunk in progress at least this often (None:
        only when full, at a split and at close).
    fsync: fsync the file after each periodic flush and at close (survives power loss, not
        only a killed process).
    flush_thread: flush from a background thread, so the interval also holds while no
        messages arrive; False flushes from `write()` only.
    custom_data: the str -> str map stored as metadata.yaml `custom_data`.
    ros_distro: stored as `ros_distro`.
    """

    compression: Compression = 'zstd'
    chunk_size: int = 1 << 20
    max_file_size: int | None = None
    max_file_duration_s: float | None = None
    flush_interval_s: float | None = 1.0
    fsync: bool = True
    flush_thread: bool = True
    custom_data: Mapping[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSION:
            msg = f'compression must be one of {", ".join(_COMPRESSION)}, got {self.compression!r}'
            raise BagError(msg)
        if self.chunk_size < 1:
            msg = f'chunk_size must be >= 1 byte, got {self.chunk_size}'
            raise BagError(msg)
        if self.max_file_size is not None and self.max_file_size < MIN_SPLIT_SIZE:
            msg = f'max_file_size must be >= {MIN_SPLIT_SIZE} bytes, got {self.max_file_size}'
            raise BagError(msg)
        if self.max_file_duration_s is not None and not (
            math.isfinite(self.max_file_duration_s) and self.max_file_duration_s > 0
        ):
            msg = f'max_file_duration_s must be > 0, got {self.max_file_duration_s}'
            raise BagError(msg)
        if self.flush_interval_s is not None and not (
            math.isfinite(self.flush_interval_s) and self.flush_interval_s > 0
        ):
            msg = f'flush_interval_s must be > 0 or None, got {self.flush_interval_s}'
            raise BagError(msg)
        for key, value in self.custom_data.items():
            if not isinstance(key, str) or not isinstance(value, str):
                msg = f'custom_data must map str to str, got {key!r}: {value!r}'
                raise BagError(msg)


class McapFile:
    """One MCAP file of a bag: schemas and channels by name, message bookkeeping."""

    def __init__(self, path: Path, *, compression: Compression, chunk_size: int) -> None:
        self.path = path
        try:
            self._handle: BinaryIO = open(path, 'xb')  # noqa: SIM115 - closed in finish()
        except OSError as exc:
            msg = f'cannot create {path}: {exc.strerror or exc}'
            raise BagError(msg) from exc
        self._writer = _McapWriter(
            self._handle,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
            enable_crcs=True,
        )
        self._writer.start(profile=PROFILE, library=_library())
        self.schema_ids: dict[str, int] = {}
        self.channel_ids: dict[str, int] = {}
        self.message_count = 0
        self.start_ns = 0
        self.end_ns = 0
        self.pending_bytes = 0
        #: Bytes on disk per uncompressed byte, learnt from finished chunks (for splitting).
        self.ratio = 1.0
        self.chunks = 0
        self._summary_bytes = 0  # schema and channel records, repeated in the summary
        self._written_at_chunk = self._handle.tell()
        #: Where message data starts (after the header and the first rosbag2 record).
        self.data_start = self._written_at_chunk
        self.finished = False

    @property
    def bytes_written(self) -> int:
        return self._handle.tell()

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = self.schema_ids.get(name)
        if sid is None:
            sid = int(self._writer.register_schema(name=name, encoding=encoding, data=data))
            self.schema_ids[name] = sid
            self._summary_bytes += 23 + len(name) + len(encoding) + len(data)
        return sid

    def add_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]
    ) -> int:
        cid = int(
            self._writer.register_channel(
                topic=topic,
                message_encoding=message_encoding,
                schema_id=schema_id,
                metadata=dict(metadata),
            )
        )
        self.channel_ids[topic] = cid
        self._summary_bytes += (
            25
            + len(topic)
            + len(message_encoding)
            + sum(8 + len(k) + len(v) for k, v in metadata.items())
        )
        return cid

    def add_message(
        self, channel_id: int, log_time: int, publish_time: int, data: bytes, sequence: int
    ) -> bool:
        """Add a message; True if a full chunk went to the file meanwhile."""
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time,
            data=data,
            publish_time=publish_time,
            sequence=sequence,
        )
        if self.message_count == 0:
            self.start_ns = self.end_ns = log_time
        elif log_time < self.start_ns:
            self.start_ns = log_time
        elif log_time > self.end_ns:
            self.end_ns = log_time
        self.message_count += 1
        self.pending_bytes += len(data) + _MSG_OVERHEAD
        written = self._handle.tell()
        if written != self._written_at_chunk:
            self._learn_ratio(written)
            return True
        return False

    def _learn_ratio(self, written: int) -> None:
        if written != self._written_at_chunk:
            self.chunks += 1
        if self.pending_bytes > 0:
            measured = (written - self._written_at_chunk) / self.pending_bytes
            self.ratio = min(1.5, max(0.01, measured))
        self._written_at_chunk = written
        self.pending_bytes = 0

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._writer.add_metadata(name=name, data=dict(data))
        self._written_at_chunk = self._handle.tell()

    def closing_bytes(self, metadata_bytes: int) -> int:
        """Estimate of what closing adds: a `metadata_bytes` record, summary, footer."""
        n = len(self.channel_ids)
        chunk_index = 80 + 10 * n
        return metadata_bytes + self._summary_bytes + (self.chunks + 1) * chunk_index + 12 * n + 600

    def add_attachment(
        self, *, log_time: int, create_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        self._writer.add_attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
        )
        self._written_at_chunk = self._handle.tell()

    def flush_stream(self) -> None:
        """Hand what is buffered (not the chunk in progress) to the OS."""
        self._handle.flush()

    def flush(self, *, fsync: bool) -> None:
        self._writer.flush()  # type: ignore[no-untyped-call]
        self._learn_ratio(self._handle.tell())
        if fsync:
            os.fsync(self._handle.fileno())

    def finish(self, *, fsync: bool) -> int:
        """Write the summary and footer and close; returns the file size."""
        if self.finished:
            return self.path.stat().st_size
        self.finished = True
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._handle.flush()
            if fsync:
                os.fsync(self._handle.fileno())
            return self._handle.tell()
        finally:
            self._handle.close()

    def abandon(self) -> None:
        """Close the handle without a summary (after a failure)."""
        self.finished = True
        with contextlib.suppress(OSError):
            self._handle.close()


@dataclass
class _Topic:
    name: str
    msgtype: str
    definition: str
    encoding: str
    type_hash: str
    qos: tuple[QosProfile, ...]
    serialization_format: str
    count: int = 0
    channel_id: int = 0

    def record(self) -> TopicRecord:
        return TopicRecord(
            name=self.name,
            msgtype=self.msgtype,
            serialization_format=self.serialization_format,
            qos=self.qos,
            type_hash=self.type_hash,
            message_count=self.count,
        )


class BagWriter:
    """Writes one rosbag2 bag directory (MCAP storage, metadata version 9).

    Thread-safe: `write()` may be called from any thread (the periodic flush runs on its own).
    Use as a context manager or call `close()`: only a closed file has its summary and footer
    (a killed one needs `recover()`).

        with BagWriter('run42', options=BagWriterOptions(max_file_duration_s=60)) as bag:
            bag.add_topic('/fsm/measured', 'geometry_msgs/msg/Vector3Stamped', qos=profile)
            bag.write('/fsm/measured', receive_ns, cdr_bytes)
    """

    def __init__(
        self, path: str | os.PathLike[str], *, options: BagWriterOptions | None = None
    ) -> None:
        self._options = options or BagWriterOptions()
        self._custom: dict[str, str] = dict(self._options.custom_data)
        self._dir = Path(path)
        if self._dir.exists() and (not self._dir.is_dir() or any(self._dir.iterdir())):
            msg = f'bag output {self._dir} already exists (choose a new directory)'
            raise BagError(msg)
        try:
            self._dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            msg = f'cannot create bag directory {self._dir}: {exc.strerror or exc}'
            raise BagError(msg) from exc
        self._lock = threading.RLock()
        self._topics: dict[str, _Topic] = {}
        self._files: list[FileRecord] = []
        self._file_index = 0
        self._count = 0
        self._durable = 0
        self._start_ns = 0
        self._end_ns = 0
        self._closed = False
        self._failure: BaseException | None = None
        opts = self._options
        self._max_dur_ns = (
            None if opts.max_file_duration_s is None else round(opts.max_file_duration_s * 1e9)
        )
        self._interval = opts.flush_interval_s
        self._next_flush = time.monotonic() + (self._interval or 0.0)
        self._record_estimate = 0
        self._file = self._open_file()
        self._write_metadata()
        self._estimate_record()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self._interval is not None and opts.flush_thread:
            self._thread = threading.Thread(
                target=self._flush_loop, name=f'bag-flush:{self._dir.name}', daemon=True
            )
            self._thread.start()

    # -- public API ---------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._dir

    @property
    def options(self) -> BagWriterOptions:
        return self._options

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far (all topics)."""
        return self._count

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        with self._lock:
            return {name: t.count for name, t in self._topics.items()}

    @property
    def durable_message_count(self) -> int:
        """How many of the messages written so far are known to be in the file on disk.

        Updated by every flush (fsync'ed when `fsync=True`): a killed process keeps at least
        these after `recover()`.
        """
        return self._durable

    @property
    def files(self) -> tuple[Path, ...]:
        """The bag's MCAP files so far (the last one is being written until close)."""
        with self._lock:
            done = [self._dir / f.path for f in self._files]
            if not self._closed:
                done.append(self._file.path)
            return tuple(done)

    @property
    def topics(self) -> tuple[TopicRecord, ...]:
        with self._lock:
            return tuple(t.record() for t in self._topics.values())

    def add_topic(
        self,
        name: str,
        msgtype: str,
        *,
        qos: QosProfile | Sequence[QosProfile] | None = None,
        serialization_format: str = MESSAGE_ENCODING,
        definition: str | None = None,
        type_hash: str | None = None,
    ) -> TopicRecord:
        """Register a topic (fully qualified name) before writing to it.

        `qos` is what the topic's publishers offered (`qos_from_rclpy` converts rclpy
        profiles). The definition and RIHS01 hash come from the Jazzy typestore unless given.
        """
        if not name.startswith('/') or len(name) < 2:
            msg = f'topic name must be fully qualified (start with "/"), got {name!r}'
            raise BagError(msg)
        full_type = normalize_type_name(msgtype)
        if definition is None or type_hash is None:
            known = lookup_type(full_type)
            definition = known.definition if definition is None else definition
            type_hash = known.type_hash if type_hash is None else type_hash
        topic = _Topic(
            name=name,
            msgtype=full_type,
            definition=definition,
            encoding=schema_encoding(definition),
            type_hash=type_hash,
            qos=qos_list(qos),
            serialization_format=serialization_format,
        )
        with self._lock:
            self._check_open()
            if name in self._topics:
                msg = f'topic {name} was already added (as {self._topics[name].msgtype})'
                raise BagError(msg)
            for other in self._topics.values():
                if other.msgtype == full_type and other.definition != definition:
                    msg = f'type {full_type} was already added with another definition'
                    raise BagError(msg)
            self._register(self._file, topic)
            self._topics[name] = topic
            self._estimate_record()
            return topic.record()

    def write(
        self,
        topic: str,
        log_time_ns: int,
        data: bytes | bytearray | memoryview,
        publish_time_ns: int | None = None,
        *,
        sequence: int = 0,
    ) -> None:
        """Append one serialized (CDR) message.

        `log_time_ns` is the receive time (rosbag2's recv_timestamp, the MCAP log time);
        `publish_time_ns` the send time, default the log time.
        """
        log = operator.index(log_time_ns)
        pub = log if publish_time_ns is None else operator.index(publish_time_ns)
        if not (0 <= log <= _UINT64_MAX and 0 <= pub <= _UINT64_MAX):
            msg = f'timestamps must be in [0, 2^64) ns, got log={log} publish={pub}'
            raise BagError(msg)
        payload = data if isinstance(data, bytes) else bytes(data)
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                msg = f'topic {topic!r} was not added (call add_topic first)'
                raise BagError(msg)
            try:
                if self._should_split(log, len(payload)):
                    self._split()
                    entry = self._topics[topic]
                self._file.add_message(entry.channel_id, log, pub, payload, sequence)
                entry.count += 1
                if self._count == 0:
                    self._start_ns = self._end_ns = log
                elif log < self._start_ns:
                    self._start_ns = log
                elif log > self._end_ns:
                    self._end_ns = log
                self._count += 1
                if self._thread is None and self._interval is not None:
                    now = time.monotonic()
                    if now >= self._next_flush:
                        self._flush_locked()
                        self._next_flush = now + self._interval
            except OSError as exc:
                self._fail(exc)
                raise self._failure_error() from exc

    def flush(self) -> None:
        """Finish the chunk in progress and write it (fsync'ed if `fsync=True`)."""
        with self._lock:
            self._check_open()
            try:
                self._flush_locked()
            except OSError as exc:
                self._fail(exc)
                raise self._failure_error() from exc

    def close(self) -> None:
        """Finish the last file (summary, footer) and write metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._close_file()
                self._write_metadata(fsync=self._options.fsync)
                self._durable = self._count
            except OSError as exc:
                self._file.abandon()
                msg = f'cannot finish bag {self._dir}: {exc.strerror or exc}'
                raise BagError(msg) from exc
        if self._failure is not None:
            raise self._failure_error()

    def update_custom_data(self, items: Mapping[str, str]) -> None:
        """Add to (or replace in) metadata.yaml's `custom_data`, written at the next flush."""
        with self._lock:
            self._check_open()
            self._custom.update({str(k): str(v) for k, v in items.items()})

    def metadata(self) -> BagMetadata:
        """The bag's metadata as of now (what metadata.yaml will say)."""
        with self._lock:
            return self._metadata()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            msg = f'bag {self._dir} is closed'
            raise BagError(msg)
        if self._failure is not None:
            raise self._failure_error()

    def _fail(self, exc: BaseException) -> None:
        if self._failure is None:
            self._failure = exc

    def _failure_error(self) -> BagError:
        exc = self._failure
        detail = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        msg = f'writing bag {self._dir} failed: {detail}'
        return BagError(msg)

    def _file_name(self, index: int) -> str:
        return f'{self._dir.name}_{index}.mcap'

    def _open_file(self, *, ratio: float = 1.0) -> McapFile:
        opts = self._options
        mfile = McapFile(
            self._dir / self._file_name(self._file_index),
            compression=opts.compression,
            chunk_size=opts.chunk_size,
        )
        mfile.ratio = ratio  # the compression ratio learnt so far carries over
        self._file = mfile
        for topic in self._topics.values():
            self._register(mfile, topic)
        mfile.add_metadata(
            MCAP_METADATA_NAME, {MCAP_METADATA_KEY: self._metadata().to_yaml(root=False)}
        )
        mfile.data_start = mfile.bytes_written
        mfile.flush_stream()  # a new file is never empty on disk, even if killed right away
        return mfile

    def _register(self, mfile: McapFile, topic: _Topic) -> None:
        sid = mfile.add_schema(topic.msgtype, topic.encoding, topic.definition.encode())
        topic.channel_id = mfile.add_channel(
            topic.name,
            topic.serialization_format,
            sid,
            {
                'offered_qos_profiles': dump_qos_profiles(topic.qos),
                'topic_type_hash': topic.type_hash,
            },
        )

    def _should_split(self, log: int, size: int) -> bool:
        mfile = self._file
        if mfile.message_count == 0:
            return False
        if self._max_dur_ns is not None and log - mfile.start_ns >= self._max_dur_ns:
            return True
        limit = self._options.max_file_size
        if limit is None:
            return False
        # Budget for message data: the limit less the file's fixed overhead (header, rosbag2
        # records, summary), but never under half the limit, so a large overhead cannot make
        # every message start a new file.
        overhead = mfile.data_start + mfile.closing_bytes(self._record_estimate)
        budget = max(limit - overhead, limit // 2)
        pending = (mfile.pending_bytes + size + _MSG_OVERHEAD) * mfile.ratio
        return mfile.bytes_written - mfile.data_start + pending > budget

    def _split(self) -> None:
        ratio = self._file.ratio
        self._close_file()
        self._file_index += 1
        self._open_file(ratio=ratio)
        self._write_metadata()
        self._estimate_record()

    def _estimate_record(self) -> None:
        """Size of the rosbag2 record a file gets at close (grows with topics and files)."""
        text = self._metadata().to_yaml(root=False)
        self._record_estimate = len(text.encode()) + 128 + 40 * len(self._topics)

    def _close_file(self) -> None:
        mfile = self._file
        record = FileRecord(
            path=mfile.path.name,
            start_ns=mfile.start_ns,
            duration_ns=mfile.end_ns - mfile.start_ns,
            message_count=mfile.message_count,
        )
        self._files.append(record)
        # rosbag2 writes the bag metadata again right before closing each file.
        mfile.add_metadata(
            MCAP_METADATA_NAME,
            {MCAP_METADATA_KEY: self._metadata(current=False).to_yaml(root=False)},
        )
        mfile.finish(fsync=self._options.fsync)
        self._durable = self._count

    def _flush_locked(self) -> None:
        if self._closed or self._count == self._durable:
            return
        self._file.flush(fsync=self._options.fsync)
        self._durable = self._count

    def _flush_loop(self) -> None:
        interval = self._interval
        assert interval is not None
        deadline = time.monotonic() + interval
        while not self._stop.wait(max(0.0, deadline - time.monotonic())):
            deadline += interval
            now = time.monotonic()
            if deadline < now:
                deadline = now + interval
            with self._lock:
                if self._closed or self._failure is not None:
                    return
                try:
                    self._flush_locked()
                except OSError as exc:
                    self._fail(exc)
                    return

    def _metadata(self, *, current: bool = True) -> BagMetadata:
        files = list(self._files)
        if current and not self._closed and not self._file.finished:
            mfile = self._file
            files.append(
                FileRecord(
                    path=mfile.path.name,
                    start_ns=mfile.start_ns,
                    duration_ns=mfile.end_ns - mfile.start_ns,
                    message_count=mfile.message_count,
                )
            )
        return BagMetadata(
            start_ns=self._start_ns,
            duration_ns=self._end_ns - self._start_ns,
            message_count=self._count,
            topics=tuple(t.record() for t in self._topics.values()),
            files=tuple(files),
            custom_data=dict(self._custom),
            ros_distro=self._options.ros_distro,
        )

    def _write_metadata(self, *, fsync: bool = False) -> None:
        try:
            write_metadata(self._dir, self._metadata(), fsync=fsync)
        except OSError as exc:
            msg = f'cannot write {self._dir}/metadata.yaml: {exc.strerror or exc}'
            raise BagError(msg) from exc
