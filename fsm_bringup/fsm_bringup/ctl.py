"""`fsm-ctl`: switch the law and get/set parameters through the parameter services.

    fsm-ctl mode arc                      # = ros2 param set /fsm/controller mode arc
    fsm-ctl get controller pid.p
    fsm-ctl set controller arc.k 0.9
    fsm-ctl list controller

NODE is a node name under --namespace (default /fsm) or a fully qualified name. A rejected
set exits with code 1 and prints the node's reason.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Sequence
from typing import Any

import yaml

EXIT_REJECTED = 1
EXIT_UNREACHABLE = 3


def _value_of(pv: Any) -> Any:
    from rclpy.parameter import parameter_value_to_python

    return parameter_value_to_python(pv)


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
        if current and isinstance(current[0], float):
            return [float(v) for v in value]
        return value
    if isinstance(current, str) and not isinstance(value, str):
        return str(text)
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser(prog='fsm-ctl', description=__doc__.split('\n\n')[0])
    p.add_argument('--namespace', default='/fsm')
    p.add_argument('--timeout', type=float, default=10.0, help='seconds to wait for the node')
    sub = p.add_subparsers(dest='cmd', required=True)
    m = sub.add_parser('mode', help='switch the controller law')
    m.add_argument('mode')
    g = sub.add_parser('get')
    g.add_argument('node')
    g.add_argument('param')
    s = sub.add_parser('set')
    s.add_argument('node')
    s.add_argument('param')
    s.add_argument('value')
    ls = sub.add_parser('list')
    ls.add_argument('node')
    args = p.parse_args(argv)

    import rclpy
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
    ns = '/' + args.namespace.strip('/') if args.namespace.strip('/') else ''
    target = node_name if node_name.startswith('/') else f'{ns}/{node_name}'
    rclpy.init(args=['fsm_ctl'])
    node = rclpy.create_node('fsm_ctl', start_parameter_services=False)
    try:
        client = AsyncParameterClient(node, target)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(
                f'fsm-ctl: node {target} is not reachable (no parameter services within {args.timeout:g} s)',
                file=sys.stderr,
            )
            return EXIT_UNREACHABLE

        def call(future: Any) -> Any:
            rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
            if not future.done() or future.result() is None:
                print(f'fsm-ctl: {target} did not answer', file=sys.stderr)
                raise SystemExit(EXIT_UNREACHABLE)
            return future.result()

        if args.cmd == 'list':
            res = call(client.list_parameters([], 0))
            names = sorted(res.result.names)
            values = call(client.get_parameters(names)).values
            for n, v in zip(names, values, strict=True):
                print(f'{n}: {_value_of(v)!r}')
            return 0
        got = call(client.get_parameters([param])).values
        if not got or got[0].type == 0:
            print(f'fsm-ctl: {target} has no parameter {param!r}', file=sys.stderr)
            return EXIT_REJECTED
        current = _value_of(got[0])
        if args.cmd == 'get':
            print(current)
            return 0
        try:
            value = _coerce(text, current)
        except (ValueError, yaml.YAMLError) as exc:
            print(f'fsm-ctl: bad value for {param}: {exc}', file=sys.stderr)
            return EXIT_REJECTED
        result = call(client.set_parameters([Parameter(param, value=value)])).results[0]
        if not result.successful:
            print(f'fsm-ctl: {target} rejected {param}={text}: {result.reason}', file=sys.stderr)
            return EXIT_REJECTED
        print(f'{target}: {param} = {value!r}')
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    raise SystemExit(main())
