"""What `fsm-replay` republishes and when, without rclpy.

- `select_topics`: the bag's topics to replay. By default every topic except the recording
  session's own bookkeeping (`/parameter_events`, `/rosout`, `/diagnostics`, the analysis
  node's outputs) and, with `--clock`, the recorded `/clock` (the replayer then owns it).
- `replay_qos`: the profile a replay publisher offers, from what the topic's publishers
  offered when it was recorded (`ros2 bag play` re-offers the recorded QoS too): reliable
  unless every recorded publisher was best effort, transient-local only if all were, a deep
  KEEP_LAST history (graph info has no depth, recordings store `unknown`/0): up to the
  topic's message count (max 50000), so a fast replay can repair what a subscriber missed.
  A transient-local topic of unstamped messages is state (`controller/mode`) and replays
  latched, depth 1; header-stamped ones are sample streams and keep the deep history.
- `messages`: the bag's messages in log-time order, once or looped. A loop pass k is shifted
  by k * (bag duration + one median message interval): its bag time, and the header stamp of
  stamped messages (their CDR is patched), so time keeps moving forward (a controller rejects
  stamps that go back; `ros2 bag play --loop` restarts the clock instead).
- `Pacer`: when a message is due on the wall clock for a rate (0: as fast as possible).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Final

from fsm_analysis.errors import AnalysisError
from fsm_analysis.recorder import stamped_definition
from fsm_bag import BagReader, QosProfile
from fsm_bag.stored_qos import Durability, History, Reliability
from fsm_msgs_py import topics
from fsm_msgs_py.cdr import header_stamp, shift_stamp

_NS: Final = 1_000_000_000
REPLAY_DEPTH: Final = 1000
MAX_DEPTH: Final = 50_000
EXCLUDED: Final = ('/parameter_events', '/rosout', '/diagnostics')


@dataclass(frozen=True, kw_only=True)
class ReplayTopic:
    """One topic to republish."""

    name: str
    msgtype: str
    qos: QosProfile
    count: int
    #: The type starts with a std_msgs/Header (its stamp is at bytes 4..12 of the CDR).
    stamped: bool


def replay_qos(
    recorded: Sequence[QosProfile], count: int = 0, *, stamped: bool = False
) -> QosProfile:
    """The offered profile of a replay publisher (see module docstring).

    The history holds up to `count` messages (the topic's, capped at `MAX_DEPTH`), so a fast
    replay can still repair what a subscriber missed; a transient-local topic keeps only its
    latest message unless it is `stamped` (a stream of samples).
    """
    best_effort = bool(recorded) and all(p.reliability == Reliability.BEST_EFFORT for p in recorded)
    latched = bool(recorded) and all(p.durability == Durability.TRANSIENT_LOCAL for p in recorded)
    depth = max(
        [
            REPLAY_DEPTH,
            min(count, MAX_DEPTH),
            *(p.depth for p in recorded if p.history == History.KEEP_LAST),
        ]
    )
    return QosProfile(
        history=History.KEEP_LAST,
        depth=1 if latched and not stamped else depth,
        reliability=Reliability.BEST_EFFORT if best_effort else Reliability.RELIABLE,
        durability=Durability.TRANSIENT_LOCAL if latched else Durability.VOLATILE,
    )


def resolve_names(names: Sequence[str], namespace: str) -> list[str]:
    """Relative names go under `namespace`."""
    return [topics.resolve(n.strip(), namespace) for n in names if n.strip()]


def select_topics(
    bag: BagReader,
    requested: Sequence[str] | None = None,
    *,
    namespace: str = topics.DEFAULT_NAMESPACE,
    clock: bool = False,
) -> list[ReplayTopic]:
    """The topics to replay (AnalysisError naming what is available if a request is wrong)."""
    available = bag.topics
    if requested:
        names = resolve_names(requested, namespace)
        missing = [n for n in names if n not in available]
        if missing:
            have = ', '.join(sorted(available)) or 'none'
            msg = f'not in the bag: {", ".join(missing)} (it has: {have})'
            raise AnalysisError(msg)
        if clock and topics.CLOCK.name in names:
            msg = (
                '--clock publishes /clock from the bag time: do not also replay the recorded /clock'
            )
            raise AnalysisError(msg)
    else:
        own = {
            topics.resolve(topics.ERROR_STATS.name, namespace),
            topics.resolve(topics.ERROR_SPECTRUM.name, namespace),
        }
        names = [
            n
            for n in available
            if n not in EXCLUDED and n not in own and not (clock and n == topics.CLOCK.name)
        ]
    out = []
    for name in dict.fromkeys(names):
        info = available[name]
        if info.count == 0:
            continue
        if info.serialization_format != 'cdr':
            msg = (
                f'{name}: serialization {info.serialization_format!r} cannot be replayed (cdr only)'
            )
            raise AnalysisError(msg)
        stamped = stamped_definition(info.definition)
        out.append(
            ReplayTopic(
                name=name,
                msgtype=info.msgtype,
                qos=replay_qos(info.qos, info.count, stamped=stamped),
                count=info.count,
                stamped=stamped,
            )
        )
    if not out:
        msg = f'{bag.path}: no messages to replay' + ('' if requested else ' (bag empty?)')
        raise AnalysisError(msg)
    return out


@dataclass(frozen=True, kw_only=True)
class Item:
    """One message to republish."""

    topic: str
    bag_time_ns: int  # log time, shifted by the loop offset
    key_ns: int  # header stamp for stamped types, else the bag time (for --follow-clock)
    data: bytes
    loop: int


def loop_period_ns(bag: BagReader, names: Sequence[str]) -> int:
    """Bag duration plus one median message interval: the shift of each loop pass."""
    total = sum(bag.topics[n].count for n in names)
    duration = max(bag.duration_ns, 0)
    step = duration // max(total - 1, 1) if total > 1 else _NS
    return duration + max(step, 1)


def _in_order(
    bag: BagReader, names: Sequence[str], window_ns: int
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, data) in log-time order, read a time window at a time.

    Each window is read per topic through the message indexes (`BagReader.topic_data`),
    several times faster than iterating every record, and merged by log time (ties: the
    order of `names`).
    """
    start, end = bag.start_ns, bag.end_ns
    while start <= end:
        stop = start + window_ns
        rows: list[tuple[int, int, bytes]] = []
        for k, name in enumerate(names):
            times, data = bag.topic_data(name, start_ns=start, end_ns=stop)
            rows.extend(zip(times, [k] * len(times), data, strict=True))
        rows.sort(key=lambda r: (r[0], r[1]))
        for t, k, d in rows:
            yield names[k], t, d
        start = stop


def messages(
    bag: BagReader,
    selected: Sequence[ReplayTopic],
    *,
    loop: bool = False,
    window_ns: int = _NS,
) -> Iterator[Item]:
    """The selected messages in log-time order; forever with `loop` (see module docstring)."""
    names = [t.name for t in selected]
    stamped = {t.name: t.stamped for t in selected}
    period = loop_period_ns(bag, names)
    k = 0
    while True:
        offset = k * period
        count = 0
        for topic, log_ns, raw in _in_order(bag, names, window_ns):
            data = raw
            is_stamped = stamped[topic] and len(data) >= 12
            if is_stamped and offset:
                data = shift_stamp(data, offset)
            t = log_ns + offset
            yield Item(
                topic=topic,
                bag_time_ns=t,
                key_ns=header_stamp(data) if is_stamped else t,
                data=data,
                loop=k,
            )
            count += 1
        if not loop or count == 0:
            return
        k += 1


class Pacer:
    """Wall-clock due times of bag times at `rate` (0: everything is due at once)."""

    def __init__(self, rate: float, first_bag_ns: int, wall_start: float) -> None:
        if not (math.isfinite(rate) and rate >= 0):
            msg = f'rate must be >= 0 (0: as fast as possible), got {rate}'
            raise AnalysisError(msg)
        self.rate = rate
        self.first = first_bag_ns
        self.wall_start = wall_start

    def due(self, bag_ns: int) -> float:
        """Wall time (same clock as `wall_start`) at which `bag_ns` is due."""
        if self.rate == 0:
            return self.wall_start
        return self.wall_start + (bag_ns - self.first) * 1e-9 / self.rate


class ClockTicker:
    """Which bag times to publish on /clock: every `period_ns` of bag time, and the first."""

    def __init__(self, period_ns: int) -> None:
        if period_ns <= 0:
            msg = f'clock period must be > 0 ns, got {period_ns}'
            raise AnalysisError(msg)
        self.period = period_ns
        self.next: int | None = None

    def tick(self, bag_ns: int) -> bool:
        """True when /clock should be published at `bag_ns` (before its message)."""
        if self.next is None or bag_ns >= self.next:
            self.next = bag_ns + self.period
            return True
        return False
