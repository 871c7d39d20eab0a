"""The QoS table of the contract: one profile per kind of topic, without rclpy.

Every QoS the suite uses is a row here. `fsm_runtime.qos_profiles` turns a row into an
`rclpy.qos.QoSProfile` for the nodes; `fsm_bag.stored_qos` turns it into what rosbag2 stores in a
bag. Nothing else spells out a history depth, a reliability or a durability.

Per-sample streams are published RELIABLE and TRANSIENT_LOCAL with a deep KEEP_LAST history:
a reliable publisher matches both reliable subscribers (the lock-step plant, the recorder,
which need every sample) and best-effort sensor-data subscribers (a real-time consumer that
tolerates loss). Subscribers pick with `subscriber_policy(lossless=...)`.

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

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final, Literal

from fsm_msgs_py.topics import QosKind, TopicSpec

History = Literal['keep_last', 'keep_all']
Reliability = Literal['reliable', 'best_effort']
Durability = Literal['volatile', 'transient_local']


@dataclass(frozen=True, kw_only=True)
class QosPolicy:
    """One row of the table: the policies a publisher offers or a subscriber requests.

    Policies are named as rmw (and rosbag2's metadata version 9) names them; deadline,
    lifespan and liveliness are always the rmw defaults.
    """

    history: History = 'keep_last'
    depth: int
    reliability: Reliability = 'reliable'
    durability: Durability = 'volatile'


#: History depth of per-sample streams: 2 s at 5 kHz. A reliable KEEP_LAST writer drops what
#: a slow reader has not acknowledged once the history wraps, so the depth is what lets a
#: recorder or monitor ride out a scheduling stall of that length without losing a sample.
STREAM_DEPTH: Final = 10000

#: Publishers of per-sample streams (measured, command, base_accel, controller/state, ...).
STREAM: Final = QosPolicy(depth=STREAM_DEPTH, durability='transient_local')
#: In-loop lossless subscribers: reliable, but only what is published after they joined.
STREAM_LOSSLESS: Final = QosPolicy(depth=STREAM_DEPTH)
#: A recorder's subscribers of the streams: the publisher's history too (module docstring), and
#: KEEP_ALL: such a reader acknowledges only what its cache holds (Fast DDS: 5000 unread
#: samples), so a lock-step plant that waits for acknowledgements (`fsm_runtime.lossless`)
#: slows to the recorder's pace instead of losing samples to a wrapped writer history.
STREAM_RECORDER: Final = QosPolicy(
    history='keep_all', depth=STREAM_DEPTH, durability='transient_local'
)
#: rclpy's `qos_profile_sensor_data`: for consumers that tolerate loss.
SENSOR_DATA: Final = QosPolicy(depth=5, reliability='best_effort')
#: Transient-local state published on change (controller/mode).
LATCHED: Final = QosPolicy(depth=1, durability='transient_local')
#: Low-rate events: /diagnostics, /parameter_events, the analysis outputs.
EVENTS: Final = QosPolicy(depth=100)
#: /clock: every tick reaches the lock-step vibration source.
CLOCK: Final = QosPolicy(depth=STREAM_DEPTH)

#: What a publisher of each kind of topic (`TopicSpec.qos`) offers.
PUBLISHER: Final[Mapping[QosKind, QosPolicy]] = {
    'stream': STREAM,
    'latched': LATCHED,
    'events': EVENTS,
    'clock': CLOCK,
}


def publisher_policy(spec: TopicSpec | QosKind) -> QosPolicy:
    """The profile a publisher of `spec` (a topic or its QoS kind) must offer."""
    kind = spec.qos if isinstance(spec, TopicSpec) else spec
    try:
        return PUBLISHER[kind]
    except KeyError:
        msg = f'unknown contract QoS kind {kind!r}; known: {", ".join(PUBLISHER)}'
        raise KeyError(msg) from None


def subscriber_policy(spec: TopicSpec, *, lossless: bool = True) -> QosPolicy:
    """The profile a subscriber of `spec` requests; `lossless=False` gives sensor-data QoS."""
    if spec.qos == 'stream':
        return STREAM_LOSSLESS if lossless else SENSOR_DATA
    return publisher_policy(spec)
