"""Create a node, spin it, leave cleanly: the life cycle every node of the suite shares.

Nodes leave on SIGINT or SIGTERM with exit code 0 after their own cleanup (the recorder
closes its bag there); a clear refusal (invalid parameters) exits 2 with the reason, an
unexpected failure 1.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from fsm_runtime import declare, lossless, realtime, shim
from fsm_runtime.errors import NodeRuntimeError

__all__ = ['LINGER_S', 'make_executor', 'run']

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


#: The suite's Fast DDS defaults (fast heartbeats: see the file's comment).
FASTDDS_PROFILE = Path(__file__).with_name('fastdds.xml')


def use_middleware_defaults() -> None:
    """Point Fast DDS at the suite's defaults, unless the user chose a profiles file."""
    for name in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        if os.environ.get(name):
            return
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)


def usage(prog: str, node_factory: Callable[[], Node]) -> str:
    """What `--help` prints: a node takes only ROS arguments."""
    doc = (node_factory.__doc__ or '').strip().split('\n')[0]
    return (
        f'usage: {prog} [--ros-args [-r __ns:=/fsm] [-r FROM:=TO] [-p NAME:=VALUE] '
        '[--params-file FILE]]\n\n'
        f'{doc}\n\n'
        'A ROS 2 node: its parameters are listed in docs/parameters.md (also '
        '`fsm-ctl list NODE` while it runs). It leaves on SIGINT or SIGTERM (exit 0); '
        'invalid parameters end it with the reason (exit 2).'
    )


def run(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin until SIGINT/SIGTERM or `rclpy.shutdown()`, clean up, exit 0.

    The node may define `close()` (called once, before the node is destroyed) and
    `finished` (a threading.Event; when set the node leaves on its own). Every node gets the
    `rt.*` parameters (`fsm_runtime.realtime`), applied once it and its executor exist.
    """
    argv = list(sys.argv if args is None else args)
    own = argv[1 : argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if '-h' in own or '--help' in own:
        print(usage(Path(argv[0]).name, node_factory))
        return 0
    use_middleware_defaults()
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
    if shim.stop_requested():  # Ctrl-C while the node was still importing: do not start
        rclpy.try_shutdown()
        return 0
    node = None
    code = 0
    try:
        node = node_factory()
        rt = realtime.config_from_params(
            declare.declare(node, realtime.SPECS, checked=realtime.SPECS)
        )
        executor = make_executor()
        executor.add_node(node)
        if rt.requested:  # every middleware thread exists now, and start-up garbage is done
            node.get_logger().info('real time: ' + ', '.join(realtime.apply(rt)))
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
    except (SystemExit, NodeRuntimeError) as exc:  # a clear refusal (parameters, privileges)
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
            lossless.wait_for_acks(node, lossless.ack_wait_s(node))
            node.destroy_node()
        rclpy.try_shutdown()
        for sig in (signal.SIGINT, signal.SIGTERM):  # rclpy's shutdown may have restored its own
            signal.signal(sig, signal.SIG_IGN)
    return code
