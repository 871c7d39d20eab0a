"""Reads rosbag2 MCAP bags: this package's, `ros2 bag record`'s and rosbags' alike.

A bag is a directory (with metadata.yaml, or just `.mcap` files) or a single `.mcap` file.
Topics, counts and the time range come from the MCAP summaries; messages are returned as raw
CDR bytes in log-time order across all files (see `fsm_bag.series` for fast numpy
decoding of the suite's high-rate types).
"""

from __future__ import annotations

import heapq
import operator
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Final, NamedTuple, Self

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.summary import Summary

from fsm_bag import bulk, scanner
from fsm_bag.errors import BagError, IncompleteBagError
from fsm_bag.metadata import METADATA_FILE, STORAGE_ID, BagMetadata, read_metadata
from fsm_bag.stored_qos import QosProfile, parse_qos_profiles

_INDEX: Final = re.compile(r'_(\d+)\.mcap$')


class BagMessage(NamedTuple):
    """One message: topic, type, log (receive) time and the raw CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


@dataclass(frozen=True, kw_only=True)
class TopicInfo:
    """A topic of a bag, merged over its files."""

    name: str
    msgtype: str
    count: int
    serialization_format: str
    qos: tuple[QosProfile, ...]
    type_hash: str
    definition: str
    definition_encoding: str


@dataclass(frozen=True, kw_only=True)
class FileInfo:
    """One storage file of a bag."""

    path: Path
    size: int
    message_count: int
    start_ns: int
    end_ns: int
    chunk_count: int
    compression: tuple[str, ...]
    profile: str
    library: str


def bag_files(path: Path) -> tuple[Path, tuple[Path, ...], BagMetadata | None]:
    """Directory, storage files (in order) and metadata.yaml contents of the bag at `path`."""
    if not path.exists():
        msg = f'no such file or directory: {path}'
        raise BagError(msg)
    if path.is_file():
        reason = scanner.sniff(path)
        if reason:
            msg = f'{path} {reason}'
            raise BagError(msg)
        return path.parent, (path,), None
    if not path.is_dir():
        msg = f'{path} is neither a bag directory nor an .mcap file'
        raise BagError(msg)
    meta: BagMetadata | None = None
    if (path / METADATA_FILE).is_file():
        meta = read_metadata(path)
        if meta.storage_identifier != STORAGE_ID:
            msg = (
                f'{path}: storage {meta.storage_identifier!r} is not supported '
                f'(only {STORAGE_ID!r} bags)'
            )
            raise BagError(msg)
        if meta.compression_mode and meta.compression_mode.upper() != 'NONE':
            msg = (
                f'{path}: rosbag2 {meta.compression_mode} compression '
                f'({meta.compression_format}) is not supported; decompress the files first'
            )
            raise BagError(msg)
    found = sorted(path.glob('*.mcap'), key=_file_order)
    if meta is not None and meta.relative_file_paths:
        files = tuple(path / Path(p).name for p in meta.relative_file_paths)
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            msg = f'{path}: files listed in metadata.yaml are missing: {", ".join(missing)}'
            raise BagError(msg)
        extra = [f for f in found if f not in files]
        files = files + tuple(extra)
    else:
        files = tuple(found)
    if not files:
        what = 'metadata.yaml lists no files and' if meta is not None else 'no metadata.yaml and'
        msg = f'{path}: {what} no .mcap files: not a rosbag2 MCAP bag'
        raise BagError(msg)
    return path, files, meta


def _file_order(path: Path) -> tuple[int, str]:
    match = _INDEX.search(path.name)
    return (int(match.group(1)) if match else -1, path.name)


def check_file(path: Path) -> None:
    """Raise a clear BagError unless `path` is a complete (closed) MCAP file."""
    reason = scanner.sniff(path)
    if reason:
        msg = f'{path} {reason}'
        raise BagError(msg)
    if not scanner.footer_ok(path):
        msg = (
            f'{path} is truncated: no MCAP footer/summary (the recorder was killed, or is '
            "still writing); 'fsm-bag recover' rebuilds the bag"
        )
        raise IncompleteBagError(msg)


class BagReader:
    """Read access to one bag. Use as a context manager or call `close()`."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._path = Path(path)
        self._dir, self._files, self._meta = bag_files(self._path)
        self._summaries: list[Summary] = []
        self._file_infos: list[FileInfo] = []
        for file in self._files:
            check_file(file)
            summary, header = read_summary(file)
            self._summaries.append(summary)
            self._file_infos.append(_file_info(file, summary, header))
        self._topics = self._merge_topics()

    # -- description --------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        return self._path

    @property
    def directory(self) -> Path:
        return self._dir

    @property
    def metadata(self) -> BagMetadata | None:
        """metadata.yaml, if the bag has one."""
        return self._meta

    @property
    def files(self) -> tuple[FileInfo, ...]:
        return tuple(self._file_infos)

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics by name, in the order of the first file's channels."""
        return dict(self._topics)

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self._file_infos)

    @property
    def start_ns(self) -> int:
        """Log time of the first message (0 for an empty bag)."""
        times = [f.start_ns for f in self._file_infos if f.message_count]
        return min(times) if times else 0

    @property
    def end_ns(self) -> int:
        """Log time of the last message (0 for an empty bag)."""
        times = [f.end_ns for f in self._file_infos if f.message_count]
        return max(times) if times else 0

    @property
    def duration_ns(self) -> int:
        """end - start, as rosbag2 reports it."""
        return self.end_ns - self.start_ns

    @property
    def size(self) -> int:
        """Bytes of all storage files."""
        return sum(f.size for f in self._file_infos)

    # -- messages -----------------------------------------------------------------------------

    def messages(
        self,
        topics: str | Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (ties: file order), optionally filtered.

        `topics` names the topics to return (unknown names are an error); the time window is
        half-open, [start_ns, end_ns).
        """
        wanted: list[str] | None
        if topics is None:
            wanted = None
        else:
            wanted = [topics] if isinstance(topics, str) else list(topics)
            unknown = sorted(set(wanted) - set(self._topics))
            if unknown:
                msg = f'topics not in bag {self._path}: {", ".join(unknown)}'
                raise BagError(msg)
        streams = [
            self._file_messages(i, wanted, start_ns, end_ns) for i in range(len(self._files))
        ]
        if len(streams) == 1:
            return streams[0]
        return heapq.merge(*streams, key=lambda m: m.log_time_ns)

    def _file_messages(
        self, index: int, topics: list[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[BagMessage]:
        path = self._files[index]
        summary = self._summaries[index]
        if topics is not None and not any(c.topic in topics for c in summary.channels.values()):
            return
        types = {
            cid: summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else ''
            for cid, c in summary.channels.items()
        }
        try:
            with open(path, 'rb') as handle:
                reader = SeekingReader(handle, validate_crcs=True)
                for _, channel, message in reader.iter_messages(
                    topics=topics,
                    log_time_order=True,
                    starting_at=start_ns,
                    ending_before=end_ns,
                ):
                    yield BagMessage(
                        channel.topic, types[channel.id], message.log_time, message.data
                    )
        except (McapError, ValueError, KeyError, EOFError) as exc:
            msg = f'{path} is corrupt: {type(exc).__name__}: {exc}'
            raise BagError(msg) from exc
        except OSError as exc:
            msg = f'cannot read {path}: {exc.strerror or exc}'
            raise BagError(msg) from exc

    def topic_data(
        self, topic: str, *, start_ns: int | None = None, end_ns: int | None = None
    ) -> tuple[list[int], list[bytes]]:
        """Log times and payloads of one topic, in log-time order (ties: file order).

        Reads only the chunks that hold the topic, through the MCAP message indexes: the bulk
        path for analysis, several times faster than filtering `messages()`.
        """
        if topic not in self._topics:
            msg = f'topic {topic} is not in bag {self._path}'
            raise BagError(msg)
        found: list[tuple[int, bytes]] = []
        for path, summary in zip(self._files, self._summaries, strict=True):
            cids = [cid for cid, ch in summary.channels.items() if ch.topic == topic]
            if not cids:
                continue
            try:
                with open(path, 'rb') as handle:
                    for chunk in summary.chunk_indexes:
                        if end_ns is not None and chunk.message_start_time >= end_ns:
                            continue
                        if start_ns is not None and chunk.message_end_time < start_ns:
                            continue
                        indexed = chunk.message_index_length > 0
                        wanted = [c for c in cids if c in chunk.message_index_offsets]
                        if indexed and not wanted:
                            continue
                        raw = bulk.chunk_data(handle, chunk.chunk_start_offset, chunk.chunk_length)
                        for cid in wanted if indexed else cids:
                            if indexed:
                                entries = bulk.message_index(
                                    handle, chunk.message_index_offsets[cid]
                                )
                                found.extend(bulk.messages_at(raw, entries, cid))
                            else:
                                found.extend(bulk.channel_messages(raw, cid))
            except BagError as exc:
                msg = f'{path} is corrupt: {exc}'
                raise BagError(msg) from exc
            except OSError as exc:
                msg = f'cannot read {path}: {exc.strerror or exc}'
                raise BagError(msg) from exc
        if start_ns is not None or end_ns is not None:
            lo = 0 if start_ns is None else start_ns
            found = [m for m in found if m[0] >= lo and (end_ns is None or m[0] < end_ns)]
        found.sort(key=operator.itemgetter(0))
        return [m[0] for m in found], [m[1] for m in found]

    # -- lifecycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Nothing is held open between calls; kept for symmetry with the writer."""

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

    def _merge_topics(self) -> dict[str, TopicInfo]:
        meta_topics = {t.name: t for t in self._meta.topics} if self._meta else {}
        counts: dict[str, int] = {}
        first: dict[str, TopicInfo] = {}
        for summary in self._summaries:
            stats = summary.statistics
            per_channel = stats.channel_message_counts if stats is not None else {}
            for cid, channel in summary.channels.items():
                counts[channel.topic] = counts.get(channel.topic, 0) + int(per_channel.get(cid, 0))
                if channel.topic in first:
                    continue
                schema = summary.schemas.get(channel.schema_id)
                record = meta_topics.get(channel.topic)
                qos_text = channel.metadata.get('offered_qos_profiles')
                qos = (
                    parse_qos_profiles(qos_text)
                    if qos_text
                    else (record.qos if record is not None else ())
                )
                type_hash = channel.metadata.get('topic_type_hash') or (
                    record.type_hash if record is not None else ''
                )
                first[channel.topic] = TopicInfo(
                    name=channel.topic,
                    msgtype=schema.name if schema is not None else '',
                    count=0,
                    serialization_format=channel.message_encoding,
                    qos=qos,
                    type_hash=type_hash,
                    definition=schema.data.decode('utf-8', 'replace') if schema else '',
                    definition_encoding=schema.encoding if schema is not None else '',
                )
        out: dict[str, TopicInfo] = {}
        for name, info in first.items():
            out[name] = TopicInfo(
                name=info.name,
                msgtype=info.msgtype,
                count=counts[name],
                serialization_format=info.serialization_format,
                qos=info.qos,
                type_hash=info.type_hash,
                definition=info.definition,
                definition_encoding=info.definition_encoding,
            )
        return out


def read_summary(path: Path) -> tuple[Summary, tuple[str, str]]:
    """The MCAP summary and (profile, library) of a complete file; BagError otherwise."""
    try:
        with open(path, 'rb') as handle:
            reader = SeekingReader(handle, validate_crcs=True)
            header = reader.get_header()
            summary = reader.get_summary()
    except (McapError, ValueError, KeyError, EOFError, AssertionError) as exc:
        msg = f'{path} is corrupt: cannot read its MCAP summary ({type(exc).__name__}: {exc})'
        raise BagError(msg) from exc
    except OSError as exc:
        msg = f'cannot read {path}: {exc.strerror or exc}'
        raise BagError(msg) from exc
    if summary is None:
        msg = (
            f'{path} has no MCAP summary section (written without an index); '
            "run 'fsm-bag recover' on the bag to index it"
        )
        raise IncompleteBagError(msg)
    if header.profile != 'ros2':
        msg = f'{path} has MCAP profile {header.profile!r}, not a ROS 2 bag'
        raise BagError(msg)
    return summary, (header.profile, header.library)


def _file_info(path: Path, summary: Summary, header: tuple[str, str]) -> FileInfo:
    stats = summary.statistics
    count = int(stats.message_count) if stats is not None else 0
    compressions = sorted({ci.compression or 'none' for ci in summary.chunk_indexes})
    return FileInfo(
        path=path,
        size=path.stat().st_size,
        message_count=count,
        start_ns=int(stats.message_start_time) if stats is not None and count else 0,
        end_ns=int(stats.message_end_time) if stats is not None and count else 0,
        chunk_count=len(summary.chunk_indexes),
        compression=tuple(compressions),
        profile=header[0],
        library=header[1],
    )


def open_bag(path: str | os.PathLike[str]) -> BagReader:
    """Open a bag directory or a single `.mcap` file for reading."""
    return BagReader(path)
