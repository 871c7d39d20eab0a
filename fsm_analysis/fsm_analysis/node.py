"""Analysis node `analysis`: records the suite's topics into a rosbag2 bag and analyzes live.

Recording (`output` set): raw subscriptions hand the CDR bytes straight to a `BagWriter`
(MCAP, zstd chunks, metadata version 9). Topics of the contract are subscribed at start-up
with their lossless QoS (reliable, a deep history, transient-local for the streams and
`controller/mode`, as their publishers offer: see `fsm_msgs_py.qos`); any other name in `topics` is subscribed when the graph shows it (polled
every `discovery_period_s`), with the QoS its publishers offer (as `ros2 bag record`: reliable
/ transient-local only if every publisher offers it). Each topic enters the bag with its
first message, with the QoS profiles its publishers offered then. Log time = the node's clock
at reception: under lock-step the launcher sets use_sim_time:=true, so bag time is simulated
time (0 until the first /clock arrives); otherwise the system clock. SIGINT/SIGTERM drain
what is in flight and close the bag completely; after a SIGKILL at most the last
`flush_interval_s` is lost (`fsm-bag recover` rebuilds the index).

Gate: `measured` (`gate_topic`) is subscribed last: once it has a publisher and every other
subscription has matched the publishers the graph shows and those `gate_publishers` names, the graph unchanged for 0.5 s (at
most `gate_timeout_s` after that publisher appeared). A lock-step plant started with
wait_for_subscribers:=2 waits for that subscription, so the recorder hears every topic from
sample 0. Losses of the contract's per-sample streams are inferred
from their header stamps (`fsm_analysis.recorder.GapCounter`): no `message_lost` QoS event,
which deadlocks rclpy's EventsExecutor under heavy loss.

Live analysis (`analysis` true): the error e = reference - measured per axis over the last
`window_s` (rolling MAX / MEAN / RMS) and a Welch ASD over the last `asd_window_s`, published
`publish_rate_hz` times a second on `analysis/error_stats` and `analysis/error_asd`
(std_msgs/Float64MultiArray, 2-D, see fsm_msgs_py.topics) and logged every `log_period_s`.
Diagnostics: messages and missing samples per topic, bag size, flush age, live RMS.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from std_msgs.msg import Float64MultiArray

from fsm_analysis.errors import AnalysisError
from fsm_analysis.live import (
    ASD_LABELS,
    STATS_LABELS,
    LiveErrorAnalysis,
    asd_peak,
    format_stats,
)
from fsm_analysis.parameters import NODE_SPECS, live_settings, recorder_settings
from fsm_analysis.recorder import (
    GapCounter,
    Recorder,
    compatible,
    is_stamped,
    missing_at_ends,
    subscription_policy,
)
from fsm_bag.errors import BagError
from fsm_bag.stored_qos import Durability, QosProfile, Reliability, qos_from_rclpy
from fsm_msgs_py import convert, topics
from fsm_msgs_py.cdr import header_stamps
from fsm_msgs_py.qos import STREAM_DEPTH, publisher_policy
from fsm_runtime import declare, lossless, qos_profiles, spin
from fsm_runtime.diagnostics import OK, Diagnostics


@dataclass
class _Watch:
    """One topic the node wants: type (None until the graph shows it) and subscription."""

    name: str
    msgtype: str | None
    record: bool
    live: list[bytes] | None
    contract: bool
    request: tuple[Reliability, Durability] | None = None
    sub: Subscription | None = None
    publishers: int = -1
    warned: set[str] = field(default_factory=set)
    registered: bool = False
    unrecordable: bool = False
    #: Recorded stamped topic: messages since the last gap count (their stamps are read then).
    stamps: list[bytes] | None = None
    gaps: GapCounter | None = None
    #: A latched topic has delivered its sample (see _check_gate).
    seen: bool = False


def _contract_spec(name: str, namespace: str) -> topics.TopicSpec | None:
    for spec in topics.ALL_TOPICS:
        if topics.resolve(spec.name, namespace) == name:
            return spec
    return None


class AnalysisNode(Node):
    """Recorder and live error analysis."""

    def __init__(self) -> None:
        super().__init__('analysis', namespace=topics.DEFAULT_NAMESPACE.strip('/'))
        values = declare.declare(self, NODE_SPECS, checked=NODE_SPECS)
        try:
            self.settings = recorder_settings(values, recorder=self.get_fully_qualified_name())
            self.live_settings = live_settings(values)
            self.settings.writer_options()
            names = [self.resolve_topic_name(str(t)) for t in values['topics'] or []]
        except (AnalysisError, BagError, ValueError, TypeError) as exc:
            msg = f'invalid analysis parameters: {exc}'
            raise SystemExit(msg) from exc
        self.depth = int(values['history_depth'])
        self.drain_timeout = float(values['drain_timeout_s'])
        self.log_period = float(values['log_period_s'])
        self.recorder: Recorder | None = None
        if self.settings.enabled:
            try:
                self.recorder = Recorder(self.settings)
            except (AnalysisError, BagError) as exc:
                raise SystemExit(str(exc)) from exc
        self.received = 0
        self.closed = False
        ns = self.get_namespace()
        self.live: LiveErrorAnalysis | None = None
        live_topics: dict[str, list[bytes]] = {}
        self.meas_buf: list[bytes] = []
        self.ref_buf: list[bytes] = []
        if bool(values['analysis']):
            self.live = LiveErrorAnalysis(self.live_settings)
            live_topics = {
                topics.resolve(topics.MEASURED.name, ns): self.meas_buf,
                topics.resolve(topics.REFERENCE.name, ns): self.ref_buf,
            }
        self.watch: dict[str, _Watch] = {}
        record = set(names) if self.recorder is not None else set()
        for name in dict.fromkeys([*names, *live_topics]):
            spec = _contract_spec(name, ns)
            self.watch[name] = _Watch(
                name=name,
                msgtype=spec.type if spec else None,
                record=name in record,
                live=live_topics.get(name),
                contract=spec is not None,
            )
        gate = str(values['gate_topic'])
        self.gate = self.watch.get(self.resolve_topic_name(gate)) if gate else None
        self.gate_timeout = float(values['gate_timeout_s'])
        self.t_start = time.monotonic()
        self.gate_check = lossless.Gate(timeout_s=self.gate_timeout)
        self.gate_expected = {
            self.resolve_topic_name(str(t)) for t in values['gate_publishers'] or [] if str(t)
        }
        self.deferred = [
            self.watch[n]
            for n in dict.fromkeys(
                self.resolve_topic_name(str(t)) for t in values['defer_topics'] or [] if str(t)
            )
            if n in self.watch and self.watch[n] is not self.gate
        ]
        for w in self.watch.values():
            if (
                w.contract
                and (w.record or w.live is not None)
                and w is not self.gate
                and w not in self.deferred
            ):
                self._subscribe(w, self._contract_request(w))

        self.pub_stats = self.create_publisher(
            Float64MultiArray,
            topics.ERROR_STATS.name,
            qos_profiles.publisher_qos(topics.ERROR_STATS),
        )
        self.pub_asd = self.create_publisher(
            Float64MultiArray,
            topics.ERROR_SPECTRUM.name,
            qos_profiles.publisher_qos(topics.ERROR_SPECTRUM),
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(float(values['discovery_period_s']), self._discover, clock=steady)
        self.gate_timer = (
            self.create_timer(0.05, self._gate_tick, clock=steady)
            if self.gate or self.deferred
            else None
        )
        if self.live is not None:
            self.create_timer(1.0 / float(values['publish_rate_hz']), self._analyze, clock=steady)
        if self.log_period > 0:
            self.create_timer(self.log_period, self._log_status, clock=steady)
        if self.recorder is not None:
            self.create_timer(0.5, self._count_gaps, clock=steady)
        self.last_stats: Any = None
        self.diag = Diagnostics(
            self, name=self.get_fully_qualified_name(), collect=self._diagnostics
        )
        self._discover()
        what = (
            f'recording {len(record)} topics to {self.settings.output}'
            if self.recorder
            else 'not recording (output empty)'
        )
        self.get_logger().info(
            f'analysis ready: {what}; live analysis {"on" if self.live else "off"}; '
            f'log time {"simulated (use_sim_time)" if self.get_parameter("use_sim_time").value else "system clock"}'
        )

    # -- subscriptions ------------------------------------------------------------------------

    def _qos(self, request: tuple[Reliability, Durability]) -> QoSProfile:
        # Deep for latched topics too: the writer's depth 1 is what makes them latched, and a
        # reader of depth 1 loses mode changes that arrive while the recorder is behind.
        if self.depth == 0:  # keep all: flow-controlled by our acknowledgements
            return qos_profiles.requested(
                request[0], request[1], depth=STREAM_DEPTH, history='keep_all'
            )
        return qos_profiles.requested(request[0], request[1], depth=self.depth)

    def _contract_request(self, w: _Watch) -> tuple[Reliability, Durability]:
        # Streams too are requested transient-local: a writer that matches us late (discovery
        # is two-sided) then still delivers what it published before (fsm_msgs_py.qos).
        spec = _contract_spec(w.name, self.get_namespace())
        durable = spec is not None and publisher_policy(spec).durability == 'transient_local'
        return Reliability.RELIABLE, Durability.TRANSIENT_LOCAL if durable else Durability.VOLATILE

    def _gate_tick(self) -> None:
        self._check_gate()
        self._release_deferred()
        gate_done = self.gate is None or self.gate.sub is not None
        if self.gate_timer is not None and gate_done and not self.deferred:
            self.gate_timer.cancel()

    def _release_deferred(self) -> None:
        """Subscribe the deferred topics once the plant runs (first /clock) or has no clock."""
        if not self.deferred or (self.gate is not None and self.gate.sub is None):
            return
        clock = topics.CLOCK.name
        if self.count_publishers(clock) > 0:
            rec = self.recorder
            seen = rec is not None and clock in rec.topics and rec.topics[clock].messages > 0
            if clock in self.watch and self.watch[clock].record and not seen:
                return  # lock-step: wait until the plant has started
        for w in self.deferred:
            if w.sub is None and w.msgtype is not None:
                self._subscribe(
                    w,
                    self._contract_request(w)
                    if w.contract
                    else subscription_policy(self._offered(w.name)),
                )
                self.get_logger().info(f'subscribed {w.name} (deferred until the plant runs)')
        self.deferred = []

    def _is_latched_contract(self, w: _Watch) -> bool:
        return w.contract and _contract_spec(w.name, self.get_namespace()) is topics.CONTROLLER_MODE

    def _check_gate(self) -> None:
        """Subscribe the gate topic once the others hear every publisher the graph shows.

        The rule is `fsm_runtime.lossless.Gate`'s; this gathers what the graph shows.
        """
        w = self.gate
        if w is None or w.sub is not None:
            return
        if w.msgtype is None:
            self.gate = None  # not a contract topic: discovered like any other
            return
        now = time.monotonic()
        others = [o for o in self.watch.values() if o is not w and o.sub is not None]
        streams = []
        for o in others:
            assert o.sub is not None
            count = self.count_publishers(o.name)
            streams.append(
                lossless.Stream(
                    name=o.name,
                    publishers=count,
                    matched=o.sub.get_publisher_count(),
                    latched_unseen=not o.seen and self._is_latched_contract(o),
                    expected=int(o.name in self.gate_expected),
                )
            )
        decision = self.gate_check.check(self.count_publishers(w.name), streams, now)
        if not decision.open:
            return
        pending = decision.pending
        if pending:
            self.get_logger().warning(
                f'gate timeout: {", ".join(pending)} not matched yet; subscribing {w.name} anyway'
            )
        self._subscribe(
            w,
            self._contract_request(w) if w.contract else subscription_policy(self._offered(w.name)),
        )
        self.get_logger().info(
            f'subscribed {w.name} {now - self.t_start:.2f} s after start, '
            f'{now - (self.gate_check.seen_at or now):.2f} s after its publisher appeared (gate)'
        )

    def _subscribe(self, w: _Watch, request: tuple[Reliability, Durability]) -> None:
        assert w.msgtype is not None
        try:
            cls = convert.message_class(w.msgtype)
        except Exception as exc:
            self._warn_once(w, 'type', f'{w.name}: cannot subscribe to {w.msgtype}: {exc}')
            return
        if w.sub is not None:
            self.destroy_subscription(w.sub)
        spec = _contract_spec(w.name, self.get_namespace())
        if (
            w.record
            and w.stamps is None
            and spec is not None
            and spec.qos == 'stream'
            and is_stamped(w.msgtype)
        ):
            # per-sample streams of the contract: one publisher, one stamp per sample
            w.stamps = []
            w.gaps = GapCounter()

        def on_incompatible(info: Any) -> None:
            self._on_incompatible(w, info)

        # No message_lost callback: with the EventsExecutor it deadlocks under heavy loss
        # (fsm_analysis.recorder); losses are inferred from the stamps instead.
        events = SubscriptionEventCallbacks(incompatible_qos=on_incompatible)
        latched = self._is_latched_contract(w)
        callback = self._callback(w)
        if latched:
            inner = callback

            def callback(data: bytes) -> None:
                w.seen = True
                inner(data)

        w.sub = self.create_subscription(
            cls,
            w.name,
            callback,
            self._qos(request),
            raw=True,
            event_callbacks=events,
        )
        w.request = request
        self.get_logger().debug(f'subscribed {w.name} ({w.msgtype}, {request[0]}/{request[1]})')

    def _callback(self, w: _Watch) -> Callable[[bytes], None]:
        now = self.get_clock().now
        live = w.live
        rec = self.recorder if w.record else None
        name = w.name
        if rec is None:
            assert live is not None

            def on_live(data: bytes) -> None:
                self.received += 1
                live.append(data)

            return on_live
        write = rec.write
        stamps = w.stamps

        def on_message(data: bytes) -> None:
            t = now().nanoseconds
            self.received += 1
            if not w.registered:
                self._register(w)
            if not w.unrecordable:
                write(name, t, data)
            if live is not None:
                live.append(data)
            if stamps is not None:
                stamps.append(data)

        return on_message

    def _register(self, w: _Watch) -> None:
        """Add the topic to the bag with its publishers' offered QoS (first message)."""
        w.registered = True
        assert self.recorder is not None
        assert w.msgtype is not None
        offered = self._offered(w.name)
        try:
            self.recorder.add_topic(w.name, w.msgtype, offered)
        except (AnalysisError, BagError) as exc:
            w.unrecordable = True
            self.get_logger().error(f'{w.name}: not recorded: {exc}')

    def _offered(self, name: str) -> list[QosProfile]:
        out = []
        for info in self.get_publishers_info_by_topic(name):
            try:
                out.append(qos_from_rclpy(info.qos_profile))
            except BagError:
                continue
        return out

    def _count_gaps(self) -> None:
        """Missing samples of the recorded stamped topics, from their stamps."""
        if self.recorder is None:
            return
        for w in self.watch.values():
            if w.stamps and w.gaps is not None:
                batch = list(w.stamps)
                w.stamps.clear()
                self.recorder.set_missing(w.name, w.gaps.add(header_stamps(batch)))

    def _count_missing_ends(self) -> None:
        """Samples lost before the first or after the last stamp of a stream (see
        `missing_at_ends`): logged, and counted with the gaps in the bag's totals."""
        ref = self.watch.get(self.resolve_topic_name(topics.MEASURED.name))
        if self.recorder is None or ref is None or ref.gaps is None:
            return
        for w in self.watch.values():
            if w is ref or w.gaps is None:
                continue
            head, tail = missing_at_ends(w.gaps, ref.gaps)
            if head or tail:
                self.get_logger().warning(
                    f'{w.name}: {head} samples missing at the start and {tail} at the end '
                    f'(against {ref.name})'
                )
                self.recorder.set_missing(w.name, w.gaps.missing + head + tail)

    def _on_incompatible(self, w: _Watch, info: Any) -> None:
        self._warn_once(
            w, 'incompatible', f'{w.name}: a publisher offers an incompatible QoS; re-adapting'
        )
        w.publishers = -1  # re-evaluate at the next poll

    def _warn_once(self, w: _Watch, key: str, text: str) -> None:
        if key not in w.warned:
            w.warned.add(key)
            self.get_logger().warning(text)

    def _discover(self) -> None:
        """Subscribe to wanted topics that appeared; re-adapt QoS to new publishers."""
        if self.closed:
            return
        self._check_gate()
        graph: dict[str, list[str]] | None = None
        for w in self.watch.values():
            if not (w.record or w.live is not None) or (
                w.sub is None and (w is self.gate or w in self.deferred)
            ):
                continue
            count = self.count_publishers(w.name)
            if count == w.publishers:
                continue
            w.publishers = count
            if count == 0:
                continue
            if graph is None:
                graph = dict(self.get_topic_names_and_types())
            types = graph.get(w.name, [])
            if w.msgtype is None:
                if len(types) != 1:
                    if types:
                        self._warn_once(
                            w, 'types', f'{w.name}: several types {types}; not subscribed'
                        )
                    w.publishers = -1
                    continue
                w.msgtype = types[0]
            elif types and w.msgtype not in types:
                self._warn_once(
                    w, 'mismatch', f'{w.name}: published as {types}, the contract says {w.msgtype}'
                )
            offered = self._offered(w.name)
            if w.sub is None:
                self._subscribe(w, subscription_policy(offered))
                self.get_logger().info(f'subscribed to {w.name} ({w.msgtype}), which appeared')
            elif w.request is not None and compatible(w.request, offered):
                new = subscription_policy(offered)
                self.get_logger().warning(
                    f'{w.name}: publishers offer {new[0]}/{new[1]}: re-subscribing to match them'
                )
                self._subscribe(w, new)

    # -- live analysis ------------------------------------------------------------------------

    def _analyze(self) -> None:
        live = self.live
        if live is None or self.closed:
            return
        if self.ref_buf:
            batch = list(self.ref_buf)
            self.ref_buf.clear()
            live.add_reference_cdr(batch)
        if self.meas_buf:
            batch = list(self.meas_buf)
            self.meas_buf.clear()
            live.add_measured_cdr(batch)
        stats = live.stats()
        if stats is not None:
            self.last_stats = stats
            self.pub_stats.publish(convert.matrix_to_multiarray(stats, labels=STATS_LABELS))
            asd = live.asd()
            if asd is not None:
                self.pub_asd.publish(convert.matrix_to_multiarray(asd, labels=ASD_LABELS))

    def _log_status(self) -> None:
        parts = []
        if self.last_stats is not None and self.live is not None:
            parts.append(f'{format_stats(self.last_stats)} over {self.live_settings.window_s:g} s')
            asd = self.live.asd()
            if asd is not None:
                f, a = asd_peak(asd)
                parts.append(f'ASD peak {a * 1e6:.3g} urad/sqrt(Hz) at {f:.1f} Hz')
        if self.recorder is not None:
            rec = self.recorder
            parts.append(
                f'recorded {rec.message_count} messages ({rec.durable_count} on disk), '
                f'{rec.bag_size() / 1e6:.2f} MB, {rec.dropped} dropped'
            )
        if parts:
            self.get_logger().info('; '.join(parts))

    # -- diagnostics --------------------------------------------------------------------------

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        waiting = [
            w.name
            for w in self.watch.values()
            if w.sub is None and (w.record or w.live is not None)
        ]
        values: dict[str, Any] = {
            'recording': self.settings.output or 'off',
            'subscribed': sum(1 for w in self.watch.values() if w.sub is not None),
            'waiting_for': ', '.join(waiting) or '-',
        }
        level, message = OK, 'not recording'
        if self.recorder is not None:
            level, message, rec_values = self.recorder.health()
            values.update(rec_values)
        if self.live is not None:
            values['live_samples'] = self.live.samples
            values['live_rate_hz'] = self.live.rate_hz()
            if self.last_stats is not None:
                values['error_rms_tip_urad'] = float(self.last_stats[0, 2]) * 1e6
                values['error_rms_tilt_urad'] = float(self.last_stats[1, 2]) * 1e6
                values['error_max_tip_urad'] = float(self.last_stats[0, 0]) * 1e6
                values['error_max_tilt_urad'] = float(self.last_stats[1, 0]) * 1e6
            if self.live.malformed:
                values['malformed_measurements'] = self.live.malformed
        return level, message, values

    # -- shutdown -----------------------------------------------------------------------------

    def _drain(self) -> None:
        """Take what is still in flight (the graph may stop at the same moment we do)."""
        executor = self.executor
        if executor is None or self.drain_timeout <= 0:
            return
        deadline = time.monotonic() + self.drain_timeout
        last = self.received
        quiet_since = time.monotonic()
        shown, show_at = -1, 0.0
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if now >= show_at and self.recorder is not None:
                # what fsm-launch watches: a recorder whose count grows is not to be killed
                count = self.recorder.message_count
                if count != shown:
                    self.get_logger().info(f'drained {count} messages')
                    shown = count
                show_at = now + 0.5
            if self.received != last:
                last = self.received
                quiet_since = now
            elif now - quiet_since >= 0.1:
                break

    def close(self) -> None:
        """Drain, close the bag completely, log the totals."""
        if self.closed:
            return
        try:
            self._drain()
        except Exception as exc:
            self.get_logger().warning(f'drain failed: {exc}')
        self.closed = True
        if self.recorder is not None:
            self._count_gaps()
            self._count_missing_ends()
            self.recorder.close()
            self.get_logger().info('bag closed: ' + self.recorder.summary())


def main(args: list[str] | None = None) -> int:
    """Entry point (`fsm-analysis-node`, `ros2 run fsm_analysis analysis`)."""
    return spin.run(AnalysisNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
