"""Any message of a bag as a Python object, decoded by rosbags' Jazzy typestore.

For the low-rate types the analysis reads field by field (parameter events, strings,
diagnostics); the high-rate contract types have numpy series (`fsm_bag.series`).
"""

from __future__ import annotations

import struct
from typing import Any

from fsm_bag.definitions import jazzy_typestore
from fsm_bag.errors import BagError
from fsm_msgs_py import cdr
from fsm_msgs_py.errors import ContractError

__all__ = ['decode_message']


def decode_message(data: bytes, msgtype: str) -> Any:
    """One message from CDR of either byte order, tolerant of Fast CDR's end padding.

    rosbags' `deserialize_cdr` refuses more than 3 bytes after the last field, but rclpy pads
    messages to 8 bytes (docs/bags.md); the generated deserializer itself is fine.
    """
    try:
        order = cdr.byte_order(data, msgtype)
    except ContractError as exc:
        raise BagError(str(exc)) from exc
    store = jazzy_typestore()
    try:
        msgdef = store.get_msgdef(msgtype)
        read = msgdef.deserialize_cdr_le if order == '<' else msgdef.deserialize_cdr_be
        message, pos = read(data[4:], 0, msgdef.cls, store)
    except (KeyError, struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
        msg = f'cannot decode {msgtype}: {type(exc).__name__}: {exc}'
        raise BagError(msg) from exc
    if len(data) - 4 - pos >= 8:
        msg = f'{msgtype}: {len(data) - 4 - pos} unexpected bytes after the message'
        raise BagError(msg)
    return message
