"""Vibration-source node: publishes `base_accel`, the acceleration at the mirror base.

The series comes from a PSD profile (seeded, sine-on-random optional) through the mount, or
from a recording (CSV table acceleration, or the `base_accel` topic of a bag). Under
lock-step the node follows `/clock` and keeps `lead_s` of samples published ahead of the
plant, one AccelStamped per sample stamped with its sample time, so the plant never starves
(samples go out in bursts; the stamps, not the arrival times, carry the timing). In
real-time mode it publishes a block of `block_s` every `block_s` on a wall-clock timer.
`enabled:=false` publishes zeros while the series keeps advancing with time, so re-enabling
resumes the same series as if it had never been off.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import AccelStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from fsm_bag import BagError, open_bag, read_accel, topic_for
from fsm_msgs_py import cdr, convert, topics
from fsm_msgs_py.units import BASE_FRAME
from fsm_runtime import declare, qos_profiles, spin
from fsm_runtime.diagnostics import OK, WARN, Diagnostics
from fsm_vibration.errors import VibrationError
from fsm_vibration.parameters import (
    CORE_SPECS,
    NODE_SPECS,
    parameter_specs,
    vibration_config_from_params,
)
from fsm_vibration.replay import Recording, ReplayStream
from fsm_vibration.source import ReplayConfig, ReplaySource, VibrationSource


def recording_from_bag(path: str) -> Recording:
    """The `base_accel` topic of a rosbag2 MCAP bag as a recording (already at the mirror base).

    Read through `fsm_bag` (split files, log-time order; a killed recording needs
    `fsm-bag recover` first), under whatever namespace it was recorded.
    """
    try:
        with open_bag(path) as bag:
            series = read_accel(bag, topic_for(bag, topics.BASE_ACCEL))
    except BagError as exc:
        raise VibrationError(str(exc)) from exc
    if len(series) < 2:
        msg = f'{path}: no base_accel samples to replay'
        raise VibrationError(msg)
    order = np.argsort(series.stamp_ns, kind='stable')
    t = series.stamp_ns[order].astype(float) * 1e-9
    return Recording(t=t - t[0], accel=series.linear[order], source=path)


class VibrationNode(Node):
    """The vibration table (or a replayed recording)."""

    def __init__(self) -> None:
        super().__init__('vibration', namespace=topics.DEFAULT_NAMESPACE.strip('/'))
        values = declare.declare(self, parameter_specs(), checked=NODE_SPECS)
        self.rate = float(values['rate_hz'])
        self.dt = 1.0 / self.rate
        self.lockstep = values['time_mode'] == 'lockstep'
        self.enabled = bool(values['enabled'])
        self.gain = float(values['gain'])
        self.wait_subs = max(1, int(values['wait_for_subscribers']))
        self.lead = max(1, round(float(values['lead_s']) * self.rate))
        self.block = max(1, round(float(values['block_s']) * self.rate))
        try:
            self.source = self._open(values)
        except VibrationError as exc:
            msg = f'invalid vibration parameters: {exc}'
            raise SystemExit(msg) from exc
        declare.on_set_parameters(self, self._validate, NODE_SPECS)
        self.finished = threading.Event()
        # No ack wait at shutdown (fsm_runtime.lossless.ACK_WAIT_S): what is still queued lies beyond the
        # plant's last sample (the source runs a lead ahead), and at its background priority
        # on a loaded machine the wait would cost it fsm-launch's stop budget.
        self.ack_wait_s = 0.0
        self.codec = cdr.AccelCodec(BASE_FRAME)
        self.pub = self.create_publisher(
            AccelStamped, topics.BASE_ACCEL.name, qos_profiles.publisher_qos(topics.BASE_ACCEL)
        )
        self.next_index = 0
        self.clock_index = -1
        self.sent = np.zeros((2 * self.lead + 1, 2))  # what went out, by sample index
        self.republished = 0
        self.published = 0
        self.exhausted = False
        #: Once every expected reader has matched, the run is on: a reader that leaves later
        #: (a recorder stopped or crashed) must not cut the plant's supply and stall the loop.
        self.readers_seen = False
        if self.lockstep:
            self.create_subscription(
                ClockMsg,
                topics.CLOCK.name,
                self._on_clock,
                qos_profiles.subscriber_qos(topics.CLOCK),
            )
            self.create_timer(0.02, self._top_up, clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.t0_ns: int | None = None
            self.create_timer(
                self.block * self.dt,
                self._realtime_block,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        self.diag = Diagnostics(
            self,
            name=self.get_fully_qualified_name(),
            collect=self._diagnostics,
            stamp_ns=self._time_base,
        )
        self.get_logger().info(
            f'vibration ready: {self.describe}, {self.rate:g} Hz, {"lock-step" if self.lockstep else "real-time"}'
        )

    def _time_base(self) -> int:
        """The run's clock: the plant's /clock in lock-step, the node's clock in real time."""
        if self.lockstep:
            return round(max(self.clock_index, 0) * 1e9 / self.rate)
        return self.get_clock().now().nanoseconds

    def _open(self, values: dict[str, Any]) -> Any:
        replay = str(values['replay'])
        if replay:
            path = Path(replay)
            if path.is_dir() or path.suffix in ('.mcap', '.db3'):
                rec = recording_from_bag(replay)
                self.describe = f'replay of bag {replay}'
                return ReplayStream(rec, dt=self.dt, n_axes=2, loop=bool(values['replay_loop']))
            # A CSV holds table acceleration: it goes through the same mount as the profile.
            cfg = vibration_config_from_params({s.name: values[s.name] for s in CORE_SPECS})
            self.describe = f'replay of {replay}'
            return ReplaySource(
                config=ReplayConfig(path=replay, loop=bool(values['replay_loop']), mount=cfg.mount),
                dt=self.dt,
                n_axes=2,
            )
        cfg = vibration_config_from_params({s.name: values[s.name] for s in CORE_SPECS})
        self.describe = f'profile {cfg.profile}, seed {cfg.seed}'
        return VibrationSource(config=cfg, dt=self.dt, n_axes=2)

    def _validate(self, updates: Mapping[str, Any]) -> str | None:
        # ranges were checked against NODE_PARAMS before this is called
        if 'gain' in updates:
            self.gain = float(updates['gain'])
        if 'enabled' in updates:
            self.enabled = bool(updates['enabled'])
        return None

    def _readers_matched(self) -> bool:
        """Whether publishing may go on: the expected readers matched once (a latch)."""
        if not self.readers_seen and self.pub.get_subscription_count() >= self.wait_subs:
            self.readers_seen = True
        return self.readers_seen

    def _take(self, n: int) -> np.ndarray:
        try:
            block = self.source.next(n)
        except VibrationError:
            self.exhausted = True
            return np.zeros((0, 2))
        mirror = block if isinstance(block, np.ndarray) else block.mirror
        return np.asarray(mirror, dtype=float)

    def _publish(
        self, rows: np.ndarray, first_stamp_ns: int, step_ns: float, *, scale: float | None = None
    ) -> np.ndarray:
        """Publish rows (scaled by gain/enabled unless `scale` is given); returns what went out."""
        if scale is None:
            scale = self.gain if self.enabled else 0.0
        out = scale * np.asarray(rows, dtype=float)
        encode = self.codec.encode
        for i, a in enumerate(out.tolist()):
            self.pub.publish(encode(a[0], a[1], 0.0, first_stamp_ns + round(i * step_ns)))
        self.published += len(out)
        return out

    # -- lock-step ----------------------------------------------------------------------------

    def _on_clock(self, msg: ClockMsg) -> None:
        index = round(convert.time_to_ns(msg.clock) * self.rate * 1e-9)
        if index == self.clock_index and index < self.next_index:
            # The plant published the same sample again: it is waiting, perhaps for a base
            # acceleration it never got (a subscriber that matched late). Send what it needs
            # again from the record of what was published; duplicates are harmless.
            self._republish(index)
        self.clock_index = index
        self._top_up()

    def _republish(self, index: int) -> None:
        lo = max(index, self.next_index - len(self.sent))
        if lo >= self.next_index:
            return
        rows = np.array([self.sent[k % len(self.sent)] for k in range(lo, self.next_index)])
        self._publish(rows, round(lo * 1e9 / self.rate), 1e9 / self.rate, scale=1.0)  # as sent
        self.republished += len(rows)

    def _top_up(self) -> None:
        # Nothing before the plant's first /clock: a burst sent to an early subscriber (the
        # recorder) could reach the plant before the plant has matched, and be lost for it.
        if self.exhausted or self.clock_index < 0 or not self._readers_matched():
            return
        target = self.clock_index + self.lead
        n = target - self.next_index
        # Top up in bursts of at least half the lead: one wake-up per lead/2 samples instead
        # of one per /clock message keeps this process off the plant's critical path.
        if n <= 0 or (n < self.lead // 2 and self.next_index > 0):
            return
        rows = self._publish(
            self._take(n), round(self.next_index * 1e9 / self.rate), 1e9 / self.rate
        )
        for j, row in enumerate(rows):
            self.sent[(self.next_index + j) % len(self.sent)] = row
        self.next_index += len(rows)

    # -- real time ----------------------------------------------------------------------------

    def _realtime_block(self) -> None:
        if self.exhausted or not self._readers_matched():
            return
        now = self.get_clock().now().nanoseconds
        rows = self._take(self.block)
        self._publish(rows, now, 1e9 / self.rate)
        self.next_index += len(rows)

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        values = {
            'source': self.describe,
            'enabled': self.enabled,
            'gain': self.gain,
            'published': self.published,
            'next_sample': self.next_index,
            'republished': self.republished,
            'readers': self.pub.get_subscription_count(),
            'lead_samples': self.next_index - max(self.clock_index, 0) if self.lockstep else 0,
        }
        if self.exhausted:
            return WARN, 'recording exhausted: publishing nothing', values
        return OK, 'publishing' if self.enabled else 'disabled (zeros)', values


def main(args: list[str] | None = None) -> int:
    """Entry point (`fsm-vibration`, `ros2 run fsm_vibration vibration_source`)."""
    return spin.run(VibrationNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
