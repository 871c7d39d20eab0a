"""Controller node: measured (+ reference) -> command, with the law switchable at runtime.

Every field of `ControllerConfig` is a ROS parameter (`mode`, `pid.p`, `dob.q_cutoff_hz`,
`arc.k`, ...) declared with its description, unit and range. A set is validated by the core
(`ControllerConfig.with_updates`): a rejection returns the core's reason and changes nothing;
an accepted change -- a mode switch or any gain -- is applied bumplessly from the next sample.

Lock-step: the command carries the stamp of the measurement it answers; a repeated stamp
(the plant re-sent a sample) gets the same command again, without stepping the law twice.
Watchdog: no valid measurement for `watchdog_timeout` -> 0 V, ERROR diagnostic, law reset;
it recovers on the next measurement. NaN/Inf values are held by the law (last good command)
and counted; malformed messages are counted and dropped.

Feedforward (`feedforward.mode` fixed | adaptive): the node subscribes `accelerometer`
(AccelStamped, or sensor_msgs/Imu by `accelerometer_type`) once a feedforward is first on.
A reading passes the same guard as a measurement (finite, within `ACCEL_LIMIT`, the right
frame, not stale); one that does not, or one that never comes, makes the feedforward fade
out while the feedback goes on, counted, diagnostics WARN. In lock-step (`stamp` sync) a
measurement waits for the reading of its own stamp, so the run equals the offline engine.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.lifecycle.node import LifecycleNodeMixin
from sensor_msgs.msg import Imu
from std_msgs.msg import String

from fsm_control.base import MEASUREMENT_LIMIT
from fsm_control.errors import ConfigError
from fsm_control.feedforward import ACCEL_LIMIT
from fsm_control.parameters import NODE_SPECS, config_from_params, core_updates, parameter_specs
from fsm_control.switching import ControllerConfig, ModeSwitcher, load_compiled
from fsm_msgs_py import cdr, convert, topics
from fsm_msgs_py.errors import ContractError, FrameError
from fsm_msgs_py.paramspec import check_value
from fsm_msgs_py.units import ACTUATOR_FRAME
from fsm_runtime import declare, lossless, qos_profiles, spin
from fsm_runtime.diagnostics import ERROR, OK, WARN, Diagnostics
from fsm_runtime.timing import IntervalStats


def _node_supports(config: ControllerConfig) -> str | None:
    """Why this node cannot run `config` although the core accepts it (None if it can)."""
    if config.loop.velocity.source == 'measured':
        # The contract carries no velocity topic; the law would fail on its first step.
        return (
            "velocity.source 'measured' needs a velocity sensor signal, which this node does "
            "not receive (measured carries the angle only): use 'difference'"
        )
    return None


SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
#: The interpreter's switch interval while the compiled step loads on its thread [s].
LOAD_SWITCH_INTERVAL_S = 5e-4
#: Longest a stop waits for a compiled-step load in progress [s] (a fresh-install compile
#: takes 10-20 s; a load from the cache 0.5-3 s).
LOADER_JOIN_S = 20.0


class ControllerNode(LifecycleNode):
    """The switchable FSM controller, a managed (lifecycle) node.

    configure validates every parameter and builds the law, its topics and timers;
    activate starts commanding bumplessly from the next valid measurement; deactivate stops
    the law (one 0 V command, or none: `deactivate_output`); cleanup / shutdown release
    everything; an error in a transition goes through ErrorProcessing with 0 V. `autostart`
    says which state the node brings itself to at start (a lifecycle manager: unconfigured).
    """

    # Built by configure (`_build`), read by the callbacks.
    stamps: convert.StampSequence
    last_valid: np.ndarray
    last_stamp: int | None
    last_msg: bytes | None
    parked: tuple[bytes, float] | None  # a measurement waiting for its reading
    sub_accel: Any
    _wd_timer: Any

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy's (parameter_overrides, context, ...), for in-process use
        super().__init__(
            'controller', namespace=topics.DEFAULT_NAMESPACE.strip('/'), **node_options
        )
        self.specs = parameter_specs()
        values = declare.declare(self, self.specs, checked=NODE_SPECS)
        self.autostart = str(values['autostart'])
        self.deactivate_output = str(values['deactivate_output'])
        self.configured = False
        self.active = False
        self.prime = False  # the next valid measurement starts the law (activation)
        self.held = np.zeros(2)  # what the actuator has while the law is not running [V]
        self.inactive_samples = 0
        self.config_error = ''
        self.transition_error = ''
        self._pending: ControllerConfig | None = None
        self._lock = threading.Lock()
        declare.on_set_parameters(self, self._validate, NODE_SPECS)
        # The run's time base is the measurements' (simulated time in lock-step): diagnostics
        # and the watchdog's 0 V carry the latest measurement stamp (0 before the first).
        self.time_base = 0
        self.diag = Diagnostics(
            self,
            name=f'{self.get_fully_qualified_name()}',
            collect=self._diagnostics,
            stamp_ns=lambda: self.time_base,
        )
        # What configure adds, cleanup removes: everything beyond the node's own services.
        self._base_entities = self._entities()
        if self.autostart != 'unconfigured':
            if self.trigger_configure() != SUCCESS:
                msg = f'invalid controller parameters: {self.config_error}'
                raise SystemExit(msg)
            if self.autostart == 'active':
                self.trigger_activate()
        self.get_logger().info(f'controller ready: {self._summary()}')

    def _summary(self) -> str:
        if not self.configured:
            return 'unconfigured, waiting for a lifecycle manager (configure)'
        text = (
            f'mode {self.config.mode}, {1 / self.config.loop.dt:g} Hz, '
            f'limit +-{self.config.loop.command_limit:g} V, watchdog {self.watchdog_timeout * 1e3:g} ms'
        )
        return text if self.active else f'inactive (activate to command), {text}'

    # -- life cycle -----------------------------------------------------------------------------

    def _entities(self) -> set[Any]:
        return {*self.publishers, *self.subscriptions, *self.timers}

    def _values(self) -> dict[str, Any]:
        """The parameters as they are now (a manager may set them before configure)."""
        out = {}
        for spec in self.specs:
            value = declare.from_ros(self.get_parameter(spec.name).value)
            out[spec.name] = (
                [] if value is None and isinstance(spec.default, list | tuple) else value
            )
        return out

    def _LifecycleNodeMixin__on_change_state(self, req: Any, resp: Any) -> Any:  # noqa: N802
        """rclpy's change_state service, but a transition the current state does not have
        (activate while unconfigured) is refused and logged: rclpy Jazzy lets its RCLError out
        of the service callback, which ends the node."""
        try:
            return LifecycleNodeMixin._LifecycleNodeMixin__on_change_state(self, req, resp)  # type: ignore[attr-defined]
        except Exception as exc:
            label = self._state_machine.current_state[1]
            self.get_logger().warning(
                f'refused transition {req.transition.id} {req.transition.label!r} from {label}: {exc}'
            )
            resp.success = False
            return resp

    def _LifecycleNodeMixin__execute_callback(  # noqa: N802
        self, current_state_id: int, previous_state: LifecycleState
    ) -> TransitionCallbackReturn:
        """rclpy's, but the reason of a transition that raised is kept and logged (rclpy
        swallows it): ErrorProcessing then reports what went wrong."""
        cb = self._callbacks.get(current_state_id)
        if cb is None:
            return SUCCESS
        try:
            result: TransitionCallbackReturn = cb(previous_state)
        except Exception as exc:
            self.transition_error = f'{type(exc).__name__}: {exc}'
            self.get_logger().error(
                f'transition from {previous_state.label} failed: {self.transition_error}'
            )
            return TransitionCallbackReturn.ERROR
        return result

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        values = self._values()
        try:
            config = config_from_params(values)
        except ConfigError as exc:
            return self._refuse(str(exc))
        if reason := _node_supports(config):
            return self._refuse(reason)
        self._build(config, values)
        self.configured = True
        self.config_error = ''
        return SUCCESS

    def _refuse(self, reason: str) -> TransitionCallbackReturn:
        self.config_error = reason
        self.get_logger().error(f'configure failed, staying unconfigured: {reason}')
        return FAILURE

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.tripped = False
        self.stamps.reset()
        self.last_stamp = None
        self.last_msg = None
        self.parked = None
        self.last_valid[:] = time.monotonic()
        # Bumpless from what the actuator holds once measurements flow (a manager activates
        # a running loop, or re-activates). Activated before any measurement (autostart),
        # the law starts as a fresh law does at a run's start -- as the offline engine does,
        # so a lock-step graph still equals the engine.
        self.prime = self.inactive_samples > 0 or self.samples > 0
        self.active = True
        if self.prime:
            self.get_logger().info(
                f'activated: the law starts at the next valid measurement, from '
                f'{self.held[0]:+.4g}, {self.held[1]:+.4g} V'
            )
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.prime = False
        if self.deactivate_output == 'zero':
            self.held = np.zeros(2)
            self.pub_cmd.publish(self.cmd_codec.encode(0.0, 0.0, self.time_base))
        else:
            # the amplifier keeps the last command it got (0 V after a watchdog trip)
            last = self.last_msg
            _, ux, uy = cdr.decode_vector3_unchecked(last, 'command') if last else (0, 0.0, 0.0)
            self.held = np.array((ux, uy))
        self.get_logger().info(
            f'deactivated: no command from now ({self.deactivate_output}: '
            f'{self.held[0]:+.4g}, {self.held[1]:+.4g} V)'
        )
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.active:
            self.pub_cmd.publish(self.cmd_codec.encode(0.0, 0.0, self.time_base))
        self._release()
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        reason = self.transition_error or 'unknown'
        self.get_logger().error(f'error processing after {state.label}: {reason}; command 0 V')
        if self.configured:
            self.pub_cmd.publish(self.cmd_codec.encode(0.0, 0.0, self.time_base))
        self._release()
        self.config_error = f'error processing: {reason}'  # diagnostics: ERROR with it
        return SUCCESS  # to unconfigured: a manager may configure again

    def _release(self) -> None:
        self.active = False
        self.prime = False
        self.configured = False
        for entity in self._entities() - self._base_entities:
            if entity in self.timers:
                self.destroy_timer(entity)
            elif entity in self.subscriptions:
                self.destroy_subscription(entity)
            else:
                self.destroy_publisher(entity)
        self.sub_accel = None
        self._wd_timer = None

    def _build(self, config: ControllerConfig, values: Mapping[str, Any]) -> None:
        """Everything a configured controller has: the law, its topics and timers."""
        self.config = config
        self._pending = None
        self.watchdog_timeout = float(values['watchdog_timeout'])
        self.state_every = int(values['state_every'])
        frame = str(values['measured_frame_id'])
        self.frame = frame.encode() if frame else None
        self.switcher = ModeSwitcher(config=self.config, shape=(2,))
        # The compiled step loads on a thread once the node spins (after its ready line:
        # importing numba and loading the machine code take ~0.6 s, half a start-up, and a
        # thread beside the start-up slows it as much); meanwhile the numpy step runs, on the
        # same states, and the switch at a sample boundary changes no number.
        self.law_engine = 'numpy'
        self._compiled_ready: threading.Event | None = None
        if values['law_engine'] == 'compiled':
            self.law_engine = 'numpy (compiled step loading)'
            self._compiled_ready = threading.Event()
            self._loader_timer = self.create_timer(
                0.0, self._start_loader, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        self.accel_type = str(values['accelerometer_type'])
        aframe = str(values['accelerometer_frame_id'])
        self.accel_frame = aframe.encode() if aframe else None
        sync = str(values['accelerometer_sync'])
        self.accel_sync = (
            ('stamp' if bool(values['lossless']) else 'latest') if sync == 'auto' else sync
        )
        self.accel_timeout = float(values['accelerometer_timeout'])

        reliable = bool(values['lossless'])
        self.pub_cmd = self.create_publisher(
            Vector3Stamped, topics.COMMAND.name, qos_profiles.publisher_qos(topics.COMMAND)
        )
        self.pub_state = self.create_publisher(
            convert.message_class(topics.CONTROLLER_STATE),
            topics.CONTROLLER_STATE.name,
            qos_profiles.publisher_qos(topics.CONTROLLER_STATE),
        )
        self.pub_mode = self.create_publisher(
            String, topics.CONTROLLER_MODE.name, qos_profiles.publisher_qos(topics.CONTROLLER_MODE)
        )
        # raw: the CDR bytes, decoded by fsm_msgs_py.cdr (the hot path, see cdr.py)
        self.create_subscription(
            Vector3Stamped,
            topics.MEASURED.name,
            self._on_measured,
            qos_profiles.subscriber_qos(topics.MEASURED, lossless=reliable),
            raw=True,
        )
        self.cmd_codec = cdr.Vector3Codec(ACTUATOR_FRAME)
        self.state_codec = cdr.ControllerStateCodec()
        self.create_subscription(
            Vector3Stamped,
            topics.REFERENCE.name,
            self._on_reference,
            qos_profiles.subscriber_qos(topics.REFERENCE, lossless=reliable),
        )
        self.reliable = reliable
        self.sub_accel = None
        self.readings: dict[int, tuple[float, float] | None] = {}  # stamp -> (x, y) or invalid
        self.latest_reading: tuple[int, tuple[float, float] | None] | None = None
        self.parked = None
        self.rejected_accels = 0
        self.wrong_frame_accels = 0
        self.malformed_accels = 0
        self.missing_accels = 0
        self.accel_ok = True
        if self.config.feedforward.mode != 'none' or bool(values['subscribe_accelerometer']):
            self._subscribe_accelerometer()

        self.reference = np.zeros(2)
        self.stamps = convert.StampSequence(topic=topics.MEASURED.name)
        self.last_stamp = None
        self.last_msg = None
        self.samples = 0
        self.malformed = 0
        self.wrong_frame = 0
        self.stale = 0
        self.rejected_refs = 0
        self.repeats = 0
        self.watchdog_trips = 0
        self.tripped = False
        self.last_valid = np.full(2, time.monotonic())  # per axis
        self.faults = 0
        self.fault: str | None = None
        self.compute = IntervalStats()
        self.period = IntervalStats()
        self._wd_timer = None
        self._start_watchdog_timer()
        # Lossless: every state is built, whoever listens yet. Beside a busy process this
        # node's graph can lag the recorder's by most of a second, and a state not built then
        # is lost although the recorder's gate saw this writer matched; the transient-local
        # history hands them to a reader that matches late. Otherwise only while anyone
        # listens, from the graph (polled off the hot path): a reader sits in the graph
        # before the writer has matched it.
        self.state_wanted = reliable
        if not reliable:
            self._poll_state_listeners()
            self.create_timer(
                0.05, self._poll_state_listeners, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        self._publish_mode()

    def _poll_state_listeners(self) -> None:
        self.state_wanted = lossless.listened(self, self.pub_state, topics.CONTROLLER_STATE.name)

    def _start_watchdog_timer(self) -> None:
        """(Re)create the check timer: its period follows `watchdog_timeout` (a fifth of it)."""
        if self._wd_timer is not None:
            self.destroy_timer(self._wd_timer)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = max(self.watchdog_timeout / 5.0, 1e-3)
        self._wd_period = period
        self._wd_tick = time.monotonic()
        self._wd_timer = self.create_timer(period, self._watchdog, clock=steady)

    # -- parameters ---------------------------------------------------------------------------

    def _validate(self, updates: Mapping[str, Any]) -> str | None:
        if 'deactivate_output' in updates:
            self.deactivate_output = str(updates['deactivate_output'])
        if not self.configured:
            # Each value by its own spec only: several values that must agree (a rate and
            # its filter cutoffs) are set one by one, and configure checks them together.
            specs = {spec.name: spec for spec in self.specs}
            return next(
                (r for n, v in updates.items() if n in specs and (r := check_value(specs[n], v))),
                None,
            )
        local = {k: v for k, v in updates.items() if k in ('watchdog_timeout', 'state_every')}
        core = core_updates(updates)
        with self._lock:
            base = self._pending or self.config
            try:
                new = base.with_updates(core) if core else base
            except ConfigError as exc:
                return str(exc)
            if reason := _node_supports(new):
                return reason
            if 'watchdog_timeout' in local:
                self.watchdog_timeout = float(local['watchdog_timeout'])
                self._start_watchdog_timer()
            if 'state_every' in local:
                self.state_every = int(local['state_every'])
            if core:
                self._pending = new
        return None

    def _start_loader(self) -> None:
        self.destroy_timer(self._loader_timer)
        if self._compiled_ready is None:
            return
        self._loader = threading.Thread(
            target=self._load_compiled,
            args=(self._compiled_ready,),
            name='fsm-compiled-step',
            daemon=True,
        )
        self._loader.start()

    def close(self) -> None:
        """Before the node is destroyed (fsm_runtime.spin): a stop during the compiled step's
        load waits for the load (bounded) rather than finalize the interpreter under a
        thread in the middle of numba's import (seen once: a controller that never exited)."""
        loader = getattr(self, '_loader', None)
        if loader is not None and loader.is_alive():
            loader.join(timeout=LOADER_JOIN_S)
            if loader.is_alive():
                self.get_logger().warning(
                    f'the compiled step is still loading after {LOADER_JOIN_S:g} s; leaving'
                )

    def _load_compiled(self, ready: threading.Event) -> None:
        # The import holds the GIL between its own switch points: a short switch interval
        # for its duration hands the GIL to the control loop within 0.5 ms, not 5 ms, each
        # time the loop wants it (a lock-step plant otherwise waits for the first commands).
        interval = sys.getswitchinterval()
        sys.setswitchinterval(LOAD_SWITCH_INTERVAL_S)
        try:
            seconds = load_compiled()
        except Exception as exc:  # numba missing or broken: numpy goes on
            self.law_engine = f'numpy (compiled step failed: {exc})'
            self.get_logger().warning(f'compiled step unavailable, numpy goes on: {exc}')
            return
        finally:
            sys.setswitchinterval(interval)
        self._compiled_seconds = seconds
        ready.set()

    def _take_compiled(self) -> None:
        """Switch to the compiled step once it is loaded (between two samples)."""
        ready = self._compiled_ready
        if ready is None or not ready.is_set():
            return
        self._compiled_ready = None
        self.switcher.use_compiled()
        self.law_engine = 'compiled'
        self.get_logger().info(
            f'compiled step in use from sample {self.samples} '
            f'(loaded in {self._compiled_seconds:.2f} s)'
        )

    def _apply_pending(self) -> None:
        if self._compiled_ready is not None:
            self._take_compiled()
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return
        old_mode = self.config.mode
        self.switcher.configure(pending)
        self.config = pending
        if pending.feedforward.mode != 'none' and self.sub_accel is None:
            self._subscribe_accelerometer()
        if pending.mode != old_mode:
            self.get_logger().info(f'mode {old_mode} -> {pending.mode} at sample {self.samples}')
            self._publish_mode()

    def _publish_mode(self) -> None:
        self.pub_mode.publish(String(data=self.config.mode))

    # -- data ---------------------------------------------------------------------------------

    def _on_reference(self, msg: Vector3Stamped) -> None:
        try:
            _, ref = convert.vector3_to_array(msg, what='reference')
        except ContractError:
            self.rejected_refs += 1
            return
        self.reference = ref

    # -- accelerometer ------------------------------------------------------------------------

    def _subscribe_accelerometer(self) -> None:
        msg_type = AccelStamped if self.accel_type == 'accel' else Imu
        self.sub_accel = self.create_subscription(
            msg_type,
            topics.ACCELEROMETER.name,
            self._on_accel,
            qos_profiles.subscriber_qos(topics.ACCELEROMETER, lossless=self.reliable),
            raw=True,
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(max(self.accel_timeout / 2.0, 1e-3), self._unpark_stale, clock=steady)
        self.get_logger().info(
            f'feedforward input: {topics.ACCELEROMETER.name} ({msg_type.__name__}), '
            f'sync {self.accel_sync}'
        )

    def _on_accel(self, data: bytes) -> None:
        try:
            if self.accel_type == 'accel':
                stamp, x, y, _, _ = cdr.decode_accel_unchecked(
                    data, 'accelerometer', self.accel_frame
                )
            else:
                stamp, x, y = cdr.decode_imu_accel_unchecked(data, 'imu', self.accel_frame)
        except FrameError as exc:
            self.wrong_frame_accels += 1
            if self.wrong_frame_accels == 1:
                self.get_logger().warning(f'dropping accelerometer readings: {exc}')
            try:
                stamp = cdr.header_stamp(data)
            except (ContractError, IndexError):
                return
            reading: tuple[float, float] | None = None
        except ContractError:
            self.malformed_accels += 1
            return
        else:
            # the guard of a measurement: finite, physically possible
            ok = abs(x) <= ACCEL_LIMIT and abs(y) <= ACCEL_LIMIT
            if not ok:
                self.rejected_accels += 1
            reading = (x, y) if ok else None
        self.latest_reading = (stamp, reading)
        if self.accel_sync == 'stamp':
            self.readings[stamp] = reading
            if len(self.readings) > 64:  # readings nobody asked for (a measurement lost)
                for old in sorted(self.readings)[:-32]:
                    del self.readings[old]
            parked = self.parked
            if parked is not None and cdr.header_stamp(parked[0]) == stamp:
                self.parked = None
                self._on_measured(parked[0])

    def _reading_for(self, stamp: int) -> tuple[bool, tuple[float, float] | None]:
        """(wait, reading): the reading for the measurement of `stamp`, or wait for it."""
        if self.sub_accel is None or self.config.feedforward.mode == 'none':
            return False, None
        if self.accel_sync == 'stamp':
            if stamp in self.readings:
                for old in [s for s in self.readings if s <= stamp]:
                    reading = self.readings.pop(old)
                return False, reading
            # a reading is due when a publisher is matched: wait for it (bounded)
            return self.sub_accel.get_publisher_count() > 0, None
        latest = self.latest_reading
        if latest is None:
            return False, None
        age_ns = stamp - latest[0]
        if abs(age_ns) > self.accel_timeout * 1e9:
            return False, None
        return False, latest[1]

    def _take_queued_accels(self) -> None:
        """Serve the readings already delivered but not yet taken. The executor serves each
        ready subscription once per wait, timers first and the measurement before the
        accelerometer, so on a busy computer a reading can sit queued behind a newer
        measurement or a stale check that would give its sample up for missing."""
        sub = self.sub_accel
        if sub is None:
            return
        queued = []
        try:
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                    queued.append(taken[0])
        except InvalidHandle:  # shutting down
            return
        for data in queued:
            self._on_accel(data)

    def _unpark_stale(self) -> None:
        if self.parked is not None:
            self._take_queued_accels()
        parked = self.parked
        if parked is not None and time.monotonic() - parked[1] > self.accel_timeout:
            self.parked = None
            self.missing_accels += 1
            self._on_measured(parked[0], give_up=True)

    def _on_measured(self, data: bytes, give_up: bool = False) -> None:
        if not self.active:
            self.inactive_samples += 1  # an inactive controller publishes no command
            return
        if self.parked is not None and not give_up:
            self._take_queued_accels()  # its reading may be queued behind this measurement
        parked = self.parked
        if parked is not None and not give_up:
            # a newer measurement: the parked one stops waiting for its reading (in order)
            self.parked = None
            self.missing_accels += 1
            self._on_measured(parked[0], give_up=True)
        t0 = time.perf_counter()
        try:
            # NaN/Inf pass here on purpose: the law holds its last good command and counts them
            stamp, x, y_ = cdr.decode_vector3_unchecked(data, 'measured', self.frame)
        except FrameError as exc:
            self.wrong_frame += 1
            if self.wrong_frame == 1:
                self.get_logger().error(f'dropping measurements: {exc}')
            return
        except ContractError:
            self.malformed += 1
            return
        y = np.array((x, y_))
        if stamp == self.last_stamp and self.last_msg is not None:
            self.repeats += 1  # re-sent sample: answer again, do not step twice
            # ... and a live plant: one paused for a slow reader re-sends while it waits
            now = time.monotonic()
            if abs(x) <= MEASUREMENT_LIMIT:
                self.last_valid[0] = now
            if abs(y_) <= MEASUREMENT_LIMIT:
                self.last_valid[1] = now
            self.pub_cmd.publish(self.last_msg)
            return
        reading: tuple[float, float] | None = None
        if not self.tripped:
            self._apply_pending()  # before the reading: a feedforward switched on uses it
        if not give_up and not self.tripped:
            wait, reading = self._reading_for(stamp)
            if wait:
                self._take_queued_accels()
                wait, reading = self._reading_for(stamp)
            if wait:
                self.parked = (data, time.monotonic())  # until its reading comes (bounded)
                return
        try:
            self.stamps.check(stamp)
        except ContractError:
            self.stale += 1
            return
        # What the law accepts (finite, within MEASUREMENT_LIMIT), per axis: a sensor stuck on
        # a finite but impossible value must trip the watchdog too, not freeze the command.
        # (plain floats: cheaper than numpy on two values, on the 5-kHz path; NaN fails <=)
        ok_x = abs(x) <= MEASUREMENT_LIMIT
        ok_y = abs(y_) <= MEASUREMENT_LIMIT
        now = time.monotonic()
        if ok_x:
            self.last_valid[0] = now
        if ok_y:
            self.last_valid[1] = now
        if self.tripped and ok_x and ok_y:
            self.tripped = False
            self.get_logger().info('measurements resumed: watchdog cleared')
        law = self.switcher.law
        self.accel_ok = reading is not None
        if self.tripped:
            u = np.zeros(2)  # until every axis is valid again
        else:
            try:
                self._apply_pending()
                if self.prime and ok_x and ok_y:
                    # activation: continue from what the actuator has, no jump (bumpless)
                    self.switcher.start_from(y, self.reference, self.held)
                    self.prime = False
                    self.get_logger().info(f'commanding from the measurement stamped {stamp} ns')
                law = self.switcher.law
                accel = None if reading is None else np.asarray(reading)
                u = self.switcher.step(y, self.reference, accel=accel)
                self.fault = None
            except Exception as exc:  # whatever the law raises, 0 V goes out
                u = np.zeros(2)
                self.faults += 1
                if self.fault is None:
                    self.get_logger().error(f'control law failed, command 0 V: {exc}')
                self.fault = str(exc)
        out = self.cmd_codec.encode(float(u[0]), float(u[1]), stamp, 'command')
        self.pub_cmd.publish(out)
        self.last_stamp = stamp
        self.time_base = stamp
        self.last_msg = out
        self.samples += 1
        # Only built when someone listens: it is a second message per sample on the hot path.
        if self.state_every and self.samples % self.state_every == 0 and self.state_wanted:
            err = np.nan_to_num(law.last_error)
            vel = law.velocity_estimate
            dist = law.disturbance_estimate
            self.pub_state.publish(
                self.state_codec.encode(
                    stamp,
                    self.state_label(law.mode),
                    law.mode_id,
                    (float(err[0]), float(err[1])),
                    (float(vel[0]), float(vel[1])),
                    (float(dist[0]), float(dist[1])),
                )
            )
        self.compute.add(time.perf_counter() - t0)
        self.period.tick(t0)

    def state_label(self, mode: str) -> str:
        """The mode entry of controller/state: the mode, or <mode>+<feedforward> while a
        feedforward is configured (a recording then tells its samples apart)."""
        ff = self.config.feedforward.mode
        return mode if ff == 'none' else f'{mode}+{ff}'

    def _watchdog(self) -> None:
        if not self.active:
            return  # nothing is commanded: nothing to guard
        now = time.monotonic()
        last_tick, self._wd_tick = self._wd_tick, now
        if self.tripped or now - self.last_valid.min() <= self.watchdog_timeout:
            return
        if now - last_tick > 2.0 * self._wd_period:
            # This timer itself ran late: the process was starved, and measurements may be
            # waiting behind it in the executor. Judge on the next, punctual tick.
            return
        if self.samples == 0 and self.last_stamp is None:
            return  # nothing to guard yet: the plant has not started
        self.tripped = True
        self.watchdog_trips += 1
        self.switcher.reset()
        self.stamps.reset()  # a restarted plant starts its clock again
        self.last_stamp = None
        self.last_msg = None
        self.pub_cmd.publish(self.cmd_codec.encode(0.0, 0.0, self.time_base))
        self.get_logger().error(
            f'no valid measurement for {self.watchdog_timeout * 1e3:g} ms: command 0 V'
        )
        self.diag.publish()

    def _diagnostics(self) -> tuple[int, str, dict[str, Any]]:
        state = 'active' if self.active else 'inactive' if self.configured else 'unconfigured'
        if not self.configured:
            values: dict[str, Any] = {'lifecycle': state, 'configure_error': self.config_error}
            if self.config_error:
                return ERROR, f'unconfigured: {self.config_error}', values
            return OK, 'unconfigured: waiting for configure', values
        if not self.active:
            values = {
                'lifecycle': state,
                'mode': self.config.mode,
                'inactive_samples': self.inactive_samples,
                'held_output': f'{self.held[0]:.6g}, {self.held[1]:.6g}',
            }
            return OK, 'inactive: publishing no command', values
        st = self.switcher.law.stats
        values = {
            'lifecycle': state,
            'mode': self.config.mode,
            'samples': self.samples,
            'watchdog': 'tripped' if self.tripped else 'ok',
            'watchdog_trips': self.watchdog_trips,
            'law_faults': self.faults,
            'rejected_inputs': st.rejected_inputs,
            'held_outputs': st.held_outputs,
            'malformed_messages': self.malformed,
            'wrong_frame_messages': self.wrong_frame,
            'stale_stamps': self.stale,
            'repeated_samples': self.repeats,
            'rejected_references': self.rejected_refs,
            'saturated_samples': st.saturated_samples,
            'mode_switches': self.switcher.switches,
            'law_engine': self.law_engine,
            'feedforward': self.config.feedforward.mode,
            'feedforward_level': self.switcher.feedforward.level,
            'feedforward_dropouts': self.switcher.feedforward.dropouts,
            'rejected_accels': self.rejected_accels,
            'wrong_frame_accels': self.wrong_frame_accels,
            'malformed_accels': self.malformed_accels,
            'missing_accels': self.missing_accels,
            **self.period.summary('period'),
            **self.compute.summary('compute'),
        }
        if self.tripped:
            return ERROR, 'watchdog: no valid measurement, command 0 V', values
        if self.fault is not None:
            return ERROR, f'control law failed, command 0 V: {self.fault}', values
        if st.rejected_inputs or self.malformed or self.wrong_frame:
            return WARN, 'rejected inputs (held last good command)', values
        if self.config.feedforward.mode != 'none' and not self.accel_ok:
            return WARN, 'feedforward dropped out: no valid accelerometer reading', values
        return OK, f'running {self.config.mode}', values


def main(args: list[str] | None = None) -> int:
    """Entry point (`fsm-controller`, `ros2 run fsm_control controller`)."""
    return spin.run(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
