"""`fsm-replay`: republish a recorded bag with its recorded timing.

    fsm-replay BAG [--rate R] [--topics T ...] [--clock [HZ]] [--loop] [--namespace NS]
               [--follow-clock [LEAD_S]] [--wait-for-subscribers N] [--wait-timeout S]
               [--delay S] [--quiet] [--ros-args ...]

Each selected topic (default: all but /parameter_events, /rosout, /diagnostics and the
analysis outputs) is republished as the recorded CDR bytes, untouched, with the QoS its
publishers offered when recorded (reliable / transient-local as recorded, deep history).
Timing: the messages' log-time spacing divided by `--rate` (1: as recorded; 0: as fast as
possible -- a subscriber slower than that may lose what overflows its history). `--clock [HZ]` publishes /clock from the bag time
(every 1/HZ of bag time, default 100 Hz), so nodes with use_sim_time:=true (the analysis
node re-analysing a run) follow the recording's time. `--follow-clock [LEAD_S]` instead paces
by an external /clock (a lock-step plant): a message goes out when its header stamp is
within LEAD_S of that clock, so a recorded `base_accel` can drive a new lock-step run.
`--loop` repeats, shifting the bag time and the header stamps of each pass forward.

Exit status 0 at the end or on SIGINT/SIGTERM; 1 on a bad bag (one line on stderr); 2 on
usage errors.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg

from fsm_analysis.errors import AnalysisError
from fsm_analysis.player import ClockTicker, Pacer, ReplayTopic, messages, select_topics
from fsm_bag import BagError, BagReader, open_bag
from fsm_bag.stored_qos import QosProfile as BagQos
from fsm_bag.stored_qos import Reliability
from fsm_msgs_py import convert, topics
from fsm_msgs_py.errors import ContractError
from fsm_runtime import qos_profiles, spin
from fsm_runtime.diagnostics import ERROR, OK, Diagnostics

PROG = 'fsm-replay'


@dataclass(frozen=True, kw_only=True)
class ReplayOptions:
    """What the command line asked for."""

    rate: float = 1.0
    clock_hz: float = 0.0
    loop: bool = False
    follow_clock_s: float | None = None
    wait_for_subscribers: int = 0
    wait_timeout_s: float = 10.0
    delay_s: float = 0.5
    quiet: bool = False


def _rclpy_qos(profile: BagQos) -> QoSProfile:
    best_effort = profile.reliability == Reliability.BEST_EFFORT
    return qos_profiles.requested(
        'best_effort' if best_effort else 'reliable',
        'transient_local' if profile.durability == 'transient_local' else 'volatile',
        depth=max(1, profile.depth),
    )


class ReplayNode(Node):
    """Publishes a bag from a worker thread; `finished` is set at the end."""

    def __init__(
        self, bag: BagReader, selected: Sequence[ReplayTopic], options: ReplayOptions
    ) -> None:
        super().__init__('replay', namespace=topics.DEFAULT_NAMESPACE.strip('/'))
        self.bag = bag
        self.selected = list(selected)
        self.options = options
        self.pubs = {
            t.name: self.create_publisher(
                convert.message_class(t.msgtype), t.name, _rclpy_qos(t.qos)
            )
            for t in self.selected
        }
        self.reliable = [
            self.pubs[t.name] for t in self.selected if t.qos.reliability == Reliability.RELIABLE
        ]
        self.clock_pub = (
            self.create_publisher(
                ClockMsg, topics.CLOCK.name, qos_profiles.publisher_qos(topics.CLOCK)
            )
            if options.clock_hz > 0
            else None
        )
        self.cv = threading.Condition()
        self.external_clock: int | None = None
        if options.follow_clock_s is not None:
            self.create_subscription(
                ClockMsg,
                topics.CLOCK.name,
                self._on_clock,
                qos_profiles.subscriber_qos(topics.CLOCK),
            )
        self.finished = threading.Event()
        self.stop = threading.Event()
        self.error: str | None = None
        self.published: dict[str, int] = dict.fromkeys(self.pubs, 0)
        self.loops = 0
        self.max_late_s = 0.0
        self.t_start: float | None = None
        self.t_end: float | None = None
        self.diag = Diagnostics(
            self, name=self.get_fully_qualified_name(), collect=self._diagnostics
        )
        self.thread = threading.Thread(target=self._run, name='fsm-replay', daemon=True)
        self.thread.start()
        self.get_logger().info(
            f'replaying {sum(t.count for t in self.selected)} messages of {len(self.selected)} topics '
            f'from {bag.path} at rate {options.rate:g}'
            + (f', /clock at {options.clock_hz:g} Hz of bag time' if self.clock_pub else '')
            + (
                f', following /clock (lead {options.follow_clock_s:g} s)'
                if options.follow_clock_s is not None
                else ''
            )
            + (', looping' if options.loop else '')
        )

    # -- worker -------------------------------------------------------------------------------

    def _on_clock(self, msg: ClockMsg) -> None:
        with self.cv:
            self.external_clock = convert.time_to_ns(msg.clock)
            self.cv.notify_all()

    def _wait_start(self) -> None:
        opts = self.options
        if opts.wait_for_subscribers > 0:
            deadline = time.monotonic() + opts.wait_timeout_s
            while not self.stop.is_set():
                short = [
                    n
                    for n, p in self.pubs.items()
                    if p.get_subscription_count() < opts.wait_for_subscribers
                ]
                if not short:
                    return
                if time.monotonic() >= deadline:
                    self.get_logger().warning(
                        f'no subscriber after {opts.wait_timeout_s:g} s on {", ".join(short)}; starting anyway'
                    )
                    return
                self.stop.wait(0.02)
        elif opts.delay_s > 0:
            self.stop.wait(opts.delay_s)  # let running subscribers match the new publishers

    def _wait_clock(self, key_ns: int) -> bool:
        lead = round((self.options.follow_clock_s or 0.0) * 1e9)
        with self.cv:
            while not self.stop.is_set():
                if self.external_clock is not None and key_ns <= self.external_clock + lead:
                    return True
                self.cv.wait(0.05)
        return False

    def _run(self) -> None:
        opts = self.options
        try:
            t0 = time.monotonic()
            self._wait_start()
            if self.stop.is_set():
                return
            subs = {n: p.get_subscription_count() for n, p in self.pubs.items()}
            self.get_logger().info(
                f'publishing after {time.monotonic() - t0:.2f} s; subscribers: '
                + ', '.join(f'{n} {c}' for n, c in subs.items())
            )
            pacer: Pacer | None = None
            ticker = ClockTicker(round(1e9 / opts.clock_hz)) if self.clock_pub is not None else None
            last_bag = None
            self.t_start = time.monotonic()
            for item in messages(self.bag, self.selected, loop=opts.loop):
                if self.stop.is_set():
                    break
                if item.loop != self.loops:
                    self.get_logger().info(f'loop pass {item.loop + 1} starts')
                self.loops = item.loop
                if opts.follow_clock_s is not None:
                    if not self._wait_clock(item.key_ns):
                        break
                else:
                    if pacer is None:
                        pacer = Pacer(opts.rate, item.bag_time_ns, time.monotonic())
                    delay = pacer.due(item.bag_time_ns) - time.monotonic()
                    if delay > 0.001 and self.stop.wait(delay):
                        break
                    if opts.rate > 0:
                        self.max_late_s = max(self.max_late_s, -delay)
                if (
                    ticker is not None
                    and self.clock_pub is not None
                    and ticker.tick(item.bag_time_ns)
                ):
                    self.clock_pub.publish(convert.clock_msg(item.bag_time_ns))
                self.pubs[item.topic].publish(item.data)
                self.published[item.topic] += 1
                last_bag = item.bag_time_ns
            if self.clock_pub is not None and last_bag is not None:
                self.clock_pub.publish(convert.clock_msg(last_bag))
            self._wait_acked(5.0)
        except Exception as exc:
            self.error = (
                f'{type(exc).__name__}: {exc}'
                if not isinstance(exc, AnalysisError | BagError | ContractError)
                else str(exc)
            )
        finally:
            self.t_end = time.monotonic()
            self.finished.set()

    def _wait_acked(self, timeout_s: float) -> None:
        for pub in self.reliable:
            if self.stop.is_set():
                return
            pub.wait_for_all_acked(Duration(seconds=timeout_s))

    # -- state --------------------------------------------------------------------------------

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        total = sum(self.published.values())
        values: dict[str, Any] = {
            'bag': str(self.bag.path),
            'published': total,
            'loops': self.loops,
            'max_late_ms': self.max_late_s * 1e3,
            **{f'{name} published': n for name, n in self.published.items()},
        }
        if self.error:
            return ERROR, f'replay failed: {self.error}', values
        return OK, 'finished' if self.finished.is_set() else 'replaying', values

    def summary(self) -> str:
        """What was published."""
        total = sum(self.published.values())
        wall = (self.t_end or time.monotonic()) - (self.t_start or time.monotonic())
        rate = f', {total / wall:,.0f} messages/s' if wall > 0 else ''
        per = ', '.join(f'{name} {n}' for name, n in self.published.items())
        return f'replayed {total} messages in {wall:.2f} s{rate}: {per}'

    def close(self) -> None:
        """Stop the worker (SIGINT/SIGTERM or the end)."""
        self.stop.set()
        with self.cv:
            self.cv.notify_all()
        self.thread.join(timeout=10.0)
        if not self.options.quiet:
            self.get_logger().info(self.summary())


# -- command line -----------------------------------------------------------------------------


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise _UsageError(message)


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        msg = f'not a number: {text!r}'
        raise argparse.ArgumentTypeError(msg) from None


def _nonneg(text: str) -> float:
    value = _number(text)
    if not value >= 0:
        msg = f'must be >= 0, got {text}'
        raise argparse.ArgumentTypeError(msg)
    return value


def _positive(text: str) -> float:
    value = _number(text)
    if not value > 0:
        msg = f'must be > 0, got {text}'
        raise argparse.ArgumentTypeError(msg)
    return value


def build_parser() -> _Parser:
    """Command-line interface."""
    p = _Parser(prog=PROG, description='Republish a recorded bag with its recorded timing.')
    p.add_argument('bag', metavar='BAG', help='bag directory or .mcap file')
    p.add_argument(
        '--rate',
        type=_nonneg,
        default=1.0,
        help='speed factor (default 1; 0: as fast as possible)',
    )
    p.add_argument(
        '--topics',
        nargs='+',
        metavar='T',
        help='topics to replay (relative names under --namespace)',
    )
    p.add_argument(
        '--clock',
        nargs='?',
        type=_positive,
        const=100.0,
        default=0.0,
        metavar='HZ',
        help='publish /clock from the bag time, HZ per second of bag time (default 100)',
    )
    p.add_argument(
        '--follow-clock',
        nargs='?',
        type=_nonneg,
        const=0.05,
        default=None,
        metavar='LEAD_S',
        help='pace by an external /clock: publish stamps up to LEAD_S ahead of it (default 0.05)',
    )
    p.add_argument('--loop', action='store_true', help='repeat, time shifted forward each pass')
    p.add_argument(
        '--namespace',
        default=topics.DEFAULT_NAMESPACE,
        help='namespace of relative --topics (default /fsm)',
    )
    p.add_argument(
        '--wait-for-subscribers',
        type=int,
        default=0,
        metavar='N',
        help='start when every replayed topic has N subscribers',
    )
    p.add_argument(
        '--wait-timeout',
        type=_nonneg,
        default=10.0,
        metavar='S',
        help='give up waiting for subscribers after S (then start)',
    )
    p.add_argument(
        '--delay',
        type=_nonneg,
        default=0.5,
        metavar='S',
        help='without --wait-for-subscribers: wait S before the first message (default 0.5)',
    )
    p.add_argument('--quiet', action='store_true', help='no summary at the end')
    return p


def _error(message: str) -> None:
    text = ' '.join(str(message).split())
    print(f'{PROG}: error: {text}', file=sys.stderr)


def main(args: list[str] | None = None) -> int:
    """Entry point (`fsm-replay`)."""
    argv = list(sys.argv if args is None else [PROG, *args])
    ros_args: list[str] = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i:]
    try:
        ns = build_parser().parse_args(argv[1:])
        if ns.clock and ns.follow_clock is not None:
            msg = '--clock and --follow-clock exclude each other (who owns /clock?)'
            raise _UsageError(msg)
        if ns.wait_for_subscribers < 0:
            msg = '--wait-for-subscribers must be >= 0'
            raise _UsageError(msg)
        options = ReplayOptions(
            rate=ns.rate,
            clock_hz=ns.clock,
            loop=ns.loop,
            follow_clock_s=ns.follow_clock,
            wait_for_subscribers=ns.wait_for_subscribers,
            wait_timeout_s=ns.wait_timeout,
            delay_s=ns.delay,
            quiet=ns.quiet,
        )
        if not os.path.exists(ns.bag):
            msg = f'no such bag: {ns.bag}'
            raise AnalysisError(msg)
        bag = open_bag(ns.bag)
        namespace = '/' + ns.namespace.strip('/') if ns.namespace.strip('/') else ''
        selected = select_topics(bag, ns.topics, namespace=namespace, clock=ns.clock > 0)
        for t in selected:
            convert.message_class(t.msgtype)  # every type must be importable before we start
    except _UsageError as exc:
        _error(f'{exc} (see {PROG} --help)')
        return 2
    except (AnalysisError, BagError, ContractError) as exc:
        _error(str(exc))
        return 1
    except Exception as exc:
        if os.environ.get('FSM_DEBUG'):
            raise
        _error(f'{type(exc).__name__}: {exc}')
        return 1
    holder: list[ReplayNode] = []

    def factory() -> ReplayNode:
        node = ReplayNode(bag, selected, options)
        holder.append(node)
        return node

    code = spin.run(factory, [argv[0], *ros_args])
    if holder and holder[0].error:
        _error(f'replay failed: {holder[0].error}')
        return 1
    return code


if __name__ == '__main__':
    raise SystemExit(main())
