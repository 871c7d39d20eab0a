"""A bag's description, as `fsm-bag info` prints it (layout after `ros2 bag info`)."""

from __future__ import annotations

import datetime as dt
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fsm_bag.metadata import MISSING_PREFIX, RECOVERED_KEY
from fsm_bag.reader import BagReader, FileInfo
from fsm_bag.stored_qos import QosProfile

_NS = 1_000_000_000


@dataclass(frozen=True, kw_only=True)
class TopicSummary:
    """One topic: count and its mean rate over the topic's share of the bag."""

    name: str
    msgtype: str
    count: int
    rate_hz: float
    serialization_format: str
    qos: tuple[QosProfile, ...]
    type_hash: str


@dataclass(frozen=True, kw_only=True)
class BagInfo:
    """Everything `fsm-bag info` shows."""

    path: Path
    storage_identifier: str
    ros_distro: str
    metadata_version: int | None
    files: tuple[FileInfo, ...]
    size: int
    message_count: int
    start_ns: int
    end_ns: int
    duration_ns: int
    chunk_compression: tuple[str, ...]
    compression_format: str
    compression_mode: str
    topics: tuple[TopicSummary, ...]
    custom_data: dict[str, str]

    @property
    def missing(self) -> dict[str, int]:
        """Samples the recorder found missing, per topic (empty: it did not say)."""
        out = {}
        for key, value in self.custom_data.items():
            if key.startswith(MISSING_PREFIX):
                try:
                    out[key[len(MISSING_PREFIX) :]] = int(value)
                except ValueError:
                    continue
        return out

    @property
    def status(self) -> str:
        """'complete', or how `fsm-bag recover` rebuilt a cut-off recording."""
        note = self.custom_data.get(RECOVERED_KEY)
        return f'recovered: {note}' if note else 'complete'


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Describe the bag at `path` (directory or .mcap file)."""
    with BagReader(path) as bag:
        meta = bag.metadata
        duration_s = bag.duration_ns / _NS
        topics = tuple(
            TopicSummary(
                name=t.name,
                msgtype=t.msgtype,
                count=t.count,
                # (count - 1) intervals over the bag's span: exact for a topic that spans it.
                rate_hz=(t.count - 1) / duration_s if t.count > 1 and duration_s > 0 else 0.0,
                serialization_format=t.serialization_format,
                qos=t.qos,
                type_hash=t.type_hash,
            )
            for t in bag.topics.values()
        )
        compressions = sorted({c for f in bag.files for c in f.compression})
        return BagInfo(
            path=bag.path,
            storage_identifier='mcap',
            ros_distro=meta.ros_distro if meta is not None else '',
            metadata_version=meta.version if meta is not None else None,
            files=bag.files,
            size=bag.size,
            message_count=bag.message_count,
            start_ns=bag.start_ns,
            end_ns=bag.end_ns,
            duration_ns=bag.duration_ns,
            chunk_compression=tuple(compressions),
            compression_format=meta.compression_format if meta is not None else '',
            compression_mode=meta.compression_mode if meta is not None else '',
            topics=topics,
            custom_data=dict(meta.custom_data) if meta is not None else {},
        )


def human_size(size: int) -> str:
    """1536 -> '1.5 KiB'."""
    value = float(size)
    for unit in ('B', 'KiB', 'MiB', 'GiB', 'TiB'):
        if value < 1024 or unit == 'TiB':
            return f'{size} B' if unit == 'B' else f'{value:.1f} {unit}'
        value /= 1024
    raise AssertionError  # pragma: no cover


def format_time(ns: int) -> str:
    """Epoch nanoseconds -> 'Dec 13 2025 03:14:00.123456789 UTC (1765595640.123456789)'."""
    sec, frac = divmod(ns, _NS)
    stamp = dt.datetime.fromtimestamp(sec, tz=dt.UTC)
    return f'{stamp:%b %d %Y %H:%M:%S}.{frac:09d} UTC ({sec}.{frac:09d})'


def format_info(info: BagInfo) -> str:
    """The text `fsm-bag info` prints."""
    lines: list[str] = []
    for i, f in enumerate(info.files):
        label = 'Files:' if i == 0 else ''
        lines.append(
            f'{label:<19}{f.path.name}  ({human_size(f.size)}, {f.message_count} messages)'
        )
    compression = ', '.join(info.chunk_compression) or 'none'
    if info.compression_mode:
        compression += f'; rosbag2 {info.compression_mode} {info.compression_format}'
    lines += [
        f'{"Bag size:":<19}{human_size(info.size)}',
        f'{"Storage id:":<19}{info.storage_identifier}',
        f'{"ROS Distro:":<19}{info.ros_distro or "unknown"}',
        f'{"Metadata:":<19}'
        + (f'version {info.metadata_version}' if info.metadata_version else 'none (bare MCAP)'),
        f'{"Duration:":<19}{info.duration_ns / _NS:.9f}s',
        f'{"Start:":<19}' + (format_time(info.start_ns) if info.message_count else 'n/a'),
        f'{"End:":<19}' + (format_time(info.end_ns) if info.message_count else 'n/a'),
        f'{"Messages:":<19}{info.message_count}',
        f'{"Status:":<19}{info.status}',
        f'{"Compression:":<19}{compression} (MCAP chunks)',
    ]
    shown = {
        k: v
        for k, v in info.custom_data.items()
        if not k.startswith(MISSING_PREFIX) and k != RECOVERED_KEY
    }
    if shown:
        items = ', '.join(f'{k}={v}' for k, v in sorted(shown.items()))
        lines.append(f'{"Custom data:":<19}{items}')
    missing = info.missing
    if not info.topics:
        lines.append(f'{"Topic information:":<19}(none)')
    for i, t in enumerate(info.topics):
        label = 'Topic information:' if i == 0 else ''
        lost = f' | Missing: {missing[t.name]}' if t.name in missing else ''
        lines.append(
            f'{label:<19}Topic: {t.name} | Type: {t.msgtype} | Count: {t.count}{lost} | '
            f'Rate: {t.rate_hz:.1f} Hz | Serialization Format: {t.serialization_format}'
        )
    return '\n'.join(lines)


def info_dict(info: BagInfo) -> dict[str, Any]:
    """JSON-friendly form of `info` (`fsm-bag info --json`)."""
    return {
        'path': str(info.path),
        'storage_identifier': info.storage_identifier,
        'ros_distro': info.ros_distro,
        'metadata_version': info.metadata_version,
        'size': info.size,
        'message_count': info.message_count,
        'start_ns': info.start_ns,
        'end_ns': info.end_ns,
        'duration_ns': info.duration_ns,
        'chunk_compression': list(info.chunk_compression),
        'compression_format': info.compression_format,
        'compression_mode': info.compression_mode,
        'custom_data': info.custom_data,
        'status': info.status,
        'missing': info.missing,
        'files': [
            {
                'path': str(f.path),
                'size': f.size,
                'message_count': f.message_count,
                'start_ns': f.start_ns,
                'end_ns': f.end_ns,
                'chunks': f.chunk_count,
                'compression': list(f.compression),
                'library': f.library,
            }
            for f in info.files
        ],
        'topics': [
            {
                'name': t.name,
                'type': t.msgtype,
                'count': t.count,
                'rate_hz': t.rate_hz,
                'serialization_format': t.serialization_format,
                'type_hash': t.type_hash,
                'offered_qos_profiles': [q.to_dict() for q in t.qos],
            }
            for t in info.topics
        ],
    }
