"""QoS profiles of the contract.

Per-sample streams are published RELIABLE with a deep KEEP_LAST history: a reliable
publisher matches both reliable subscribers (the lock-step plant, the recorder, which need
every sample) and best-effort sensor-data subscribers (a real-time consumer that tolerates
loss). Subscribers pick with `subscriber_qos(lossless=...)`.
"""

from __future__ import annotations

from typing import Final

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from fsm_msgs_py.topics import TopicSpec

#: History depth of per-sample streams: 2 s at 5 kHz. A reliable KEEP_LAST writer drops what
#: a slow reader has not acknowledged once the history wraps, so the depth is what lets a
#: recorder or monitor ride out a scheduling stall of that length without losing a sample,
#: while the publisher never blocks (the lock-step loop is paced by the controller alone).
STREAM_DEPTH: Final = 10000

STREAM_PUB: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
STREAM_SUB_LOSSLESS: Final = STREAM_PUB
STREAM_SUB_SENSOR: Final = qos_profile_sensor_data

LATCHED: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
EVENTS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
CLOCK: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def publisher_qos(spec: TopicSpec) -> QoSProfile:
    """The profile a publisher of `spec` must offer."""
    return {'stream': STREAM_PUB, 'latched': LATCHED, 'events': EVENTS, 'clock': CLOCK}[spec.qos]


def subscriber_qos(spec: TopicSpec, *, lossless: bool = True) -> QoSProfile:
    """The profile a subscriber of `spec` requests; `lossless=False` gives sensor-data QoS."""
    if spec.qos == 'stream':
        return STREAM_SUB_LOSSLESS if lossless else STREAM_SUB_SENSOR
    return publisher_qos(spec)
