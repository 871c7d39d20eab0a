"""Plant simulator node: command + base_accel -> measured, accelerometer (and /clock).

Lock-step (default for experiments): the node owns simulated time. It publishes sample k
(`measured`, stamped t_k, and `/clock`), waits until the command stamped t_k -- and, with a
vibration source, the base acceleration of sample k -- has arrived, then advances exactly one
control period. The run is therefore deterministic and gives the offline engine's numbers.
If a sample gets no answer within `resend_timeout`, it is published again (the controller
answers a repeated stamp with the same command), so a lost message cannot stall the loop.

Real-time: a wall-clock timer at `rate_hz` applies the latest command and the latest base
acceleration; stamps are the node's clock; timing statistics go to /diagnostics.

The base acceleration becomes the disturbance of each period through the plant's
`DisturbancePath` (coupling, path mode, rotation, the hold within the period: with the
linear hold, lock-step waits for sample k+1 as well), and the accelerometer on the base
(`Accelerometer`: noise, bandwidth, latency, scale and cross-axis errors) is published on
`accelerometer` with every sample, before `measured`, whenever someone subscribes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from fsm_msgs_py import cdr, convert, topics
from fsm_msgs_py.errors import ContractError
from fsm_msgs_py.units import BASE_FRAME, MIRROR_FRAME
from fsm_plant_sim.accelerometer import Accelerometer
from fsm_plant_sim.disturbance import DisturbancePath
from fsm_plant_sim.errors import PlantError
from fsm_plant_sim.parameters import (
    CORE_SPECS,
    NODE_SPECS,
    parameter_specs,
    plant_config_from_params,
)
from fsm_plant_sim.plant import MirrorPlant
from fsm_runtime import declare, lossless, markers, qos_profiles, spin
from fsm_runtime.diagnostics import OK, WARN, Diagnostics
from fsm_runtime.timing import IntervalStats

_CORE_NAMES = frozenset(s.name for s in CORE_SPECS)


class PlantNode(Node):
    """The simulated mirror."""

    def __init__(self) -> None:
        super().__init__('plant_sim', namespace=topics.DEFAULT_NAMESPACE.strip('/'))
        values = declare.declare(self, parameter_specs(), checked=NODE_SPECS)
        self.rate = float(values['rate_hz'])
        self.dt = 1.0 / self.rate
        self.lockstep = values['time_mode'] == 'lockstep'
        if values['time_mode'] not in ('lockstep', 'realtime'):
            msg = f"time_mode must be 'lockstep' or 'realtime', got {values['time_mode']!r}"
            raise SystemExit(msg)
        self.use_accel = values['disturbance'] == 'base_accel'
        self.duration = float(values['duration_s'])
        self.wait_subs = int(values['wait_for_subscribers'])
        self.resend_timeout = float(values['resend_timeout'])
        self.clock_every = int(values['clock_every'])
        self.clock_k = -1  # the sample of the last /clock published
        try:
            self.config = plant_config_from_params({s.name: values[s.name] for s in CORE_SPECS})
        except PlantError as exc:
            msg = f'invalid plant parameters: {exc}'
            raise SystemExit(msg) from exc
        self.seed = int(values['seed'])
        self.plant = MirrorPlant(config=self.config, dt=self.dt, n_axes=2, seeds=(self.seed,))
        self.path = DisturbancePath(config=self.config, dt=self.dt, lanes=1)
        self.sensor = Accelerometer(
            config=self.config.accelerometer, dt=self.dt, seeds=(self.seed,)
        )
        # the linear hold needs sample k+1 of the base acceleration to step period k
        self.look_ahead = 1 if self.config.disturbance_hold == 'linear' else 0
        declare.on_set_parameters(self, self._validate, NODE_SPECS)
        self.finished = threading.Event()

        self.pub_meas = self.create_publisher(
            Vector3Stamped, topics.MEASURED.name, qos_profiles.publisher_qos(topics.MEASURED)
        )
        self.pub_clock = self.create_publisher(
            ClockMsg, topics.CLOCK.name, qos_profiles.publisher_qos(topics.CLOCK)
        )
        self.pub_accel = self.create_publisher(
            AccelStamped,
            topics.ACCELEROMETER.name,
            qos_profiles.publisher_qos(topics.ACCELEROMETER),
        )
        self.accel_codec = cdr.AccelCodec(BASE_FRAME)
        # Published only while someone listens (a message per sample on the hot path); the
        # graph is polled off the hot path, and fixed before a lock-step run starts.
        self.accel_wanted = False
        reliable = self.lockstep
        # raw: the CDR bytes, decoded by fsm_msgs_py.cdr (the hot path, see cdr.py)
        self.create_subscription(
            Vector3Stamped,
            topics.COMMAND.name,
            self._on_command,
            qos_profiles.subscriber_qos(topics.COMMAND, lossless=reliable),
            raw=True,
        )
        if self.use_accel:
            self.create_subscription(
                AccelStamped,
                topics.BASE_ACCEL.name,
                self._on_accel,
                qos_profiles.subscriber_qos(topics.BASE_ACCEL, lossless=reliable),
                raw=True,
            )
        self.meas_codec = cdr.Vector3Codec(MIRROR_FRAME)

        self.accel: dict[int, np.ndarray] = {}
        self.latest_accel = np.zeros(4)  # linear x, y; angular x, y
        self.latest_cmd = np.zeros((1, 2))
        self.pending_cmd: np.ndarray | None = None
        self.started = False
        self.settle = lossless.Settle()
        self.last_progress = time.monotonic()
        self.resends = 0
        self.stale_commands = 0
        self.bad_commands = 0
        self.bad_accels = 0
        self.late_accels = 0
        self.missed_cycles = 0
        self.first_tick: float | None = None  # real time: the wall-clock grid's origin
        self.period = IntervalStats()
        self.latency = IntervalStats()
        self.steps_t0 = time.monotonic()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.start_timer = self.create_timer(0.02, self._try_start, clock=steady)
        self.create_timer(0.05, self._poll_accel_listeners, clock=steady)
        if self.lockstep:
            self.create_timer(min(0.1, self.resend_timeout / 2), self._resend, clock=steady)
        # Lock-step: the readers' pace is the loop's (fsm_runtime.lossless.Pacer).
        self.pacer = (
            lossless.Pacer(self, [self.pub_meas, self.pub_clock], keepalive=self._keepalive)
            if self.lockstep
            else None
        )
        self.current_stamp = 0
        self.diag = Diagnostics(
            self,
            name=self.get_fully_qualified_name(),
            collect=self._diagnostics,
            stamp_ns=self._time_base,
        )
        self.get_logger().info(
            f'plant ready: {values["time_mode"]} at {self.rate:g} Hz, seed {self.seed}, '
            f'disturbance {values["disturbance"]}, noise {self.config.sensor.noise_rms:.4g} rad'
        )

    # -- helpers ------------------------------------------------------------------------------

    def _poll_accel_listeners(self) -> None:
        if self.started or not self.lockstep:
            self.accel_wanted = lossless.listened(self, self.pub_accel, topics.ACCELEROMETER.name)

    def _time_base(self) -> int:
        """The run's clock: simulated time in lock-step, the node's clock in real time."""
        return self.current_stamp if self.lockstep else self.get_clock().now().nanoseconds

    def stamp_ns(self, k: int) -> int:
        """Stamp of sample k (simulated time, ns)."""
        return round(k * 1e9 / self.rate)

    def _validate(self, updates: Mapping[str, Any]) -> str | None:
        plant_updates = {k: v for k, v in updates.items() if k in _CORE_NAMES}
        if plant_updates:
            try:
                new = plant_config_from_params(plant_updates, base=self.config)
            except PlantError as exc:
                return str(exc)
            self.config = new
            self.path.set_coupling(new.coupling)
            self.plant.set_noise_rms(new.sensor.noise_rms)
        if 'resend_timeout' in updates:
            self.resend_timeout = float(updates['resend_timeout'])
        if 'clock_every' in updates:
            self.clock_every = int(updates['clock_every'])
        return None

    def _keepalive(self) -> None:
        """While waiting for a slow reader: the current sample again (`measured` only)."""
        y = self.plant.measured[0]
        self.pub_meas.publish(
            self.meas_codec.encode(float(y[0]), float(y[1]), self.current_stamp, 'measured')
        )
        self.resends += 1

    def _publish_sample(self, *, resend: bool = False) -> None:
        k = self.plant.k
        stamp = self.stamp_ns(k) if self.lockstep else self.get_clock().now().nanoseconds
        y = self.plant.measured[0]
        if self.accel_wanted:
            z = self.sensor.reading()[0]
            self.pub_accel.publish(self.accel_codec.encode(float(z[0]), float(z[1]), 0.0, stamp))
        self.pub_meas.publish(self.meas_codec.encode(float(y[0]), float(y[1]), stamp, 'measured'))
        # /clock after the sample: the controller's answer does not wait for it. A re-sent
        # sample always comes with /clock, which tells the vibration source where we wait.
        if self.lockstep and (resend or k % self.clock_every == 0):
            self.pub_clock.publish(convert.clock_msg(stamp))
            self.clock_k = k
        self.current_stamp = stamp
        if self.pacer is not None and not resend:
            self.pacer.tick()  # may block: the loop goes at its slowest reliable reader's pace
        self.last_progress = time.monotonic()

    def _try_start(self) -> None:
        if self.started:
            return
        needed = [topics.COMMAND.name, *([topics.BASE_ACCEL.name] if self.use_accel else [])]
        # Every accelerometer reader the graph shows must have matched: a lock-step
        # feedforward then gets the reading of every sample from sample 0.
        n_accel = self.count_subscribers(topics.ACCELEROMETER.name)
        complete = lossless.graph_complete(
            self,
            subscribers=[(self.pub_meas, self.wait_subs), (self.pub_accel, n_accel)],
            publishers=needed,
        )
        if not self.settle.update(complete):
            return
        self.started = True
        self.accel_wanted = n_accel > 0
        self.start_timer.cancel()
        self.steps_t0 = time.monotonic()
        self.get_logger().info(markers.RUN_STARTED)
        if self.lockstep:
            self._publish_sample()
        else:
            self.create_timer(self.dt, self._tick)

    # -- lock-step ----------------------------------------------------------------------------

    def _on_command(self, data: bytes) -> None:
        try:
            stamp, ux, uy = cdr.decode_vector3_unchecked(data, 'command')
        except ContractError:
            self.bad_commands += 1
            return
        u = np.array([[ux, uy]])
        if not np.isfinite(u).all():
            self.bad_commands += 1  # the plant's driver holds its last good value
        if not self.lockstep:
            self.latest_cmd = u
            if 0 < stamp <= self.get_clock().now().nanoseconds:
                self.latency.add((self.get_clock().now().nanoseconds - stamp) * 1e-9)
            return
        if not self.started or self.finished.is_set() or stamp != self.current_stamp:
            self.stale_commands += 1
            return
        self.pending_cmd = u
        self._advance()

    def _on_accel(self, data: bytes) -> None:
        try:
            stamp, lx, ly, ax, ay = cdr.decode_accel(data)
        except ContractError:
            self.bad_accels += 1
            return
        a = np.array((lx, ly, ax, ay))
        if not self.lockstep:
            self.latest_accel = a
            return
        index = round(stamp * self.rate * 1e-9)
        if index < self.plant.k:
            self.late_accels += 1
            return
        self.accel[index] = a
        if self.pending_cmd is not None and index == self.plant.k + self.look_ahead:
            self._advance()

    def _advance(self) -> None:
        k = self.plant.k
        a = nxt = None
        if self.use_accel:
            a = self.accel.get(k)
            nxt = self.accel.get(k + 1) if self.look_ahead else a
            if a is None or nxt is None:
                # Wait for the vibration source. It stays a lead ahead of /clock; with a
                # /clock sparser than that lead it would wait for us: tell it where we are.
                if self.clock_k != k:
                    self.pub_clock.publish(convert.clock_msg(self.current_stamp))
                    self.clock_k = k
                return
        u, self.pending_cmd = self.pending_cmd, None
        if u is None:
            return
        if a is not None and nxt is not None:
            del self.accel[k]
            self._step(u, a, nxt)
        else:
            self._step(u, None, None)
        if self.duration and self.plant.k * self.dt >= self.duration - 0.5 * self.dt:
            self._publish_sample()
            self.get_logger().info(f'simulated {self.plant.k} samples ({self.duration:g} s): done')
            self.finished.set()
            return
        self._publish_sample()

    def _step(self, u: np.ndarray, a: np.ndarray | None, nxt: np.ndarray | None) -> None:
        """Period k with command u and base acceleration a_k (and a_{k+1}) [lin x, y, ang x, y]."""
        if a is None or nxt is None:
            self.plant.step(u, None)
            self.sensor.push(np.zeros((1, 2)))
            return
        d = self.path.period(a[None, :2], nxt[None, :2], a[None, 2:], nxt[None, 2:])
        self.plant.step(u, d)
        self.sensor.push(a[None, :2])

    def _resend(self) -> None:
        if (
            not self.started
            or self.finished.is_set()
            or time.monotonic() - self.last_progress < self.resend_timeout
        ):
            return
        self.resends += 1
        self._publish_sample(resend=True)

    # -- real time ----------------------------------------------------------------------------

    def _tick(self) -> None:
        if self.finished.is_set():
            return  # its duration is done: no sample past it while the node lingers
        now = time.perf_counter()
        if self.first_tick is None:
            self.first_tick = now
        # The periods of the wall clock since the first tick that got no tick: a late tick is
        # jitter (the period statistics), a cycle the timer skipped is missed. Rounding each
        # interval instead (k periods = k-1 missed) loses the skips that jitter hides: a tick
        # 0.6 periods late, a skipped cycle, then an on-time tick are 1.4 periods apart.
        # (plant.k: the ticks made before this one, each stepped the plant once)
        self.missed_cycles = max(0, round((now - self.first_tick) / self.dt) - self.plant.k)
        self.period.tick(now)
        a = self.latest_accel if self.use_accel else None
        self._step(self.latest_cmd, a, a)
        self._publish_sample()
        if self.duration and self.plant.k * self.dt >= self.duration:
            self.finished.set()

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        elapsed = max(time.monotonic() - self.steps_t0, 1e-9)
        values: dict[str, Any] = {
            'time_mode': 'lockstep' if self.lockstep else 'realtime',
            'samples': self.plant.k,
            'sim_time_s': self.plant.k * self.dt,
            'steps_per_s': self.plant.k / elapsed if self.started else 0.0,
            'resends': self.resends,
            'stale_commands': self.stale_commands,
            'rejected_commands': self.bad_commands,
            'rejected_accels': self.bad_accels,
            'late_accels': self.late_accels,
            'saturated_samples': self.plant.saturated_samples,
            'buffered_accels': len(self.accel),
            'missed_cycles': self.missed_cycles,
            **self.period.summary('period'),
            **self.latency.summary('meas_to_cmd_latency'),
            **(self.pacer.summary() if self.pacer is not None else {}),
        }
        if not self.started:
            return (
                WARN,
                'waiting for the graph (subscribers / command / base_accel)',
                values,
            )
        if self.lockstep and time.monotonic() - self.last_progress > 2 * self.resend_timeout:
            return WARN, 'lock-step stalled: waiting for command or base_accel', values
        return OK, 'running', values

    def close(self) -> None:
        """Log the totals."""
        missed = '' if self.lockstep else f', {self.missed_cycles} cycles missed'
        self.get_logger().info(
            f'plant stopped at sample {self.plant.k} ({self.plant.k * self.dt:.3f} s{missed})'
        )


def main(args: list[str] | None = None) -> int:
    """Entry point (`fsm-plant-sim`, `ros2 run fsm_plant_sim plant_sim`)."""
    return spin.run(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
