"""QoS profiles as rosbag2 stores them, described without rclpy.

rosbag2 records, per topic, the QoS profiles its publishers *offered*. Metadata version 9
(Jazzy) serializes each policy by its rmw name (`keep_last`, `reliable`, `transient_local`,
...) instead of the rmw enum integer of versions <= 8, and durations as `{sec, nsec}`. The same
list appears twice in a bag:

- in `metadata.yaml`, as a YAML sequence under `topic_metadata.offered_qos_profiles`;
- in each MCAP channel's metadata under the key `offered_qos_profiles`, as that sequence
  dumped to a YAML *string* (rosbag2's `serialize_rclcpp_qos_vector`).

`ros2 bag play` re-offers the recorded profile, so reliability and durability matter (a
transient-local topic replays latched). A zero duration means "unspecified" (rmw default);
`QosDuration.INFINITE` is what rmw reports for an infinite deadline/lifespan/lease.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, TypeVar

import yaml

from fsm_bag.errors import BagError
from fsm_msgs_py.qos import QosPolicy, publisher_policy
from fsm_msgs_py.topics import QosKind

_NS_PER_S: Final = 1_000_000_000
_INT64_MAX: Final = 2**63 - 1
_E = TypeVar('_E', bound=enum.StrEnum)


class History(enum.StrEnum):
    """rmw history policy (value = rmw name used by metadata version 9)."""

    SYSTEM_DEFAULT = 'system_default'
    KEEP_LAST = 'keep_last'
    KEEP_ALL = 'keep_all'
    UNKNOWN = 'unknown'


class Reliability(enum.StrEnum):
    """rmw reliability policy."""

    SYSTEM_DEFAULT = 'system_default'
    RELIABLE = 'reliable'
    BEST_EFFORT = 'best_effort'
    UNKNOWN = 'unknown'
    BEST_AVAILABLE = 'best_available'


class Durability(enum.StrEnum):
    """rmw durability policy."""

    SYSTEM_DEFAULT = 'system_default'
    TRANSIENT_LOCAL = 'transient_local'
    VOLATILE = 'volatile'
    UNKNOWN = 'unknown'
    BEST_AVAILABLE = 'best_available'


class Liveliness(enum.StrEnum):
    """rmw liveliness policy."""

    SYSTEM_DEFAULT = 'system_default'
    AUTOMATIC = 'automatic'
    MANUAL_BY_TOPIC = 'manual_by_topic'
    UNKNOWN = 'unknown'
    BEST_AVAILABLE = 'best_available'


# rmw enum integers, used by metadata versions <= 8 (read-only support).
_HISTORY_INT: Final = {0: History.SYSTEM_DEFAULT, 1: History.KEEP_LAST, 2: History.KEEP_ALL}
_RELIABILITY_INT: Final = {
    0: Reliability.SYSTEM_DEFAULT,
    1: Reliability.RELIABLE,
    2: Reliability.BEST_EFFORT,
    3: Reliability.UNKNOWN,
    4: Reliability.BEST_AVAILABLE,
}
_DURABILITY_INT: Final = {
    0: Durability.SYSTEM_DEFAULT,
    1: Durability.TRANSIENT_LOCAL,
    2: Durability.VOLATILE,
    3: Durability.UNKNOWN,
    4: Durability.BEST_AVAILABLE,
}
_LIVELINESS_INT: Final = {
    0: Liveliness.SYSTEM_DEFAULT,
    1: Liveliness.AUTOMATIC,
    3: Liveliness.MANUAL_BY_TOPIC,
    4: Liveliness.UNKNOWN,
    5: Liveliness.BEST_AVAILABLE,
}


@dataclass(frozen=True, kw_only=True)
class QosDuration:
    """A QoS duration as rmw_time_t: whole seconds plus nanoseconds (0 = unspecified)."""

    sec: int = 0
    nsec: int = 0

    def __post_init__(self) -> None:
        if self.sec < 0 or not 0 <= self.nsec < _NS_PER_S:
            msg = f'invalid QoS duration sec={self.sec} nsec={self.nsec}'
            raise BagError(msg)

    @classmethod
    def from_ns(cls, ns: int) -> QosDuration:
        """From integer nanoseconds (rclpy's `Duration.nanoseconds`)."""
        if ns < 0:
            msg = f'QoS duration must be >= 0 ns, got {ns}'
            raise BagError(msg)
        sec, nsec = divmod(min(int(ns), _INT64_MAX), _NS_PER_S)
        return cls(sec=sec, nsec=nsec)

    @property
    def ns(self) -> int:
        """Total nanoseconds."""
        return self.sec * _NS_PER_S + self.nsec

    def to_dict(self) -> dict[str, int]:
        return {'sec': self.sec, 'nsec': self.nsec}


UNSPECIFIED: Final = QosDuration()
#: RMW_DURATION_INFINITE (INT64_MAX ns), as Fast DDS reports an infinite deadline/lifespan.
INFINITE: Final = QosDuration.from_ns(_INT64_MAX)


@dataclass(frozen=True, kw_only=True)
class QosProfile:
    """One offered QoS profile (the fields of rmw_qos_profile_t that rosbag2 stores)."""

    history: History = History.KEEP_LAST
    depth: int = 10
    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    deadline: QosDuration = field(default_factory=QosDuration)
    lifespan: QosDuration = field(default_factory=QosDuration)
    liveliness: Liveliness = Liveliness.SYSTEM_DEFAULT
    liveliness_lease_duration: QosDuration = field(default_factory=QosDuration)
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        if self.depth < 0:
            msg = f'QoS depth must be >= 0, got {self.depth}'
            raise BagError(msg)

    def to_dict(self) -> dict[str, object]:
        """The profile in rosbag2's metadata-version-9 layout (key order as rosbag2)."""
        return {
            'history': str(self.history),
            'depth': self.depth,
            'reliability': str(self.reliability),
            'durability': str(self.durability),
            'deadline': self.deadline.to_dict(),
            'lifespan': self.lifespan.to_dict(),
            'liveliness': str(self.liveliness),
            'liveliness_lease_duration': self.liveliness_lease_duration.to_dict(),
            'avoid_ros_namespace_conventions': self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> QosProfile:
        """Parse one profile; policies may be v9 names or v<=8 rmw integers."""
        try:
            return cls(
                history=_policy(data.get('history', 'keep_last'), History, _HISTORY_INT),
                depth=int(_as_int(data.get('depth', 0))),
                reliability=_policy(
                    data.get('reliability', 'system_default'), Reliability, _RELIABILITY_INT
                ),
                durability=_policy(
                    data.get('durability', 'system_default'), Durability, _DURABILITY_INT
                ),
                deadline=_duration(data.get('deadline')),
                lifespan=_duration(data.get('lifespan')),
                liveliness=_policy(
                    data.get('liveliness', 'system_default'), Liveliness, _LIVELINESS_INT
                ),
                liveliness_lease_duration=_duration(data.get('liveliness_lease_duration')),
                avoid_ros_namespace_conventions=bool(
                    data.get('avoid_ros_namespace_conventions', False)
                ),
            )
        except (TypeError, ValueError) as exc:
            msg = f'invalid QoS profile {dict(data)!r}: {exc}'
            raise BagError(msg) from exc


def _as_int(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | str):
        msg = f'expected an integer, got {value!r}'
        raise TypeError(msg)
    return int(value)


def _policy(value: object, kind: type[_E], by_int: Mapping[int, _E]) -> _E:
    if isinstance(value, int) and not isinstance(value, bool):
        return by_int.get(value, kind('unknown'))
    if isinstance(value, str):
        try:
            return kind(value.lower())
        except ValueError:
            return kind('unknown')
    msg = f'expected a {kind.__name__} policy, got {value!r}'
    raise TypeError(msg)


def _duration(value: object) -> QosDuration:
    if value is None:
        return QosDuration()
    if not isinstance(value, Mapping):
        msg = f'expected a {{sec, nsec}} duration, got {value!r}'
        raise TypeError(msg)
    return QosDuration.from_ns(
        _as_int(value.get('sec', 0)) * _NS_PER_S + _as_int(value.get('nsec', 0))
    )


def qos_list(profiles: QosProfile | Iterable[QosProfile] | None) -> tuple[QosProfile, ...]:
    """Normalize a single profile, several or none to a tuple."""
    if profiles is None:
        return ()
    if isinstance(profiles, QosProfile):
        return (profiles,)
    out = tuple(profiles)
    for item in out:
        if not isinstance(item, QosProfile):
            msg = f'expected QosProfile, got {type(item).__name__} (use qos_from_rclpy)'
            raise BagError(msg)
    return out


def dump_qos_profiles(profiles: Sequence[QosProfile]) -> str:
    """The channel-metadata string: the v9 YAML sequence, as rosbag2's YAML::Dump writes it.

    An empty list gives '' (what rosbag2 stores when no publisher was seen).
    """
    if not profiles:
        return ''
    text = yaml.safe_dump(
        [p.to_dict() for p in profiles], sort_keys=False, default_flow_style=False
    )
    return text.rstrip('\n')


def parse_qos_profiles(value: object) -> tuple[QosProfile, ...]:
    """Parse offered_qos_profiles from metadata.yaml (a list) or channel metadata (a string)."""
    if value is None or value == '':
        return ()
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            msg = f'offered_qos_profiles is not valid YAML: {exc}'
            raise BagError(msg) from exc
        if value is None:
            return ()
    if not isinstance(value, list):
        msg = f'offered_qos_profiles must be a list, got {type(value).__name__}'
        raise BagError(msg)
    out: list[QosProfile] = []
    for item in value:
        if not isinstance(item, Mapping):
            msg = f'offered_qos_profiles entry must be a mapping, got {item!r}'
            raise BagError(msg)
        out.append(QosProfile.from_dict(item))
    return tuple(out)


def qos_from_rclpy(profile: Any) -> QosProfile:
    """Describe an `rclpy.qos.QoSProfile` (duck-typed: rclpy is not imported here).

    Works for the profiles of `node.get_publishers_info_by_topic()`, which is what a recorder
    should store: the publishers' offered QoS, as `ros2 bag record` does.
    """
    try:
        return QosProfile(
            history=History(profile.history.name.lower()),
            depth=int(profile.depth),
            reliability=Reliability(profile.reliability.name.lower()),
            durability=Durability(profile.durability.name.lower()),
            deadline=QosDuration.from_ns(int(profile.deadline.nanoseconds)),
            lifespan=QosDuration.from_ns(int(profile.lifespan.nanoseconds)),
            liveliness=Liveliness(profile.liveliness.name.lower()),
            liveliness_lease_duration=QosDuration.from_ns(
                int(profile.liveliness_lease_duration.nanoseconds)
            ),
            avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
        )
    except (AttributeError, TypeError, ValueError) as exc:
        msg = f'not an rclpy QoSProfile: {profile!r} ({exc})'
        raise BagError(msg) from exc


def from_policy(policy: QosPolicy) -> QosProfile:
    """A row of the contract's QoS table (`fsm_msgs_py.qos`) as rosbag2 stores it."""
    return QosProfile(
        history=History(policy.history),
        depth=policy.depth,
        reliability=Reliability(policy.reliability),
        durability=Durability(policy.durability),
    )


def contract_qos(kind: QosKind) -> QosProfile:
    """What a publisher of a contract QoS kind (`TopicSpec.qos`) offers, as in a bag."""
    try:
        return from_policy(publisher_policy(kind))
    except KeyError as exc:
        raise BagError(str(exc.args[0])) from None
