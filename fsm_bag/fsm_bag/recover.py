"""Rebuilds a complete bag from one whose recorder died (SIGKILL, power loss, full disk).

A killed recorder leaves MCAP files without summary and footer, possibly ending inside a
chunk, and a metadata.yaml that is missing or stale. `recover()` keeps every message that
reached the disk:

- complete files (footer and summary present) are kept as they are;
- every other file is scanned record by record (`scanner.scan`) and rewritten: same
  schemas, channels (QoS, type hash), messages with their log/publish times and sequence
  numbers, attachments and foreign metadata records, a fresh `rosbag2` metadata record, the
  summary section and footer. Chunks failing their CRC are dropped; a chunk cut off
  mid-write gives up its complete records;
- metadata.yaml is regenerated from the files (counts, times, topics, QoS, hashes), keeping
  `custom_data` and `ros_distro` from the old metadata.yaml or the files' `rosbag2` records.

In place (`out=None`), each damaged original is kept as `<file>.damaged` unless
`keep_damaged=False`; with `out`, the source bag is left untouched.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Final, Literal

from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.summary import Summary

from fsm_bag import scanner
from fsm_bag.errors import BagError
from fsm_bag.metadata import (
    MCAP_METADATA_KEY,
    MCAP_METADATA_NAME,
    METADATA_FILE,
    RECOVERED_KEY,
    ROS_DISTRO,
    BagMetadata,
    FileRecord,
    TopicRecord,
    read_metadata,
    write_metadata,
)
from fsm_bag.reader import bag_files, read_summary
from fsm_bag.stored_qos import parse_qos_profiles
from fsm_bag.writer import Compression, McapFile

DAMAGED_SUFFIX: Final = '.damaged'
_TMP_SUFFIX: Final = '.recovering'

FileStatus = Literal['complete', 'rebuilt', 'dropped']


@dataclass(frozen=True, kw_only=True)
class FileRecovery:
    """What happened to one storage file."""

    source: Path
    output: Path | None
    status: FileStatus
    message_count: int
    problem: str = ''
    partial_chunk_messages: int = 0
    dropped_chunks: int = 0
    orphan_messages: int = 0
    lost_bytes: int = 0


@dataclass(frozen=True, kw_only=True)
class RecoveryReport:
    """Outcome of `recover()`."""

    source: Path
    output: Path
    files: tuple[FileRecovery, ...]
    message_count: int
    metadata_rewritten: bool
    notes: tuple[str, ...] = ()

    @property
    def changed(self) -> bool:
        """True if any file was rebuilt or dropped, or metadata.yaml was rewritten."""
        return self.metadata_rewritten or any(f.status != 'complete' for f in self.files)


@dataclass
class _Topic:
    name: str
    msgtype: str
    serialization_format: str
    qos_text: str
    type_hash: str
    count: int = 0


@dataclass
class _State:
    topics: dict[str, _Topic] = field(default_factory=dict)
    files: list[FileRecord] = field(default_factory=list)
    custom_data: dict[str, str] | None = None
    ros_distro: str | None = None
    old: BagMetadata | None = None

    def topic(self, name: str, msgtype: str, encoding: str, meta: dict[str, str]) -> _Topic:
        entry = self.topics.get(name)
        if entry is None:
            entry = _Topic(
                name=name,
                msgtype=msgtype,
                serialization_format=encoding,
                qos_text=meta.get('offered_qos_profiles', ''),
                type_hash=meta.get('topic_type_hash', ''),
            )
            self.topics[name] = entry
        return entry

    def take_rosbag2_record(self, payload: str | None) -> None:
        if not payload:
            return
        try:
            meta = BagMetadata.from_yaml(payload, source='rosbag2 record')
        except BagError:
            return
        if meta.custom_data:
            self.custom_data = dict(meta.custom_data)
        if meta.ros_distro:
            self.ros_distro = meta.ros_distro

    def metadata(self, old: BagMetadata | None) -> BagMetadata:
        old_topics = {t.name: t for t in old.topics} if old is not None else {}
        topics = []
        for t in self.topics.values():
            known = old_topics.get(t.name)
            qos = parse_qos_profiles(t.qos_text) if t.qos_text else ()
            if not qos and known is not None:
                qos = known.qos
            topics.append(
                TopicRecord(
                    name=t.name,
                    msgtype=t.msgtype,
                    serialization_format=t.serialization_format,
                    qos=qos,
                    type_hash=t.type_hash or (known.type_hash if known else ''),
                    message_count=t.count,
                )
            )
        with_data = [f for f in self.files if f.message_count]
        start = min((f.start_ns for f in with_data), default=0)
        end = max((f.start_ns + f.duration_ns for f in with_data), default=0)
        custom = self.custom_data
        distro = self.ros_distro
        if old is not None:
            custom = dict(old.custom_data) if old.custom_data else custom
            distro = old.ros_distro or distro
        return BagMetadata(
            start_ns=start,
            duration_ns=end - start,
            message_count=sum(f.message_count for f in self.files),
            topics=tuple(topics),
            files=tuple(self.files),
            custom_data=custom or {},
            ros_distro=distro or ROS_DISTRO,
        )


def recover(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    keep_damaged: bool = True,
    salvage_partial: bool = True,
    fsync: bool = True,
) -> RecoveryReport:
    """Make the bag at `path` (a bag directory, or a file in one) complete and readable.

    `out`: write the recovered bag to this new (or empty) directory instead of in place.
    Raises BagError when there is nothing that could be a bag there (missing path, no .mcap
    files, foreign files, only empty files).
    """
    source = Path(path)
    if not source.exists():
        msg = f'no such file or directory: {source}'
        raise BagError(msg)
    directory = source if source.is_dir() else source.parent
    notes: list[str] = []
    old: BagMetadata | None = None
    if (directory / METADATA_FILE).is_file():
        try:
            old = read_metadata(directory)
        except BagError as exc:
            notes.append(f'ignored unreadable metadata.yaml ({exc})')
    files = _candidate_files(directory, old)
    for file in files:
        reason = scanner.sniff(file)
        if reason and not reason.startswith(('is empty', 'is truncated')):
            msg = f'{file} {reason}'
            raise BagError(msg)
    if not any(scanner.sniff(f) == '' for f in files):
        names = ', '.join(f.name for f in files)
        msg = f'{directory}: nothing to recover, every storage file is empty ({names})'
        raise BagError(msg)

    target = directory if out is None else Path(out)
    in_place = target.resolve() == directory.resolve()
    if not in_place:
        if target.exists() and (not target.is_dir() or any(target.iterdir())):
            msg = f'output {target} already exists and is not an empty directory'
            raise BagError(msg)
        target.mkdir(parents=True, exist_ok=True)

    state = _State(old=old)
    results: list[FileRecovery] = []
    for file in files:
        try:
            results.append(
                _recover_file(
                    file,
                    target,
                    state,
                    in_place=in_place,
                    keep_damaged=keep_damaged,
                    salvage_partial=salvage_partial,
                    fsync=fsync,
                )
            )
        except OSError as exc:
            msg = f'recovering {file} failed: {exc.strerror or exc}'
            raise BagError(msg) from exc
    kept = [r for r in results if r.status != 'dropped']
    if not kept:  # pragma: no cover - guarded by the sniff above
        msg = f'{directory}: no recoverable storage file'
        raise BagError(msg)

    meta = state.metadata(state.old)
    rebuilt = [r for r in results if r.status != 'complete']
    if rebuilt:  # say so in the bag: it was cut off, and is whole again up to that point
        when = datetime.now(UTC).strftime('%Y-%m-%d %H:%M:%S UTC')
        note = (
            f'{len(rebuilt)} of {len(results)} files rebuilt by fsm-bag recover on {when} '
            '(the recording was cut off; what it holds is complete up to there)'
        )
        meta = replace(meta, custom_data={**meta.custom_data, RECOVERED_KEY: note})
    rewrite = (
        not in_place
        or old is None
        or any(r.status != 'complete' for r in results)
        or old.message_count != meta.message_count
        or tuple(old.relative_file_paths) != meta.relative_file_paths
        or old.version != meta.version
    )
    if rewrite:
        try:
            write_metadata(target, meta, fsync=fsync)
        except OSError as exc:
            msg = f'cannot write {target / METADATA_FILE}: {exc.strerror or exc}'
            raise BagError(msg) from exc
    return RecoveryReport(
        source=directory,
        output=target,
        files=tuple(results),
        message_count=meta.message_count,
        metadata_rewritten=rewrite,
        notes=tuple(notes),
    )


def _candidate_files(directory: Path, old: BagMetadata | None) -> list[Path]:
    try:
        _, files, _ = bag_files(directory)
        return list(files)
    except BagError:
        pass
    found = sorted(directory.glob('*.mcap'))
    if old is not None:
        listed = [directory / Path(p).name for p in old.relative_file_paths]
        found = [p for p in listed if p.is_file()] + [p for p in found if p not in listed]
    if not found:
        msg = f'{directory}: no .mcap files, not a rosbag2 MCAP bag'
        raise BagError(msg)
    return found


def _recover_file(
    file: Path,
    target: Path,
    state: _State,
    *,
    in_place: bool,
    keep_damaged: bool,
    salvage_partial: bool,
    fsync: bool,
) -> FileRecovery:
    if scanner.sniff(file):
        _retire(file, in_place=in_place, keep_damaged=keep_damaged)
        return FileRecovery(
            source=file, output=None, status='dropped', message_count=0, problem='no data'
        )
    if scanner.footer_ok(file):
        try:
            summary, _ = read_summary(file)
        except BagError:
            pass
        else:
            return _keep_complete(file, target, state, summary, in_place=in_place)
    return _rebuild(
        file,
        target,
        state,
        in_place=in_place,
        keep_damaged=keep_damaged,
        salvage_partial=salvage_partial,
        fsync=fsync,
    )


def _keep_complete(
    file: Path, target: Path, state: _State, summary: Summary, *, in_place: bool
) -> FileRecovery:
    stats = summary.statistics
    counts = dict(stats.channel_message_counts) if stats is not None else {}
    for cid, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        entry = state.topic(
            channel.topic,
            schema.name if schema is not None else '',
            channel.message_encoding,
            dict(channel.metadata),
        )
        entry.count += int(counts.get(cid, 0))
    with open(file, 'rb') as handle:
        for record in SeekingReader(handle).iter_metadata():
            if record.name == MCAP_METADATA_NAME:
                state.take_rosbag2_record(record.metadata.get(MCAP_METADATA_KEY))
    count = int(stats.message_count) if stats is not None else 0
    start = int(stats.message_start_time) if stats is not None and count else 0
    end = int(stats.message_end_time) if stats is not None and count else 0
    state.files.append(
        FileRecord(path=file.name, start_ns=start, duration_ns=end - start, message_count=count)
    )
    output = file
    if not in_place:
        output = target / file.name
        shutil.copy2(file, output)
    return FileRecovery(source=file, output=output, status='complete', message_count=count)


def _compression_of(file: Path) -> Compression:
    found = scanner.peek_chunk_compression(file)
    if found == 'lz4':
        return 'lz4'
    if found == '':
        return 'none'
    return 'zstd'


def _rebuild(
    file: Path,
    target: Path,
    state: _State,
    *,
    in_place: bool,
    keep_damaged: bool,
    salvage_partial: bool,
    fsync: bool,
) -> FileRecovery:
    final = target / file.name
    tmp = target / f'.{file.name}{_TMP_SUFFIX}'
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    report = scanner.ScanReport(path=file)
    out = McapFile(tmp, compression=_compression_of(file), chunk_size=1 << 20)
    schema_map: dict[int, int] = {}
    channel_map: dict[int, tuple[int, _Topic]] = {}
    schema_names: dict[int, str] = {}
    count = 0
    orphans = 0
    try:
        for record in scanner.scan(file, report, salvage_partial=salvage_partial):
            if isinstance(record, Message):
                mapped = channel_map.get(record.channel_id)
                if mapped is None:
                    orphans += 1
                    continue
                out.add_message(
                    mapped[0], record.log_time, record.publish_time, record.data, record.sequence
                )
                mapped[1].count += 1
                count += 1
            elif isinstance(record, Schema):
                if record.id not in schema_map and record.id != 0:
                    schema_map[record.id] = out.add_schema(
                        record.name, record.encoding, record.data
                    )
                    schema_names[record.id] = record.name
            elif isinstance(record, Channel):
                if record.id in channel_map:
                    continue
                if record.schema_id != 0 and record.schema_id not in schema_map:
                    continue  # its schema was in a dropped chunk: messages become orphans
                entry = state.topic(
                    record.topic,
                    schema_names.get(record.schema_id, ''),
                    record.message_encoding,
                    record.metadata,
                )
                cid = out.add_channel(
                    record.topic,
                    record.message_encoding,
                    schema_map.get(record.schema_id, 0),
                    record.metadata,
                )
                channel_map[record.id] = (cid, entry)
            elif isinstance(record, Metadata):
                if record.name == MCAP_METADATA_NAME:
                    state.take_rosbag2_record(record.metadata.get(MCAP_METADATA_KEY))
                else:
                    out.add_metadata(record.name, record.metadata)
            elif isinstance(record, Attachment):
                out.add_attachment(
                    log_time=record.log_time,
                    create_time=record.create_time,
                    name=record.name,
                    media_type=record.media_type,
                    data=record.data,
                )
        start = out.start_ns if count else 0
        end = out.end_ns if count else 0
        state.files.append(
            FileRecord(path=file.name, start_ns=start, duration_ns=end - start, message_count=count)
        )
        interim = state.metadata(state.old)
        out.add_metadata(MCAP_METADATA_NAME, {MCAP_METADATA_KEY: interim.to_yaml(root=False)})
        out.finish(fsync=fsync)
    except BaseException:
        out.abandon()
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if in_place:
        if keep_damaged:
            os.replace(file, file.with_name(file.name + DAMAGED_SUFFIX))
        os.replace(tmp, final)
    else:
        os.replace(tmp, final)
    return FileRecovery(
        source=file,
        output=final,
        status='rebuilt',
        message_count=count,
        problem=report.problem if not report.complete else '',
        partial_chunk_messages=report.partial_chunk_messages,
        dropped_chunks=report.dropped_chunks,
        orphan_messages=orphans,
        lost_bytes=report.lost_bytes,
    )


def _retire(file: Path, *, in_place: bool, keep_damaged: bool) -> None:
    """Take a file without any data out of the bag (in place only)."""
    if not in_place:
        return
    if keep_damaged:
        os.replace(file, file.with_name(file.name + DAMAGED_SUFFIX))
    else:
        file.unlink()
