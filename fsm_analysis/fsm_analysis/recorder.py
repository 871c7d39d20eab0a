"""The recorder behind the analysis node, without rclpy.

`Recorder` owns one `BagWriter`: a topic enters the bag when its first message arrives, with
the QoS profiles its publishers offered at that moment (what `ros2 bag record` stores), and
every message is written with the receive time as log time. It counts messages, bytes and
losses per topic and says how the recording is doing (`health()`), which the node publishes
on `/diagnostics`.

Losses are inferred from the header stamps of stamped topics (`GapCounter`): DDS's
sample-lost status would say it directly, but with rclpy's EventsExecutor (the suite's
executor) a subscription with a `message_lost` callback deadlocks under heavy loss, so the
recorder does not register one.

`subscription_policy()` is `ros2 bag record`'s QoS adaptation: reliable only if every
publisher offers reliable, transient-local only if every publisher offers it, so the
subscription matches all of them. `RecorderSettings` turns the node's parameters into
`BagWriterOptions`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.errors import AnalysisError
from fsm_bag.definitions import lookup_type
from fsm_bag.errors import BagError
from fsm_bag.metadata import MISSING_PREFIX
from fsm_bag.stored_qos import Durability, QosProfile, Reliability
from fsm_bag.writer import BagWriter, BagWriterOptions, Compression

OK: Final = 0
WARN: Final = 1
ERROR: Final = 2

_COMPRESSIONS: Final = ('zstd', 'lz4', 'none')


@dataclass(frozen=True, kw_only=True)
class RecorderSettings:
    """What the analysis node's recording parameters say (0 disables a limit)."""

    output: str = ''
    compression: str = 'zstd'
    max_file_size: int = 0
    max_file_duration_s: float = 0.0
    flush_interval_s: float = 1.0
    fsync: bool = True
    chunk_size: int = 1 << 20
    custom_data: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSIONS:
            msg = f'compression must be one of {", ".join(_COMPRESSIONS)}, got {self.compression!r}'
            raise AnalysisError(msg)
        if self.max_file_size < 0:
            msg = f'max_file_size must be >= 0 (0: no limit), got {self.max_file_size}'
            raise AnalysisError(msg)
        for name in ('max_file_duration_s', 'flush_interval_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                msg = f'{name} must be >= 0 (0: off), got {value}'
                raise AnalysisError(msg)

    @property
    def enabled(self) -> bool:
        """An output directory was given."""
        return bool(self.output)

    def writer_options(self) -> BagWriterOptions:
        """The BagWriter options (BagError on an invalid combination)."""
        compression: Compression = self.compression  # type: ignore[assignment]
        return BagWriterOptions(
            compression=compression,
            chunk_size=self.chunk_size,
            max_file_size=self.max_file_size or None,
            max_file_duration_s=self.max_file_duration_s or None,
            flush_interval_s=self.flush_interval_s or None,
            fsync=self.fsync,
            custom_data=dict(self.custom_data),
        )


def subscription_policy(offered: Sequence[QosProfile]) -> tuple[Reliability, Durability]:
    """Reliability and durability a recorder must request to match every publisher.

    As `ros2 bag record`: reliable if all offer reliable, transient-local if all offer it.
    Without publishers: reliable, volatile.
    """
    if not offered:
        return Reliability.RELIABLE, Durability.VOLATILE
    reliable = all(p.reliability == Reliability.RELIABLE for p in offered)
    latched = all(p.durability == Durability.TRANSIENT_LOCAL for p in offered)
    return (
        Reliability.RELIABLE if reliable else Reliability.BEST_EFFORT,
        Durability.TRANSIENT_LOCAL if latched else Durability.VOLATILE,
    )


def compatible(
    request: tuple[Reliability, Durability], offered: Iterable[QosProfile]
) -> list[QosProfile]:
    """The offered profiles a subscription requesting `request` would NOT match."""
    reliability, durability = request
    bad = []
    for p in offered:
        if (reliability == Reliability.RELIABLE and p.reliability == Reliability.BEST_EFFORT) or (
            durability == Durability.TRANSIENT_LOCAL and p.durability == Durability.VOLATILE
        ):
            bad.append(p)
    return bad


def stamped_definition(definition: str) -> bool:
    """The message definition starts with a `std_msgs/Header header` field."""
    for line in definition.splitlines():
        text = line.split('#', 1)[0].strip()
        if text:
            return text.split()[:2] in (['std_msgs/Header', 'header'], ['Header', 'header'])
    return False


def is_stamped(msgtype: str) -> bool:
    """A Jazzy type whose first field is a std_msgs/Header (False if unknown)."""
    try:
        return stamped_definition(lookup_type(msgtype).definition)
    except BagError:
        return False


def missing_at_ends(stream: GapCounter, reference: GapCounter) -> tuple[int, int]:
    """Samples of `stream` missing before its first and after its last stamp, judged against
    `reference` (the plant's `measured`, every sample of the run) when both run at the same
    period: a gap counter only sees what lies between the stamps it received. The plant's
    final state has no command, so one sample at the end is not counted."""
    p, q = stream.period, reference.period
    s0, s1, r0, r1 = stream.first, stream.last, reference.first, reference.last
    if not p or not q or abs(p / q - 1) > 0.01:
        return 0, 0
    if s0 is None or s1 is None or r0 is None or r1 is None:
        return 0, 0
    return max(0, round((s0 - r0) / q)), max(0, round((r1 - s1) / q) - 1)


class GapCounter:
    """Samples missing from a periodic stamped stream, inferred from its header stamps.

    The period is the median interval of the stamps seen; the count is the balance of
    round(interval / period) - 1 over every interval so far, so a late sample followed by an
    early one (timer jitter) cancels out, and `missing` = max(0, balance). Repeated stamps
    (lock-step re-sends) are not samples; a jump of more than `max_gap_ns`, or backwards (a
    restarted source, another clock such as the controller's watchdog command) is skipped.
    """

    def __init__(self, *, max_gap_ns: int = 1_000_000_000, min_intervals: int = 8) -> None:
        self.max_gap_ns = max_gap_ns
        self.min_intervals = min_intervals
        self.period: float | None = None
        self.first: int | None = None
        self.last: int | None = None
        self.balance = 0

    @property
    def missing(self) -> int:
        """Samples missing so far."""
        return max(0, self.balance)

    def add(self, stamps: NDArray[np.int64]) -> int:
        """Take the stamps of a batch (arrival order); returns `missing`."""
        if stamps.size == 0:
            return self.missing
        s = np.asarray(stamps, dtype=np.int64)
        if self.first is None:
            self.first = int(s[0])
        if self.last is not None:
            s = np.concatenate([np.array([self.last], dtype=np.int64), s])
        steps = np.diff(s)
        ok = (steps > 0) & (steps <= self.max_gap_ns)
        if np.count_nonzero(ok) >= self.min_intervals:
            self.period = float(np.median(steps[ok]))
        if self.period:
            self.balance += int((np.rint(steps[ok] / self.period) - 1).sum())
        # the newest stamp of the stream, unless it jumped back within the window (old data)
        newest = int(s[-1])
        if self.last is None or newest >= self.last or newest < self.last - self.max_gap_ns:
            self.last = newest
        return self.missing


@dataclass
class TopicCounters:
    """Per-topic bookkeeping."""

    name: str
    msgtype: str = ''
    messages: int = 0
    bytes: int = 0
    lost: int = 0
    write_errors: int = 0
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    in_bag: bool = False


class Recorder:
    """Writes what the raw subscriptions deliver into a bag (see module docstring)."""

    def __init__(self, settings: RecorderSettings) -> None:
        if not settings.enabled:
            msg = 'the recorder needs an output directory'
            raise AnalysisError(msg)
        self.settings = settings
        self.path = Path(settings.output)
        self.writer = BagWriter(self.path, options=settings.writer_options())
        self.topics: dict[str, TopicCounters] = {}
        self.failure: str | None = None
        self._durable_seen = 0
        self._durable_at = time.monotonic()
        self._opened_at = self._durable_at
        self._size_cache = (0.0, 0)

    # -- topics and messages --------------------------------------------------------------------

    def counters(self, name: str) -> TopicCounters:
        """The counters of a topic (created on first use)."""
        entry = self.topics.get(name)
        if entry is None:
            entry = self.topics[name] = TopicCounters(name=name)
        return entry

    def add_topic(self, name: str, msgtype: str, offered: Sequence[QosProfile]) -> None:
        """Register a topic in the bag (BagError if its type is unknown to the typestore)."""
        entry = self.counters(name)
        if entry.in_bag:
            return
        self.writer.add_topic(name, msgtype, qos=tuple(offered))
        entry.msgtype = msgtype
        entry.in_bag = True

    def write(self, name: str, log_time_ns: int, data: bytes) -> bool:
        """Write one message; False (counted, never raised) if the bag cannot take it."""
        entry = self.topics[name]
        if self.failure is not None:
            entry.write_errors += 1
            return False
        try:
            self.writer.write(name, log_time_ns, data)
        except BagError as exc:
            self.failure = str(exc)
            entry.write_errors += 1
            return False
        entry.messages += 1
        entry.bytes += len(data)
        if entry.first_log_ns is None:
            entry.first_log_ns = log_time_ns
        entry.last_log_ns = log_time_ns
        return True

    def lost(self, name: str, count: int) -> None:
        """Samples lost on a topic (adds)."""
        self.counters(name).lost += int(count)

    def set_missing(self, name: str, count: int) -> None:
        """Samples missing on a topic so far (from its stamps, `GapCounter`)."""
        self.counters(name).lost = int(count)

    # -- state ----------------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        """Messages written."""
        return sum(t.messages for t in self.topics.values())

    @property
    def durable_count(self) -> int:
        """Messages known to be on disk (survive a SIGKILL)."""
        return self.writer.durable_message_count

    @property
    def dropped(self) -> int:
        """Messages missing (inferred from stamps) or refused by the bag."""
        return sum(t.lost + t.write_errors for t in self.topics.values())

    def bag_size(self, *, max_age_s: float = 0.5) -> int:
        """Bytes of the bag's files on disk (cached for `max_age_s`)."""
        now = time.monotonic()
        stamp, size = self._size_cache
        if now - stamp < max_age_s:
            return size
        total = 0
        for file in self.writer.files:
            try:
                total += file.stat().st_size
            except OSError:
                continue
        self._size_cache = (now, total)
        return total

    def flush_age(self, now: float | None = None) -> float:
        """Seconds since the durable message count last moved (0 when all are on disk)."""
        t = time.monotonic() if now is None else now
        durable = self.writer.durable_message_count
        if durable != self._durable_seen:
            self._durable_seen = durable
            self._durable_at = t
        if durable >= self.writer.message_count:
            return 0.0
        return t - self._durable_at

    def health(self) -> tuple[int, str, dict[str, Any]]:
        """Level, message and values for `/diagnostics`."""
        age = self.flush_age()
        values: dict[str, Any] = {
            'output': str(self.path),
            'messages': self.message_count,
            'dropped': self.dropped,
            'bag_size_bytes': self.bag_size(),
            'files': len(self.writer.files),
            'flush_age_s': age,
            'unflushed_messages': self.writer.message_count - self.writer.durable_message_count,
        }
        for name, t in sorted(self.topics.items()):
            values[f'{name} messages'] = t.messages
            values[f'{name} dropped'] = t.lost + t.write_errors
        if self.failure is not None:
            return ERROR, f'recording failed: {self.failure}', values
        interval = self.settings.flush_interval_s
        if interval and age > 3 * interval + 1.0:
            return WARN, f'no flush for {age:.1f} s', values
        if self.dropped:
            return WARN, f'recording, {self.dropped} messages dropped', values
        return OK, f'recording {self.message_count} messages', values

    def summary(self) -> str:
        """One line per topic, for the log at close."""
        lines = [
            f'{self.path}: {self.message_count} messages, {self.bag_size(max_age_s=0):,} bytes'
        ]
        for name, t in sorted(self.topics.items()):
            extra = f', {t.lost} missing' if t.lost else ''
            extra += f', {t.write_errors} not written' if t.write_errors else ''
            lines.append(f'  {name}: {t.messages}{extra}')
        return '\n'.join(lines)

    def close(self) -> None:
        """Finish the bag (summary, footer, metadata.yaml with the losses). Idempotent."""
        if not self.writer.closed and self.failure is None:
            self.writer.update_custom_data(
                {
                    MISSING_PREFIX + name: str(t.lost + t.write_errors)
                    for name, t in self.topics.items()
                    if t.in_bag
                }
            )
        self.writer.close()
