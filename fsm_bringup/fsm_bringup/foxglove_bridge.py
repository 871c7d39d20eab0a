"""Foxglove bridge node `foxglove_bridge`: live view and live tuning in Foxglove.

Serves the Foxglove WebSocket protocol (foxglove-sdk) on `host:port` (localhost by
default). Every contract topic is a channel with its ROS 2 schema (`ros2msg`, the same text a
bag stores: `fsm_bag.definitions`) and the CDR bytes as they travel (`cdr` encoding): no
decoding or re-encoding in between, which Foxglove and `@foxglove/rosmsg2-serialization`
decode as they decode a bag.

It must not slow the loop. The per-sample streams (measured, command, base_accel,
accelerometer, controller/state, /clock) are sampled, not followed: their readers are
best-effort with a short history (a reliable reader would pace a lock-step plant, see
`fsm_runtime.lossless.Pacer`), exist only while a Foxglove client subscribes the channel,
and are polled `sample_rate_hz` times a second for their newest message -- they belong to a
second node that is never spun, so no callback runs per sample. Low-rate topics (the live
error statistics and spectrum, the latched mode, /diagnostics) are forwarded message by
message. The log time of a message is its header stamp (simulated time in lock-step: the
run's one time base).

Parameters (`Capability.Parameters`): the `target` node's parameters (the controller by
default) appear as `<node>.<name>` in Foxglove's Parameters panel; reads and sets go to that
node's real parameter services, so a refused value comes back unchanged, with the node's
reason as an error status of the protocol.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Sequence
from typing import Any, Final

import foxglove
import rclpy
from foxglove.websocket import Capability, ServerListener, StatusLevel
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from fsm_bag.definitions import lookup_type
from fsm_bringup.foxglove_params import SPECS
from fsm_msgs_py import cdr, convert, topics
from fsm_msgs_py.errors import ContractError
from fsm_runtime import declare, qos_profiles, spin

#: Types without a header: their messages get the run's latest stamp as log time.
UNSTAMPED: Final = frozenset({'std_msgs/msg/String', 'std_msgs/msg/Float64MultiArray'})
#: Sampled (one message per `sample_rate_hz` tick), not forwarded one by one.
SAMPLED: Final = (
    topics.MEASURED,
    topics.REFERENCE,
    topics.COMMAND,
    topics.BASE_ACCEL,
    topics.ACCELEROMETER,
    topics.CONTROLLER_STATE,
    topics.CLOCK,
)
FORWARDED: Final = (
    topics.CONTROLLER_MODE,
    topics.ERROR_STATS,
    topics.ERROR_SPECTRUM,
    topics.DIAGNOSTICS,
)


class _Sampled:
    """A per-sample stream: its channel, and its reader while a client subscribes."""

    def __init__(self, spec: topics.TopicSpec, name: str, channel: Any) -> None:
        self.spec = spec
        self.name = name
        self.channel = channel
        self.cls = convert.message_class(spec)
        self.sub: Any = None


class FoxgloveBridge(Node):
    """The contract topics and the controller's parameters, over the Foxglove protocol."""

    def __init__(self) -> None:
        super().__init__('foxglove_bridge', namespace=topics.DEFAULT_NAMESPACE.strip('/'))
        values = declare.declare(self, SPECS, checked=SPECS)
        self.timeout = float(values['service_timeout_s'])
        ns = self.get_namespace()
        target = str(values['target'])
        self.target = target if target.startswith('/') else topics.resolve(target, ns)
        self.params = AsyncParameterClient(self, self.target)
        # Never spun: the readers of the sampled streams live here and are polled, so no
        # callback runs per sample (see the module docstring).
        self.sampler = rclpy.create_node(
            'foxglove_bridge_sampler', namespace=ns, start_parameter_services=False
        )
        self.lock = threading.Lock()
        self.wanted: set[int] = set()  # channel ids a client subscribes
        self.time_base = 0
        self.stamped: set[int] = set()  # channels whose messages start with a stamp
        self.sampled: dict[int, _Sampled] = {}
        for spec in SAMPLED:
            name = topics.resolve(spec.name, ns)
            s = _Sampled(spec, name, self._channel(spec, name))
            self.sampled[s.channel.id()] = s
        self.forwarded: dict[str, Any] = {}
        self.latched: dict[int, bytes] = {}  # channel id -> last message of a latched topic
        self.resend: set[int] = set()
        for spec in FORWARDED:
            name = topics.resolve(spec.name, ns)
            channel = self._channel(spec, name)
            self.forwarded[name] = channel
            self.create_subscription(
                convert.message_class(spec),
                name,
                self._forwarder(channel, keep=spec.qos == 'latched'),
                qos_profiles.subscriber_qos(spec),
                raw=True,
            )
        self.sent = 0
        self.create_timer(1.0 / float(values['sample_rate_hz']), self._sample)
        self.server = foxglove.start_server(
            name=f'fsm {ns}',
            host=str(values['host']),
            port=int(values['port']),
            capabilities=[Capability.Parameters],
            server_listener=_Listener(self),
            supported_encodings=['cdr'],
        )
        self.get_logger().info(
            f'foxglove bridge ready: ws://{values["host"]}:{self.server.port}, '
            f'{len(self.sampled) + len(self.forwarded)} channels, parameters of {self.target}'
        )

    def _channel(self, spec: topics.TopicSpec, name: str) -> Any:
        mt = lookup_type(spec.type)
        schema = foxglove.Schema(name=mt.name, encoding=mt.encoding, data=mt.definition.encode())
        channel = foxglove.Channel(name, message_encoding='cdr', schema=schema)
        if spec.type not in UNSTAMPED:
            self.stamped.add(channel.id())
        return channel

    def _forwarder(self, channel: Any, *, keep: bool) -> Any:
        def forward(data: bytes) -> None:
            self._forward(channel, data, keep=keep)

        return forward

    def _forward(self, channel: Any, data: bytes, *, keep: bool = False) -> None:
        cid = channel.id()
        if cid in self.stamped:
            with contextlib.suppress(ContractError, IndexError):
                self.time_base = cdr.header_stamp(data)
        if keep:  # a client that subscribes later gets it too, as a ROS latched reader does
            self.latched[cid] = bytes(data)
        channel.log(bytes(data), log_time=self.time_base)
        self.sent += 1

    def _sample(self) -> None:
        with self.lock:
            wanted = set(self.wanted)
            resend, self.resend = self.resend, set()
        for cid in resend:
            channel = next((c for c in self.forwarded.values() if c.id() == cid), None)
            if channel is not None and cid in self.latched:
                channel.log(self.latched[cid], log_time=self.time_base)
        for cid, s in self.sampled.items():
            if cid in wanted and s.sub is None:
                s.sub = self.sampler.create_subscription(
                    s.cls, s.name, lambda _m: None, qos_profiles.STREAM_SUB_SENSOR, raw=True
                )
            elif cid not in wanted and s.sub is not None:
                self.sampler.destroy_subscription(s.sub)
                s.sub = None
            if s.sub is None:
                continue
            newest = None
            while (taken := s.sub.handle.take_message(s.cls, True)) is not None:
                newest = taken[0]
            if newest is not None:
                self._forward(s.channel, newest)

    # -- the Foxglove server's listener (called on its threads) -------------------------------

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.wanted.add(int(channel.id))
            self.resend.add(int(channel.id))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.wanted.discard(int(channel.id))

    def _wait(self, future: Any) -> Any:
        """The result of a request to the target's parameter services (bounded wait)."""
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(self.timeout) or future.result() is None:
            msg = f'{self.target} did not answer within {self.timeout:g} s'
            raise TimeoutError(msg)
        return future.result()

    def _error(self, text: str) -> None:
        self.get_logger().warning(f'foxglove client: {text}')
        self.server.publish_status(text, StatusLevel.Error)

    def _local(self, name: str) -> str | None:
        prefix = f'{self.target}.'
        return name[len(prefix) :] if name.startswith(prefix) else None

    def _ready(self) -> None:
        """A request sent before the client has matched the target's services is lost."""
        if not self.params.wait_for_services(timeout_sec=self.timeout):
            msg = f'{self.target} has no parameter services (not running?)'
            raise TimeoutError(msg)

    def _read(self, names: Sequence[str]) -> list[Any]:
        """The target's parameters `names` (all when empty), as Foxglove parameters."""
        self._ready()
        if not names:
            names = list(self._wait(self.params.list_parameters([], 0)).result.names)
        got = list(self._wait(self.params.get_parameters(list(names))).values)
        if len(got) != len(names):
            # rclpy answers nothing at all if one name has no value yet (an empty `rt.cpus`)
            got = []
            for name in names:
                one = self._wait(self.params.get_parameters([name])).values
                got.append(one[0] if one else None)
        out = []
        for name, pv in zip(names, got, strict=True):
            if pv is None:
                continue
            if pv.type == 0:  # not set (or no such parameter)
                continue
            value = parameter_value_to_python(pv)
            if hasattr(value, 'tolist'):
                value = value.tolist()
            out.append(foxglove.Parameter(f'{self.target}.{name}', value=_plain(value)))
        return out

    def on_get_parameters(
        self, client: Any, param_names: list[str], request_id: str | None = None
    ) -> list[Any]:
        names = [n for p in param_names if (n := self._local(p)) is not None]
        if param_names and not names:
            self._error(
                f'no such parameter: {", ".join(param_names)} (they start with {self.target}.)'
            )
            return []
        try:
            return self._read(names)
        except TimeoutError as exc:
            self._error(str(exc))
            return []

    def on_set_parameters(
        self, client: Any, parameters: list[Any], request_id: str | None = None
    ) -> list[Any]:
        try:
            self._ready()
            known = set(self._wait(self.params.list_parameters([], 0)).result.names)
            for p in parameters:
                name = self._local(p.name)
                if name is None or name not in known:
                    self._error(f'no such parameter: {p.name}')
                    continue
                value = p.get_value()
                try:
                    param = Parameter(name, value=value)
                except TypeError as exc:
                    self._error(f'{p.name}: unsupported value {value!r}: {exc}')
                    continue
                result = self._wait(self.params.set_parameters([param])).results[0]
                if not result.successful:
                    self._error(f'{self.target} refused {name}={value!r}: {result.reason}')
            # what the node holds now: a refused value comes back as it was
            names = [n for p in parameters if (n := self._local(p.name)) is not None and n in known]
            return self._read(names) if names else []
        except TimeoutError as exc:
            self._error(str(exc))
            return []

    def close(self) -> None:
        """Stop the server before the node goes (spin.run calls this once)."""
        self.server.stop()
        self.sampler.destroy_node()


class _Listener(ServerListener):
    """The server's callbacks, handed to the bridge (they run on the server's threads)."""

    def __init__(self, bridge: FoxgloveBridge) -> None:
        self.bridge = bridge

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.bridge.on_subscribe(client, channel)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.bridge.on_unsubscribe(client, channel)

    def on_get_parameters(
        self, client: Any, param_names: list[str], request_id: str | None = None
    ) -> list[Any]:
        return self.bridge.on_get_parameters(client, param_names, request_id)

    def on_set_parameters(
        self, client: Any, parameters: list[Any], request_id: str | None = None
    ) -> list[Any]:
        return self.bridge.on_set_parameters(client, parameters, request_id)


def _plain(value: Any) -> Any:
    """A parameter value Foxglove can carry: integers stay integers, sequences lists."""
    if isinstance(value, tuple):
        return list(value)
    return value


def main(args: list[str] | None = None) -> int:
    """Entry point (`fsm-foxglove-bridge`)."""
    return spin.run(FoxgloveBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
