"""What every node of the suite shares: start-up, clean shutdown, parameters, diagnostics.

Nodes stay thin: they declare parameters from tables (name, default, description, range,
read-only), validate updates in one callback that returns the core's reason on rejection,
publish `/diagnostics`, and leave on SIGINT or SIGTERM with exit code 0 after their own
cleanup (the recorder closes its bag there).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from fsm_msgs_py import entry, qos
from fsm_msgs_py.topics import DIAGNOSTICS

# diagnostic_msgs levels as plain ints (the message constants are bytes)
OK = 0
WARN = 1
ERROR = 2


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One ROS parameter of a node."""

    name: str
    default: Any
    description: str
    unit: str = ''
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False


def _ros_value(value: Any) -> Any:
    """Python value -> a value rclpy accepts with a stable type (tuples become lists)."""
    if isinstance(value, tuple):
        return [float(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return 1e300 if value > 0 else -1e300
    return value


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ParameterDescriptor with description, unit, range and choices.

    The range goes into `additional_constraints` as text rather than into
    `floating_point_range`: rclpy enforces a numeric range before the node's callback, with
    its own generic message, and the contract is that a rejection carries the core's reason
    (e.g. why `dob.q_order` must be at least the plant's relative degree).
    """
    text = spec.description + (f' [{spec.unit}]' if spec.unit else '')
    d = ParameterDescriptor(description=text, read_only=spec.read_only)
    value = _ros_value(spec.default)
    constraints = []
    if spec.min is not None:
        constraints.append(f'>= {spec.min:g}')
    if spec.max is not None:
        constraints.append(f'<= {spec.max:g}')
    if spec.choices:
        constraints.append('one of: ' + ', '.join(spec.choices))
    d.additional_constraints = '; '.join(constraints)
    if isinstance(value, list) and not value:
        d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        d.dynamic_typing = False
    return d


def check_value(spec: ParamSpec, value: Any) -> str | None:
    """Why `value` breaks the spec's range or choices (None if it does not).

    The descriptors carry the ranges only as text (see `descriptor`), so this is where they
    are enforced: at start-up for every parameter, and on every set for the parameters no
    core config validates. NaN fails every range.
    """
    if spec.choices and value not in spec.choices:
        return f'{spec.name} must be one of {", ".join(spec.choices)}, got {value!r}'
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if spec.min is not None and not value >= spec.min:
        return f'{spec.name} must be >= {spec.min:g}, got {value:g}'
    if spec.max is not None and not value <= spec.max:
        return f'{spec.name} must be <= {spec.max:g}, got {value:g}'
    return None


def declare(
    node: Node, specs: Iterable[ParamSpec], *, checked: Iterable[ParamSpec] = ()
) -> dict[str, Any]:
    """Declare every parameter; returns name -> value (overrides from --params-file applied).

    A value of a `checked` spec (the node's own parameters, as in `on_set_parameters`)
    outside its range or choices ends the node (SystemExit with the reason); the others are
    for the node's core config to validate, with its own reasons.
    """
    check = {s.name for s in checked}
    values: dict[str, Any] = {}
    for spec in specs:
        value = _ros_value(spec.default)
        if isinstance(value, list) and not value:
            param = node.declare_parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, descriptor(spec))
        else:
            param = node.declare_parameter(spec.name, value, descriptor(spec))
        got = from_ros(param.value)
        # An empty array parameter reads back as None (no value yet): keep it an empty list.
        values[spec.name] = [] if got is None and isinstance(value, list) else got
        reason = check_value(spec, values[spec.name]) if spec.name in check else None
        if reason:
            msg = f'invalid parameter: {reason}'
            raise SystemExit(msg)
    return values


def from_ros(value: Any) -> Any:
    """rclpy parameter value -> plain Python (arrays become lists, 1e300 becomes inf)."""
    if value is None:
        return None
    if hasattr(value, 'tolist'):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [from_ros(v) for v in value]
    if isinstance(value, float) and abs(value) >= 1e300:
        return math.inf if value > 0 else -math.inf
    return value


Validator = Callable[[Mapping[str, Any]], str | None]


def on_set_parameters(node: Node, validate: Validator, specs: Iterable[ParamSpec] = ()) -> None:
    """Register `validate(updates) -> reason | None`; a reason rejects the whole set.

    `specs` (the node's own parameters, which no core config checks) are range-checked
    first, so `validate` only sees values within them.
    """
    checked = {s.name: s for s in specs}

    def callback(params: Sequence[Parameter]) -> SetParametersResult:
        updates = {p.name: from_ros(p.value) for p in params}
        try:
            reason = next(
                (
                    r
                    for name, value in updates.items()
                    if name in checked and (r := check_value(checked[name], value))
                ),
                None,
            ) or validate(updates)
        except Exception as exc:
            reason = f'{type(exc).__name__}: {exc}'
        if reason:
            node.get_logger().warning(f'rejected {", ".join(updates)}: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)


class Diagnostics:
    """Periodic `/diagnostics` publisher of one node (1 Hz by default)."""

    def __init__(
        self,
        node: Node,
        *,
        name: str,
        collect: Callable[[], tuple[int, str, Mapping[str, Any]]],
        period_s: float = 1.0,
        hardware_id: str = 'fsm',
    ) -> None:
        self.node = node
        self.name = name
        self.hardware_id = hardware_id
        self.collect = collect
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name, qos.EVENTS)
        # Steady clock: under use_sim_time a ROS-time timer would follow the simulation.
        self.timer = node.create_timer(
            period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def publish(self) -> None:
        """Publish one status now."""
        level, message, values = self.collect()
        status = DiagnosticStatus(
            level=bytes([level]),
            name=self.name,
            message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


class IntervalStats:
    """Rolling statistics of intervals or latencies (seconds), last `window` samples."""

    def __init__(self, window: int = 20000) -> None:
        self.samples: deque[float] = deque(maxlen=window)
        self.count = 0
        self._last: float | None = None

    def tick(self, now: float | None = None) -> None:
        """Record the interval since the previous tick."""
        t = time.perf_counter() if now is None else now
        if self._last is not None:
            self.add(t - self._last)
        self._last = t

    def add(self, value: float) -> None:
        """Record one value."""
        self.samples.append(value)
        self.count += 1

    def summary(self, prefix: str) -> dict[str, float]:
        """p50, p99, max, mean in microseconds."""
        if not self.samples:
            return {}
        s = sorted(self.samples)
        n = len(s)
        return {
            f'{prefix}_p50_us': 1e6 * s[n // 2],
            f'{prefix}_p99_us': 1e6 * s[min(n - 1, int(0.99 * n))],
            f'{prefix}_max_us': 1e6 * s[-1],
            f'{prefix}_mean_us': 1e6 * sum(s) / n,
        }


#: How long a node that finished on its own keeps spinning before it exits [s].
LINGER_S = 0.3


def make_executor() -> Any:
    """The executor of the suite's nodes: `FSM_EXECUTOR=single|events` (default events).

    rclpy's EventsExecutor (Jazzy, rclpy.experimental) dispatches each ready entity without
    rebuilding a wait set of every service, timer and QoS event handler per callback, which
    is what dominates a 5 kHz lock-step loop in the SingleThreadedExecutor.
    """
    kind = os.environ.get('FSM_EXECUTOR', 'events')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


#: On shutdown, how long a node waits in all for its reliable readers to acknowledge what it
#: published: a recorder that lags keeps the samples still queued at the writer, and
#: destroying the writer would drop them. Within fsm-launch's share of its 2-s stop budget.
#: A node may set its own `ack_wait_s`; `FSM_ACK_WAIT_S` in the environment overrides both
#: (fsm-demo, whose stop has time, lets a recorder that fell behind take everything).
ACK_WAIT_S = 0.2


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


def _wait_for_acks(node: Node, budget_s: float) -> None:
    deadline = time.monotonic() + budget_s
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0:
            return
        with contextlib.suppress(Exception):  # best effort: a dead context is no reason to fail
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def run(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin until SIGINT/SIGTERM or `rclpy.shutdown()`, clean up, exit 0.

    The node may define `close()` (called once, before the node is destroyed) and
    `finished` (a threading.Event; when set the node leaves on its own).
    """
    argv = list(sys.argv if args is None else args)
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # a missing or unparsable --params-file, a bad remap
        text = ' '.join(str(exc).split())
        print(f'{argv[0]}: cannot start ROS: {text}', file=sys.stderr)
        return 2
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    if entry.stop_requested():  # Ctrl-C while the node was still importing: do not start
        rclpy.try_shutdown()
        return 0
    node = None
    code = 0
    try:
        node = node_factory()
        executor = make_executor()
        executor.add_node(node)
        finished = getattr(node, 'finished', None)
        profile_path = os.environ.get('FSM_PROFILE')
        profiler = None
        if profile_path:  # the ROS wheels re-exec the interpreter, so profile from inside
            import cProfile

            profiler = cProfile.Profile()
            profiler.enable()
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if finished is not None and finished.is_set():
                # A node that ends on its own (the plant at its duration) lingers briefly, so
                # the reliable delivery of its last messages completes before it leaves.
                linger_end = time.monotonic() + LINGER_S
                while time.monotonic() < linger_end and not stop.is_set() and rclpy.ok():
                    executor.spin_once(timeout_sec=0.02)
                break
        if profiler is not None:
            profiler.disable()
            profiler.dump_stats(f'{profile_path}.{node.get_name()}.prof')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:  # a node's own clear refusal (invalid parameters)
        print(f'{argv[0]}: {exc}', file=sys.stderr)
        code = 2
    except Exception as exc:
        print(f'{argv[0]}: {type(exc).__name__}: {exc}', file=sys.stderr)
        if os.environ.get('FSM_DEBUG'):
            traceback.print_exc()
        code = 1
    finally:
        # A terminal's Ctrl-C reaches every process of the group and the launcher then sends
        # SIGINT again: once shutting down, further SIGINT/SIGTERM must not interrupt the
        # cleanup (the recorder closing its bag). A hung node is still stopped by SIGKILL.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                try:
                    close()
                except Exception as exc:
                    print(f'{argv[0]}: cleanup failed: {exc}', file=sys.stderr)
                    code = 1
            _wait_for_acks(node, ack_wait_s(node))
            node.destroy_node()
        rclpy.try_shutdown()
        for sig in (signal.SIGINT, signal.SIGTERM):  # rclpy's shutdown may have restored its own
            signal.signal(sig, signal.SIG_IGN)
    return code
