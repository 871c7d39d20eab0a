"""`fsm-ctl`: switch the law and get/set parameters through the parameter services.

    fsm-ctl mode arc                      # = ros2 param set /fsm/controller mode arc
    fsm-ctl get controller pid.p
    fsm-ctl set controller arc.k 0.9
    fsm-ctl list controller
    fsm-ctl lifecycle controller activate # = ros2 lifecycle set /fsm/controller activate
    fsm-ctl lifecycle controller state

NODE is a node name under --namespace (default /fsm) or a fully qualified name. A rejected
set exits with code 1 and prints the node's reason.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import yaml

from fsm_msgs_py.commandline import EXIT_USAGE, Parser, UsageError, positive
from fsm_msgs_py.commandline import error as commandline_error

EXIT_REJECTED = 1
EXIT_UNREACHABLE = 3


def _value_of(pv: Any) -> Any:
    from rclpy.parameter import parameter_value_to_python

    return parameter_value_to_python(pv)


#: rcl_interfaces ParameterType of the arrays (byte .. string). An array declared without a
#: value (e.g. `resonance_hz`) reads back as NOT_SET; it is shown and typed as [].
ARRAY_TYPES: frozenset[int] = frozenset({5, 6, 7, 8, 9})


def _coerce(text: str, current: Any) -> Any:
    """Parse `text` (YAML) and match the type of the current value."""
    value = yaml.safe_load(text)
    if isinstance(current, bool):
        if not isinstance(value, bool):
            msg = f'expected true/false, got {text!r}'
            raise ValueError(msg)
        return value
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(current, float) and isinstance(value, str):
        # YAML 1.1 reads 1e9, nan and inf as strings; as a number they reach the node, which
        # gives the reason it rejects a non-finite or out-of-range value.
        with contextlib.suppress(ValueError):
            return float(text)
    if isinstance(current, list) and isinstance(value, list):
        numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        # an unset array (current []) is taken as the suite's arrays are: doubles
        if (current and isinstance(current[0], float)) or (not current and numbers):
            return [float(v) for v in value]
        return value
    if isinstance(current, str) and not isinstance(value, str):
        return str(text)
    return value


#: lifecycle_msgs/Transition ids of the transitions a user asks for by name.
TRANSITIONS = {'configure': 1, 'cleanup': 2, 'activate': 3, 'deactivate': 4}
#: Shutdown is a different transition from each primary state.
SHUTDOWN = {'unconfigured': 5, 'inactive': 6, 'active': 7}


def _target(namespace: str, node_name: str) -> str:
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    return node_name if node_name.startswith('/') else f'{ns}/{node_name}'


@contextlib.contextmanager
def _session() -> Iterator[Any]:
    """The command's one rclpy node (no parameter services of its own), ended on exit."""
    import rclpy

    rclpy.init(args=['fsm_ctl'])
    node = rclpy.create_node('fsm_ctl', start_parameter_services=False)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


#: A parameter request unanswered this long is sent again (DDS can lose the first request
#: or its response while the service's reader and writer still match the client's).
RESEND_S = 2.0


def _answer(
    node: Any, send: Callable[[], Any], target: str, timeout: float, *, resend: bool
) -> Any:
    """The result of the service call `send()` starts, or exit EXIT_UNREACHABLE when `target`
    does not answer within `timeout`; `resend` (idempotent requests only) calls `send()`
    again every RESEND_S meanwhile."""
    import rclpy

    deadline = time.monotonic() + timeout
    while True:
        future = send()
        left = deadline - time.monotonic()
        rclpy.spin_until_future_complete(
            node, future, timeout_sec=max(0.0, min(left, RESEND_S) if resend else left)
        )
        if future.done() and future.result() is not None:
            return future.result()
        if not resend or time.monotonic() >= deadline:
            print(f'fsm-ctl: {target} did not answer', file=sys.stderr)
            raise SystemExit(EXIT_UNREACHABLE)


def _lifecycle(args: argparse.Namespace) -> int:
    """`fsm-ctl lifecycle NODE ACTION`: one transition, or the state, through the services."""
    from lifecycle_msgs.srv import ChangeState, GetState

    target = _target(args.namespace, args.node)
    with _session() as node:
        get = node.create_client(GetState, f'{target}/get_state')
        change = node.create_client(ChangeState, f'{target}/change_state')
        if not (
            get.wait_for_service(timeout_sec=args.timeout)
            and change.wait_for_service(timeout_sec=args.timeout)
        ):
            print(
                f'fsm-ctl: node {target} is not reachable (no lifecycle services within '
                f'{args.timeout:g} s: not a managed node?)',
                file=sys.stderr,
            )
            return EXIT_UNREACHABLE

        def call(client: Any, request: Any) -> Any:
            # once: a transition sent twice could be taken twice
            return _answer(
                node, lambda: client.call_async(request), target, args.timeout, resend=False
            )

        state = call(get, GetState.Request()).current_state.label
        if args.action == 'state':
            print(state)
            return 0
        request = ChangeState.Request()
        if args.action == 'shutdown':
            if state not in SHUTDOWN:
                print(f'fsm-ctl: {target} is {state}: no shutdown from there', file=sys.stderr)
                return EXIT_REJECTED
            request.transition.id = SHUTDOWN[state]
        else:
            request.transition.id = TRANSITIONS[args.action]
        ok = call(change, request).success
        now = call(get, GetState.Request()).current_state.label
        if not ok:
            print(
                f'fsm-ctl: {target} refused {args.action} (from {state}, now {now}; '
                'its log says why)',
                file=sys.stderr,
            )
            return EXIT_REJECTED
        print(f'{target}: {state} -> {now}')
        return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    p = Parser(prog='fsm-ctl', description=__doc__.split('\n\n')[0])
    # The options are accepted before and after the sub-command (`fsm-ctl mode arc --timeout 2`).
    common = Parser(add_help=False)
    common.add_argument('--namespace', default=argparse.SUPPRESS)
    common.add_argument(
        '--timeout', type=positive, default=argparse.SUPPRESS, help='seconds to wait for the node'
    )
    p.add_argument('--namespace', default='/fsm')
    p.add_argument('--timeout', type=positive, default=10.0, help='seconds to wait for the node')
    sub = p.add_subparsers(dest='cmd', required=True)
    m = sub.add_parser('mode', help='switch the controller law', parents=[common])
    m.add_argument('mode')
    g = sub.add_parser('get', parents=[common])
    g.add_argument('node')
    g.add_argument('param')
    s = sub.add_parser('set', parents=[common])
    s.add_argument('node')
    s.add_argument('param')
    s.add_argument('value')
    ls = sub.add_parser('list', parents=[common])
    ls.add_argument('node')
    lc = sub.add_parser(
        'lifecycle', help='drive a managed node (lifecycle_msgs services)', parents=[common]
    )
    lc.add_argument('node')
    lc.add_argument('action', choices=(*TRANSITIONS, 'shutdown', 'state'))
    try:
        args = p.parse_args(argv)
    except UsageError as exc:
        commandline_error('fsm-ctl', f'{exc} (see fsm-ctl --help)')
        return EXIT_USAGE
    if args.cmd == 'lifecycle':
        return _lifecycle(args)

    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    param: Any
    text: Any
    if args.cmd == 'mode':
        node_name, param, text = 'controller', 'mode', args.mode
    else:
        node_name = args.node
        param = getattr(args, 'param', None)
        text = getattr(args, 'value', None)
    target = _target(args.namespace, node_name)
    with _session() as node:
        client = AsyncParameterClient(node, target)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(
                f'fsm-ctl: node {target} is not reachable (no parameter services within {args.timeout:g} s)',
                file=sys.stderr,
            )
            return EXIT_UNREACHABLE

        def call(send: Callable[[], Any]) -> Any:
            # gets, lists and sets to a value are idempotent: sent again while unanswered
            return _answer(node, send, target, args.timeout, resend=True)

        def current_of(name: str) -> tuple[bool, Any]:
            """(exists, value); a declared parameter without a value (an empty array) is []."""
            got = call(lambda: client.get_parameters([name])).values
            if got and got[0].type != 0:
                return True, _value_of(got[0])
            desc = call(lambda: client.describe_parameters([name])).descriptors
            if desc and desc[0].type in ARRAY_TYPES:
                return True, []
            return False, None

        if args.cmd == 'list':
            res = call(lambda: client.list_parameters([], 0))
            try:
                for n in sorted(res.result.names):
                    print(f'{n}: {current_of(n)[1]!r}', flush=True)
            except BrokenPipeError:  # `fsm-ctl list NODE | head`: the reader left
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        exists, current = current_of(param)
        if not exists:
            print(f'fsm-ctl: {target} has no parameter {param!r}', file=sys.stderr)
            return EXIT_REJECTED
        if args.cmd == 'get':
            print(current)
            return 0
        try:
            value = _coerce(text, current)
        except (ValueError, yaml.YAMLError) as exc:
            print(f'fsm-ctl: bad value for {param}: {exc}', file=sys.stderr)
            return EXIT_REJECTED
        result = call(lambda: client.set_parameters([Parameter(param, value=value)])).results[0]
        if not result.successful:
            print(f'fsm-ctl: {target} rejected {param}={text}: {result.reason}', file=sys.stderr)
            return EXIT_REJECTED
        print(f'{target}: {param} = {value!r}')
        return 0


if __name__ == '__main__':
    raise SystemExit(main())
