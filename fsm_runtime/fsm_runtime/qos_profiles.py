"""The contract's QoS table (`fsm_msgs_py.qos`) as rclpy profiles.

Nodes take their profiles from here, never build one from scratch: a row of the table is the
only place a depth, a reliability or a durability is chosen.
"""

from __future__ import annotations

import functools
from typing import Final

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fsm_msgs_py import qos as table
from fsm_msgs_py.qos import QosPolicy
from fsm_msgs_py.topics import TopicSpec

_HISTORY: Final = {'keep_last': HistoryPolicy.KEEP_LAST, 'keep_all': HistoryPolicy.KEEP_ALL}
_RELIABILITY: Final = {
    'reliable': ReliabilityPolicy.RELIABLE,
    'best_effort': ReliabilityPolicy.BEST_EFFORT,
}
_DURABILITY: Final = {
    'volatile': DurabilityPolicy.VOLATILE,
    'transient_local': DurabilityPolicy.TRANSIENT_LOCAL,
}


@functools.cache
def profile(policy: QosPolicy) -> QoSProfile:
    """The rclpy profile of one row of the table."""
    return QoSProfile(
        history=_HISTORY[policy.history],
        depth=policy.depth,
        reliability=_RELIABILITY[policy.reliability],
        durability=_DURABILITY[policy.durability],
    )


def requested(
    reliability: str, durability: str, *, depth: int, history: str = 'keep_last'
) -> QoSProfile:
    """A subscription profile from rmw policy names (the recorder's per-topic adaptation)."""
    return profile(
        QosPolicy(
            history=history,  # type: ignore[arg-type]
            depth=depth,
            reliability=reliability,  # type: ignore[arg-type]
            durability=durability,  # type: ignore[arg-type]
        )
    )


STREAM_PUB: Final = profile(table.STREAM)
STREAM_SUB_LOSSLESS: Final = profile(table.STREAM_LOSSLESS)
STREAM_SUB_RECORDER: Final = profile(table.STREAM_RECORDER)
STREAM_SUB_SENSOR: Final = profile(table.SENSOR_DATA)
LATCHED: Final = profile(table.LATCHED)
EVENTS: Final = profile(table.EVENTS)
CLOCK: Final = profile(table.CLOCK)


def publisher_qos(spec: TopicSpec) -> QoSProfile:
    """The profile a publisher of `spec` must offer."""
    return profile(table.publisher_policy(spec))


def subscriber_qos(spec: TopicSpec, *, lossless: bool = True) -> QoSProfile:
    """The profile a subscriber of `spec` requests; `lossless=False` gives sensor-data QoS."""
    return profile(table.subscriber_policy(spec, lossless=lossless))
