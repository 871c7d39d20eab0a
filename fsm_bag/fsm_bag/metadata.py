"""rosbag2's `metadata.yaml`, version 9 (ROS 2 Jazzy).

Layout (field order as rosbag2's yaml-cpp encoder writes it; every field is required by
rosbag2's decoder for version 9):

    rosbag2_bagfile_information:
      version: 9
      storage_identifier: mcap
      duration: {nanoseconds: N}                  # last - first message log time
      starting_time: {nanoseconds_since_epoch: N}
      message_count: N
      topics_with_message_count:
        - topic_metadata:
            name: /fsm/measured
            type: geometry_msgs/msg/Vector3Stamped
            serialization_format: cdr
            offered_qos_profiles: [ {history: keep_last, depth: ..., ...} ]   # a list in v9
            type_description_hash: RIHS01_...
          message_count: N
      compression_format: ''                      # rosbag2 file/message compression only
      compression_mode: ''                        # ('' for MCAP chunk compression)
      relative_file_paths: [bag_0.mcap, ...]
      files:
        - {path: bag_0.mcap, starting_time: {...}, duration: {...}, message_count: N}
      custom_data: ~                              # or a str -> str map
      ros_distro: jazzy

The same mapping, without the `rosbag2_bagfile_information` root, is stored in every MCAP file
as the Metadata record `rosbag2` under the key `serialized_metadata`; rosbag2 reads it (the
last one in the file wins) when a file is opened without metadata.yaml, and takes the metadata
version from it to parse the channels' QoS strings.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml

from fsm_bag.errors import BagError
from fsm_bag.stored_qos import QosProfile, parse_qos_profiles

METADATA_FILE: Final = 'metadata.yaml'
METADATA_VERSION: Final = 9
ROOT_KEY: Final = 'rosbag2_bagfile_information'
STORAGE_ID: Final = 'mcap'
ROS_DISTRO: Final = 'jazzy'
#: Name and key of the MCAP Metadata record holding the serialized metadata.
MCAP_METADATA_NAME: Final = 'rosbag2'
MCAP_METADATA_KEY: Final = 'serialized_metadata'


#: `custom_data` keys the suite's bags carry: the recorder's count of samples missing per
#: topic (`missing:/fsm/measured: 0`), and the note `fsm-bag recover` leaves on a bag whose
#: recording was cut off and that it rebuilt.
MISSING_PREFIX: Final = 'missing:'
RECOVERED_KEY: Final = 'recovered'


@dataclass(frozen=True, kw_only=True)
class TopicRecord:
    """One entry of `topics_with_message_count`."""

    name: str
    msgtype: str
    serialization_format: str = 'cdr'
    qos: tuple[QosProfile, ...] = ()
    type_hash: str = ''
    message_count: int = 0


@dataclass(frozen=True, kw_only=True)
class FileRecord:
    """One entry of `files` (per storage file)."""

    path: str
    start_ns: int
    duration_ns: int
    message_count: int


@dataclass(frozen=True, kw_only=True)
class BagMetadata:
    """Contents of metadata.yaml."""

    version: int = METADATA_VERSION
    storage_identifier: str = STORAGE_ID
    start_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    topics: tuple[TopicRecord, ...] = ()
    compression_format: str = ''
    compression_mode: str = ''
    files: tuple[FileRecord, ...] = ()
    custom_data: Mapping[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO
    relative_file_paths: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.relative_file_paths and self.files:
            object.__setattr__(self, 'relative_file_paths', tuple(f.path for f in self.files))

    def to_dict(self) -> dict[str, Any]:
        """The mapping under `rosbag2_bagfile_information` (rosbag2's key order)."""
        return {
            'version': self.version,
            'storage_identifier': self.storage_identifier,
            'duration': {'nanoseconds': self.duration_ns},
            'starting_time': {'nanoseconds_since_epoch': self.start_ns},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.msgtype,
                        'serialization_format': t.serialization_format,
                        'offered_qos_profiles': [q.to_dict() for q in t.qos],
                        'type_description_hash': t.type_hash,
                    },
                    'message_count': t.message_count,
                }
                for t in self.topics
            ],
            'compression_format': self.compression_format,
            'compression_mode': self.compression_mode,
            'relative_file_paths': list(self.relative_file_paths),
            'files': [
                {
                    'path': f.path,
                    'starting_time': {'nanoseconds_since_epoch': f.start_ns},
                    'duration': {'nanoseconds': f.duration_ns},
                    'message_count': f.message_count,
                }
                for f in self.files
            ],
            'custom_data': dict(self.custom_data) if self.custom_data else None,
            'ros_distro': self.ros_distro,
        }

    def to_yaml(self, *, root: bool = True) -> str:
        """YAML text: metadata.yaml (`root=True`) or the MCAP record payload (`root=False`)."""
        body = self.to_dict()
        return _dump({ROOT_KEY: body} if root else body)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BagMetadata:
        """Parse the mapping under the root key (versions 4..9 are understood)."""
        try:
            version = int(data['version'])
            topics = tuple(
                TopicRecord(
                    name=str(t['topic_metadata']['name']),
                    msgtype=str(t['topic_metadata']['type']),
                    serialization_format=str(
                        t['topic_metadata'].get('serialization_format', 'cdr')
                    ),
                    qos=parse_qos_profiles(t['topic_metadata'].get('offered_qos_profiles')),
                    type_hash=str(t['topic_metadata'].get('type_description_hash') or ''),
                    message_count=int(t.get('message_count', 0)),
                )
                for t in data.get('topics_with_message_count') or ()
            )
            files = tuple(
                FileRecord(
                    path=str(f['path']),
                    start_ns=int(f['starting_time']['nanoseconds_since_epoch']),
                    duration_ns=int(f['duration']['nanoseconds']),
                    message_count=int(f['message_count']),
                )
                for f in data.get('files') or ()
            )
            custom = data.get('custom_data') or {}
            if not isinstance(custom, Mapping):
                msg = 'custom_data must be a mapping'
                raise TypeError(msg)
            return cls(
                version=version,
                storage_identifier=str(data['storage_identifier']),
                start_ns=int(data['starting_time']['nanoseconds_since_epoch']),
                duration_ns=int(data['duration']['nanoseconds']),
                message_count=int(data['message_count']),
                topics=topics,
                compression_format=str(data.get('compression_format') or ''),
                compression_mode=str(data.get('compression_mode') or ''),
                files=files,
                custom_data={str(k): str(v) for k, v in custom.items()},
                ros_distro=str(data.get('ros_distro') or ''),
                relative_file_paths=tuple(str(p) for p in data['relative_file_paths'] or ()),
            )
        except (KeyError, TypeError, ValueError) as exc:
            msg = f'invalid rosbag2 metadata: {type(exc).__name__}: {exc}'
            raise BagError(msg) from exc

    @classmethod
    def from_yaml(cls, text: str, *, source: str = 'metadata') -> BagMetadata:
        """Parse metadata.yaml text (with the root key) or an MCAP record payload (without)."""
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            msg = f'{source} is not valid YAML ({exc.__class__.__name__})'
            raise BagError(msg) from exc
        if isinstance(doc, Mapping) and ROOT_KEY in doc:
            doc = doc[ROOT_KEY]
        if not isinstance(doc, Mapping) or 'version' not in doc:
            msg = f'{source} is not rosbag2 metadata (no {ROOT_KEY}.version)'
            raise BagError(msg)
        try:
            return cls.from_dict(doc)
        except BagError as exc:
            msg = f'{source}: {exc}'
            raise BagError(msg) from exc


class _Dumper(yaml.SafeDumper):
    """Indents block sequences under their key and writes null as `~`, like yaml-cpp."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


def _represent_none(dumper: yaml.SafeDumper, _: None) -> yaml.Node:
    return dumper.represent_scalar('tag:yaml.org,2002:null', '~')


_Dumper.add_representer(type(None), _represent_none)


def _dump(data: object) -> str:
    return yaml.dump(
        data,
        Dumper=_Dumper,
        sort_keys=False,
        default_flow_style=False,
        allow_unicode=True,
        width=100_000,
    )


def write_metadata(directory: Path, meta: BagMetadata, *, fsync: bool = False) -> Path:
    """Write `directory/metadata.yaml` atomically (temp file + rename)."""
    target = directory / METADATA_FILE
    tmp = directory / f'.{METADATA_FILE}.tmp'
    data = meta.to_yaml().encode()
    with open(tmp, 'wb') as handle:
        handle.write(data)
        if fsync:
            handle.flush()
            os.fsync(handle.fileno())
    os.replace(tmp, target)
    if fsync:
        _fsync_dir(directory)
    return target


def read_metadata(directory: Path) -> BagMetadata:
    """Parse `directory/metadata.yaml`."""
    path = directory / METADATA_FILE
    try:
        text = path.read_text(encoding='utf-8')
    except UnicodeDecodeError as exc:
        msg = f'{path} is not a text file'
        raise BagError(msg) from exc
    except OSError as exc:
        msg = f'cannot read {path}: {exc.strerror or exc}'
        raise BagError(msg) from exc
    return BagMetadata.from_yaml(text, source=str(path))


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
