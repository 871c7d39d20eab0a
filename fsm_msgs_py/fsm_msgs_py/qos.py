"""QoS profiles of the contract.

Per-sample streams are published RELIABLE and TRANSIENT_LOCAL with a deep KEEP_LAST history:
a reliable publisher matches both reliable subscribers (the lock-step plant, the recorder,
which need every sample) and best-effort sensor-data subscribers (a real-time consumer that
tolerates loss). Subscribers pick with `subscriber_qos(lossless=...)`.

Why transient-local: DDS discovery is two-sided, and under load a writer can match a new
reader a second or more after the reader matched it (measured here: a controller's command
writer 1.5 s behind the recorder's reader, while another writer of the same node was already
matched). What a volatile writer publishes in that gap is lost to the reader. A recorder that
requests TRANSIENT_LOCAL gets the writer's history when the match completes, so a bag holds
every sample from sample 0 whatever the discovery timing (within `STREAM_DEPTH`). In-loop
subscribers (controller, plant) request VOLATILE and never see a sample from before they
joined: stale samples must not reach a control law.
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
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: In-loop lossless subscribers: reliable, but only what is published after they joined.
STREAM_SUB_LOSSLESS: Final = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: A recorder's subscribers: the publisher's history too (see the module docstring).
STREAM_SUB_RECORDER: Final = STREAM_PUB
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
