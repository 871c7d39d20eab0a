"""The start-up and stop protocol that keeps every sample of a lock-step run.

DDS discovery is two-sided and, under load, slow: a reader can see a writer a second before
the writer has matched the reader, and what a writer publishes before it matched a reader is
lost to that reader unless the writer keeps it (the streams are transient-local for that, see
`fsm_msgs_py.qos`). The nodes therefore follow one protocol, kept here:

- at start, the plant publishes sample 0 only once the graph it needs has looked complete
  for `SETTLE_S` (`Settle`, `graph_complete`);
- the recorder subscribes its gate topic (`measured`) last, once every other subscription
  has matched what the graph shows and the graph held still (`Gate`); the plant waits for
  that subscriber, so the recorder hears every topic from sample 0;
- the controller builds `controller/state` as soon as the graph shows a subscriber
  (`listened`), so a writer's history holds the states of a reader not yet matched;
- while a lock-step run goes, the plant and the controller wait for their reliable readers
  every `PACE_EVERY` samples (`Pacer`): a reader that keeps a KEEP_ALL history (the recorder,
  a test listener) stops acknowledging when its cache is full, so the loop slows to the
  slowest reader instead of letting a writer's history wrap and that reader lose samples;
- at stop, every node waits for its reliable readers to acknowledge what it published
  (`wait_for_acks`), so destroying a writer does not drop what a slow reader has not taken.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher

#: How long the graph must look complete before the plant starts [s].
SETTLE_S: Final = 0.25
#: How long the graph must hold still before the recorder's gate opens [s].
GATE_STABLE_S: Final = 0.5
#: On shutdown, how long a node waits in all for its reliable readers to acknowledge what it
#: published: a recorder that lags keeps the samples still queued at the writer, and
#: destroying the writer would drop them. A node may set its own `ack_wait_s`;
#: `FSM_ACK_WAIT_S` in the environment overrides both (fsm-demo, whose stop has time, lets a
#: recorder that fell behind take everything).
ACK_WAIT_S: Final = 0.2
#: Longest a leaving node waits for its writers to match the readers the graph shows (late
#: matches were measured at up to 1.5 s under load).
MATCH_WAIT_S: Final = 3.0
#: Lock-step writers wait for their readers' acknowledgements every this many samples, which
#: keeps at most that many unacknowledged in a writer's history (`STREAM_DEPTH`, 10 000) however
#: full a KEEP_ALL reader's cache is (Fast DDS holds 5000 unread samples, then withholds its
#: acknowledgements; measured here). Each wait lasts about a heartbeat period (20 ms with the
#: suite's Fast DDS profile, fsm_runtime/fastdds.xml): about 1 % of a 2000-sample/s run.
PACE_EVERY: Final = 2500
#: A reader that has not acknowledged for this long is logged as slow ...
PACE_WARN_S: Final = 2.0
#: ... and after this long given up on, counted: a dead reader that discovery has not dropped
#: yet must not hold the loop for ever.
PACE_GIVE_UP_S: Final = 30.0
#: While a pace wait lasts, the writer re-sends its current sample this often [s]: well inside
#: the controller's watchdog (0.2 s by default), which counts a re-sent valid sample as a live
#: plant, so a loop paused for a slow reader is not taken for a dead one (a trip resets the law
#: and a lock-step run would no longer equal the offline engine).
PACE_KEEPALIVE_S: Final = 0.05


class Settle:
    """A condition that counts only once it has held, unbroken, for `hold_s` seconds."""

    def __init__(self, hold_s: float = SETTLE_S) -> None:
        self.hold_s = hold_s
        self.since: float | None = None

    def update(self, ok: bool, now: float | None = None) -> bool:
        """Feed the condition's current value; True once it has held for `hold_s`."""
        t = time.monotonic() if now is None else now
        if not ok:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        return t - self.since >= self.hold_s


def graph_complete(
    node: Node, *, subscribers: Sequence[tuple[Publisher, int]], publishers: Sequence[str]
) -> bool:
    """Each publisher has its number of matched subscriptions, each topic a publisher."""
    if any(pub.get_subscription_count() < n for pub, n in subscribers):
        return False
    return all(node.count_publishers(topic) >= 1 for topic in publishers)


def listened(node: Node, publisher: Publisher, topic: str) -> bool:
    """Someone subscribes `topic`: matched at the writer, or only shown by the graph yet."""
    return publisher.get_subscription_count() > 0 or node.count_subscribers(topic) > 0


@dataclass(frozen=True, kw_only=True)
class Stream:
    """What the gate knows of one of the recorder's other subscriptions."""

    name: str
    #: Publishers the graph shows.
    publishers: int
    #: Publishers the subscription has matched.
    matched: int
    #: A latched topic whose sample has not arrived yet (its writer does not know us yet).
    latched_unseen: bool = False
    #: Publishers the recorder was told to expect (`gate_publishers`) whether the graph
    #: shows them yet or not: under load a publisher can be invisible for seconds.
    expected: int = 0

    @property
    def wanted(self) -> int:
        """Publishers to match before the gate opens."""
        return max(self.publishers, self.expected)


@dataclass(frozen=True, kw_only=True)
class GateDecision:
    """Open the gate now? `pending` names the streams not matched when it opens anyway."""

    open: bool
    pending: tuple[str, ...] = ()


class Gate:
    """When the recorder subscribes its gate topic (see the module docstring).

    The gate waits for a publisher of the gate topic itself (the plant), then for the graph
    to hold still for `stable_s` with every other subscription matched to the publishers it
    shows (and to the ones it was told to expect) and every latched topic delivered, at most `timeout_s` after that first publisher
    appeared. Matched at the reader does not mean matched at the writer: the latched
    `controller/mode` arriving shows that writer knows us; other writers may match later
    still (seen under load), and their transient-local history covers that.
    """

    def __init__(self, *, timeout_s: float, stable_s: float = GATE_STABLE_S) -> None:
        self.timeout_s = timeout_s
        self.stable_s = stable_s
        self.seen_at: float | None = None
        self._signature: tuple[int, ...] = ()
        self._stable_since = time.monotonic()

    def check(
        self, gate_publishers: int, others: Sequence[Stream], now: float | None = None
    ) -> GateDecision:
        """The decision for the graph as it is now."""
        t = time.monotonic() if now is None else now
        if gate_publishers == 0:
            self.seen_at = None
            return GateDecision(open=False)
        if self.seen_at is None:
            self.seen_at = t
        signature = (gate_publishers, *(s.publishers for s in others))
        if signature != self._signature:
            self._signature = signature
            self._stable_since = t
        pending = tuple(s.name for s in others if s.wanted > s.matched)
        pending += tuple(s.name for s in others if s.wanted > 0 and s.latched_unseen)
        settled = not pending and t - self._stable_since >= self.stable_s
        if not settled and t - self.seen_at < self.timeout_s:
            return GateDecision(open=False)
        return GateDecision(open=True, pending=pending)


class Pacer:
    """Makes a lock-step writer wait for its slowest reliable reader (see the module doc)."""

    def __init__(
        self,
        node: Node,
        publishers: Sequence[Publisher],
        *,
        every: int = PACE_EVERY,
        give_up_s: float = PACE_GIVE_UP_S,
        keepalive: Callable[[], None] | None = None,
        keepalive_s: float = PACE_KEEPALIVE_S,
    ) -> None:
        self.node = node
        self.publishers = list(publishers)
        self.every = every
        self.give_up_s = give_up_s
        #: Called every `keepalive_s` while a wait lasts: the plant re-sends its sample, so
        #: the controller's watchdog sees a paused loop, not a dead plant.
        self.keepalive = keepalive
        self.keepalive_s = keepalive_s
        self.samples = 0
        self.waits = 0
        self.waited_s = 0.0
        self.longest_s = 0.0
        self.gave_up = 0

    def tick(self) -> None:
        """One sample published; every `every` samples, wait for the readers."""
        self.samples += 1
        if self.samples % self.every == 0:
            self.wait()

    def wait(self) -> float:
        """Block until every reliable reader has acknowledged everything; seconds waited."""
        t0 = time.monotonic()
        alive_at = t0 + self.keepalive_s
        warned = False
        chunk = Duration(nanoseconds=round(min(0.25, self.keepalive_s) * 1e9))
        for pub in self.publishers:
            while not pub.wait_for_all_acked(chunk):
                now = time.monotonic()
                waited = now - t0
                if self.keepalive is not None and now >= alive_at:
                    self.keepalive()
                    alive_at = now + self.keepalive_s
                if pub.get_subscription_count() == 0:
                    break
                if waited >= self.give_up_s:
                    self.gave_up += 1
                    self.node.get_logger().error(
                        f'{pub.topic_name}: a reader has acknowledged nothing for {waited:.0f} s; '
                        'going on without it (it may lose samples)'
                    )
                    break
                if not warned and waited >= PACE_WARN_S:
                    warned = True
                    self.node.get_logger().warning(
                        f'{pub.topic_name}: waiting for a slow reader ({waited:.1f} s)'
                    )
        waited = time.monotonic() - t0
        self.waits += 1
        self.waited_s += waited
        self.longest_s = max(self.longest_s, waited)
        return waited

    def summary(self) -> dict[str, float]:
        """Values for /diagnostics."""
        return {
            'pace_waits': self.waits,
            'pace_wait_total_s': self.waited_s,
            'pace_wait_max_s': self.longest_s,
            'pace_gave_up': self.gave_up,
        }


def ack_wait_s(node: Node) -> float:
    """The shutdown ack wait of `node` (see `ACK_WAIT_S`)."""
    text = os.environ.get('FSM_ACK_WAIT_S', '')
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if math.isfinite(value) and value >= 0:
        return value
    return float(getattr(node, 'ack_wait_s', ACK_WAIT_S))


def wait_for_acks(node: Node, budget_s: float) -> None:
    """Wait up to `budget_s` in all for every publisher's reliable readers to acknowledge.

    First until each writer has matched every reader the graph shows: a writer that matches
    a reader late (discovery is two-sided) hands its transient-local history over only then,
    and a writer destroyed before that never delivers it (seen: a 1-s run whose recorder got
    no command at all).
    """
    deadline = time.monotonic() + budget_s
    # at most MATCH_WAIT_S of it: a reader whose QoS can never match must not hold the stop
    matched_by = min(deadline, time.monotonic() + MATCH_WAIT_S)
    with contextlib.suppress(Exception):  # best effort: a dead context is no reason to fail
        pubs = list(node.publishers)
        while time.monotonic() < matched_by and any(
            p.get_subscription_count() < node.count_subscribers(p.topic_name) for p in pubs
        ):
            time.sleep(0.01)
    for pub in list(node.publishers):
        t0 = time.monotonic()
        warned = False
        with contextlib.suppress(Exception):
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if pub.wait_for_all_acked(Duration(nanoseconds=int(min(left, 1.0) * 1e9))):
                    break
                if not warned and time.monotonic() - t0 >= PACE_WARN_S:
                    # says which reader holds the stop (a stopped or stuck subscriber)
                    warned = True
                    node.get_logger().warning(
                        f'{pub.topic_name}: waiting for {pub.get_subscription_count()} '
                        f'reader(s) to acknowledge before leaving (up to {left:.0f} s more)'
                    )
        if deadline - time.monotonic() <= 0:
            return


__all__ = [
    'ACK_WAIT_S',
    'GATE_STABLE_S',
    'PACE_EVERY',
    'SETTLE_S',
    'Gate',
    'GateDecision',
    'Pacer',
    'Settle',
    'Stream',
    'ack_wait_s',
    'graph_complete',
    'listened',
    'wait_for_acks',
]
