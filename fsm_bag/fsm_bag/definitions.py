"""Message definitions and type hashes of the types a bag carries.

rosbag2 (mcap storage) stores one Schema per message type: name `pkg/msg/Type`, encoding
`ros2msg`, data = the type's .msg text followed by every dependency, each introduced by a line
of 80 '=' and `MSG: pkg/Type`. The channel carries the type's RIHS01 hash (REP 2011) under
`topic_type_hash`, and metadata.yaml repeats it as `type_description_hash`.

Both come from rosbags' Jazzy typestore, so no ROS installation is needed. rosbags emits the
definitions without comments; consumers (Foxglove, PlotJuggler, mcap_ros2, rosbags) parse the
fields only, and the hash does not depend on comments.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Final

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from fsm_bag.errors import BagError

SCHEMA_ENCODING_MSG: Final = 'ros2msg'
SCHEMA_ENCODING_IDL: Final = 'ros2idl'
_IDL_PREFIX: Final = '=' * 80 + '\nIDL: '
_TYPENAME: Final = re.compile(
    r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$'
)


@dataclass(frozen=True, kw_only=True)
class MessageType:
    """What a bag stores about one message type."""

    name: str
    definition: str
    encoding: str
    type_hash: str


def normalize_type_name(name: str) -> str:
    """`pkg/Type` or `pkg/msg/Type` -> `pkg/msg/Type` (the form rosbag2 stores)."""
    match = _TYPENAME.match(name)
    if match is None:
        msg = f'invalid message type name {name!r} (expected pkg/msg/Type)'
        raise BagError(msg)
    pkg, kind, typ = match.groups()
    return f'{pkg}/{kind or "msg"}/{typ}'


@functools.cache
def jazzy_typestore() -> Typestore:
    """rosbags' typestore of the ROS 2 Jazzy message types (common_interfaces and more)."""
    return get_typestore(Stores.ROS2_JAZZY)


@functools.cache
def lookup_type(name: str) -> MessageType:
    """Definition and RIHS01 hash of a Jazzy type, as rosbag2 would store them."""
    full = normalize_type_name(name)
    store = jazzy_typestore()
    if full not in store.fielddefs:
        msg = (
            f'message type {full!r} is unknown to the Jazzy typestore; '
            'pass definition= and type_hash= to add_topic'
        )
        raise BagError(msg)
    definition, _ = store.generate_msgdef(full, ros_version=2)
    return MessageType(
        name=full,
        definition=definition,
        encoding=schema_encoding(definition),
        type_hash=store.hash_rihs01(full),
    )


def schema_encoding(definition: str) -> str:
    """`ros2idl` for an IDL definition (rosbag2's '=== IDL:' form), else `ros2msg`."""
    return SCHEMA_ENCODING_IDL if definition.startswith(_IDL_PREFIX) else SCHEMA_ENCODING_MSG
