"""`fsm-demo`: the paper's experiment through the ROS 2 graph, end to end.

    fsm-demo [--quick] [--out DIR] [--json PATH]

It launches the plant simulator, vibration source, controller and recorder as separate
processes in lock-step, runs a static phase and a vibration phase, switches the controller
PID -> DOB -> ARC in each through the parameter services (what `ros2 param set` does),
records one bag, analyses it, prints Tables 2 and 3 beside the paper with the ratios, writes
figures and a report under `runs/<timestamp>/`, and stops everything cleanly (Ctrl-C too:
the bag is closed and still analysed).

Agreement with the offline engine: the same schedule (switch samples from the bag, the
recorded base acceleration as the disturbance) re-run by `fsm_analysis.engine` gives the
same tables; the demo prints the largest deviation.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from fsm_bringup.launch import (
    START_TIMEOUT_S,
    STOP_TIMEOUT_S,
    Graph,
    check_bag,
    expected_streams,
    gate_recorder,
)
from fsm_bringup.paramfile import node_params, to_ros_yaml
from fsm_msgs_py.commandline import EXIT_USAGE, Parser, UsageError
from fsm_msgs_py.commandline import error as commandline_error

MODES = ('pid', 'dob', 'arc')
CONDITIONS = ('static', 'vibration')
#: The last segment: ARC with the adaptive accelerometer feedforward, from zero weights.
FEEDFORWARD = 'arc+adaptive'


@dataclass(frozen=True, kw_only=True)
class Plan:
    """Segment length and settling time (simulated seconds)."""

    segment_s: float
    settle_s: float
    #: The feedforward segment is longer: the adaptive filter learns from zero weights.
    feedforward_s: float

    @property
    def segments(self) -> list[tuple[str, str]]:
        """(condition, label) in run order: label = mode, or <mode>+<feedforward>."""
        return [(c, m) for c in CONDITIONS for m in MODES] + [('vibration', FEEDFORWARD)]

    @property
    def lengths_s(self) -> list[float]:
        """Simulated length of each segment."""
        return [self.feedforward_s if '+' in m else self.segment_s for _, m in self.segments]

    @property
    def total_s(self) -> float:
        """Simulated length of the run."""
        return sum(self.lengths_s)


FULL = Plan(segment_s=3.0, settle_s=0.5, feedforward_s=4.0)
QUICK = Plan(segment_s=0.5, settle_s=0.15, feedforward_s=1.5)


class Conductor:
    """An rclpy node in the demo process: counts samples, switches modes, shows progress."""

    def __init__(self, namespace: str, rate: float) -> None:
        import rclpy
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.parameter_client import AsyncParameterClient

        from fsm_msgs_py import topics
        from fsm_msgs_py.convert import time_to_ns
        from fsm_runtime import qos_profiles

        if not rclpy.ok():
            from rclpy.signals import SignalHandlerOptions

            # the demo handles Ctrl-C itself (stop the graph, keep the bag, analyse it)
            rclpy.init(args=['fsm_demo'], signal_handler_options=SignalHandlerOptions.NO)
        self.rclpy = rclpy
        self.node = rclpy.create_node('fsm_demo', start_parameter_services=False)
        self.rate = rate
        self.sample = -1
        self._time_to_ns = time_to_ns
        ns = '/' + namespace.strip('/')
        self.node.create_subscription(
            Vector3Stamped,
            f'{ns}/{topics.MEASURED.name}',
            self._on_measured,
            qos_profiles.STREAM_SUB_SENSOR,
        )
        self.controller = AsyncParameterClient(self.node, f'{ns}/controller')
        self.vibration = AsyncParameterClient(self.node, f'{ns}/vibration')
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        while not self.stop.is_set():
            try:
                self.rclpy.spin_once(self.node, timeout_sec=0.05)
            except ExternalShutdownException:
                return

    def _on_measured(self, msg: Any) -> None:
        k = round(self._time_to_ns(msg.header.stamp) * self.rate * 1e-9)
        with self.lock:
            self.sample = max(self.sample, k)

    def current(self) -> int:
        """Latest sample seen."""
        with self.lock:
            return self.sample

    def set_param(self, client: Any, name: str, value: Any, timeout: float = 10.0) -> None:
        """Set a parameter and wait for the answer; raise with the node's reason."""
        from rclpy.parameter import Parameter

        future = client.set_parameters([Parameter(name, value=value)])
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                msg = f'no answer setting {name}'
                raise RuntimeError(msg)
            time.sleep(0.002)
        result = future.result().results[0]
        if not result.successful:
            msg = f'{name}={value!r} rejected: {result.reason}'
            raise RuntimeError(msg)

    def close(self) -> None:
        """Stop spinning and leave ROS."""
        self.stop.set()
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def _out_dir(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    return Path('runs') / datetime.now(UTC).strftime('%Y%m%d-%H%M%S')


def run_graph(
    out: Path, plan: Plan, *, namespace: str = 'fsm', stream: Any = sys.stdout
) -> dict[str, Any]:
    """Run the schedule through the graph; returns what happened (samples, switches)."""
    from fsm_analysis.scenario import load_scenario

    scenario = load_scenario('paper-vibration')
    per_node = node_params(scenario, mode='pid')
    rate = float(per_node['plant_sim']['rate_hz'])
    # controller, recorder and this process's conductor all see sample 0
    per_node['plant_sim'].update({'duration_s': 0.0, 'wait_for_subscribers': 3})
    per_node['vibration']['wait_for_subscribers'] = 2  # the plant and the recorder
    per_node['vibration']['enabled'] = False
    per_node['controller']['state_every'] = 1
    # the feedforward segment has the reading of every sample from its first one
    per_node['controller']['subscribe_accelerometer'] = True
    per_node['analysis']['output'] = str(out / 'bag')
    # The recorder can be behind when the run ends: it takes the backlog for as long as it
    # makes progress (fsm_bringup.launch.Graph.stop), and the loop nodes wait for its
    # acknowledgements before they leave.
    per_node['analysis']['drain_timeout_s'] = STOP_TIMEOUT_S
    gate_recorder(per_node, namespace, timeout_s=0.5 * START_TIMEOUT_S)
    logs = out / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    params_file = logs / 'params.yaml'
    params_file.write_text(to_ros_yaml(per_node, namespace))
    graph = Graph(
        namespace=namespace,
        params_file=params_file,
        log_dir=logs,
        env={'FSM_ACK_WAIT_S': f'{STOP_TIMEOUT_S:g}'},
    )
    interrupted = {'flag': False}

    def on_signal(signum: int, frame: Any) -> None:
        interrupted['flag'] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    conductor = None
    events: list[dict[str, Any]] = []
    result: dict[str, Any] = {'rate_hz': rate, 'samples': 0, 'events': events}
    try:
        for name in ('analysis', 'vibration', 'controller', 'plant_sim'):
            graph.start(name, sim_time=name == 'analysis')
        print(
            f'graph: {", ".join(f"{c.name} (pid {c.proc.pid})" for c in graph.children)}; logs {logs}',
            file=stream,
            flush=True,
        )
        conductor = Conductor(namespace, rate)
        state, names = graph.wait_running(START_TIMEOUT_S, stop=lambda: interrupted['flag'])
        if state != 'running':
            what = {
                'stopped': 'interrupted',
                'exited': f'{", ".join(names)} stopped during start-up (see {logs})',
                'timeout': f'the graph did not start within {START_TIMEOUT_S:g} s'
                + (f'; never ready: {", ".join(names)}' if names else ''),
            }
            raise RuntimeError(what[state])
        t0 = time.monotonic()
        while conductor.current() < 0:  # the conductor hears the first sample
            if interrupted['flag'] or time.monotonic() - t0 > START_TIMEOUT_S:
                msg = 'interrupted' if interrupted['flag'] else 'no sample reached the demo'
                raise RuntimeError(msg)
            time.sleep(0.02)
        t_start = time.monotonic()
        tty = hasattr(stream, 'isatty') and stream.isatty()
        next_line = 0.0
        for i, (condition, mode) in enumerate(plan.segments):
            if i > 0:
                prev_cond, prev = plan.segments[i - 1]
                if condition != prev_cond:
                    conductor.set_param(conductor.vibration, 'enabled', condition == 'vibration')
                law, _, ff = mode.partition('+')
                if law != prev.partition('+')[0]:
                    conductor.set_param(conductor.controller, 'mode', law)
                if ff != prev.partition('+')[2]:
                    conductor.set_param(conductor.controller, 'feedforward.mode', ff or 'none')
            events.append(
                {'condition': condition, 'mode': mode, 'requested_at_sample': conductor.current()}
            )
            end = round(sum(plan.lengths_s[: i + 1]) * rate)
            while conductor.current() < end:
                if interrupted['flag']:
                    msg = 'interrupted'
                    raise KeyboardInterrupt(msg)
                if graph.alive() != graph.children:
                    dead = [c.name for c in graph.children if c.proc.poll() is not None]
                    msg = f'{", ".join(dead)} stopped unexpectedly (see {logs})'
                    raise RuntimeError(msg)
                k = conductor.current()
                wall = time.monotonic() - t_start
                line = (
                    f'  {condition:9s} {mode.upper():4s} sim {k / rate:6.2f} s / '
                    f'{plan.total_s:.1f} s   {k / max(wall, 1e-9):6.0f} samples/s'
                )
                if tty:
                    print(f'\r{line} ', end='', file=stream, flush=True)
                elif time.monotonic() >= next_line:  # a log, not a terminal: a line every 2 s
                    print(line, file=stream, flush=True)
                    next_line = time.monotonic() + 2.0
                time.sleep(0.1)
        if tty:
            print(file=stream)
        result.update(samples=conductor.current(), interrupted=False)
        return result
    except KeyboardInterrupt:
        print(
            '\ninterrupted: stopping the graph, the bag is closed cleanly', file=stream, flush=True
        )
        result.update(samples=conductor.current() if conductor else 0, interrupted=True)
        return result
    finally:
        if conductor is not None:
            conductor.close()
        codes = graph.stop(STOP_TIMEOUT_S)
        print(
            'stopped: '
            + ', '.join(
                f'{c.name} ({codes[c.name]}{", killed" if c.killed else ""})'
                for c in graph.children
            ),
            file=stream,
            flush=True,
        )
        check = check_bag(
            out / 'bag',
            recorder=graph.child('analysis'),
            namespace=namespace,
            streams=expected_streams(per_node, namespace),
        )
        for line in check.lines:
            print(line, file=stream, flush=True)
        result['bag_complete'] = check.complete
        for s, h in old.items():
            signal.signal(s, h)


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface."""
    p = Parser(prog='fsm-demo', description=__doc__.split('\n\n')[0])
    p.add_argument(
        '--quick',
        action='store_true',
        help=f'{QUICK.segment_s:g} s segments instead of {FULL.segment_s:g} s',
    )
    p.add_argument('--out', default=None, help='output folder (default runs/<timestamp>)')
    p.add_argument('--json', default=None, help='write the tables (and the bag path) as JSON')
    p.add_argument('--namespace', default='fsm')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        commandline_error('fsm-demo', f'{exc} (see fsm-demo --help)')
        return EXIT_USAGE
    plan = QUICK if args.quick else FULL
    out = _out_dir(args.out)
    # Refuse before anything is written: an earlier run's bag, logs and report stay intact.
    taken = [n for n in ('bag', 'logs', 'report.md') if (out / n).exists()]
    if taken:
        print(
            f'fsm-demo: {out} already holds a run ({", ".join(taken)}); choose a new --out',
            file=sys.stderr,
        )
        return 2
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    print(
        f'fsm-demo: {len(plan.segments)} segments, {plan.total_s:g} s simulated '
        f'({", ".join(f"{c}/{m}" for c, m in plan.segments)}) -> {out}',
        flush=True,
    )
    try:
        run = run_graph(out, plan, namespace=args.namespace)
    except RuntimeError as exc:
        print(f'fsm-demo: {exc}', file=sys.stderr)
        return 1
    from fsm_bringup.demo_report import report

    doc = report(out, plan, run)
    doc['wall_time_s'] = time.monotonic() - t0
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2) + '\n')
    print(
        f'fsm-demo: done in {doc["wall_time_s"]:.0f} s; report {out / "report.md"}, bag {out / "bag"}'
    )
    if run['interrupted']:
        return 130
    return 0 if run.get('bag_complete') else 1


if __name__ == '__main__':
    raise SystemExit(main())
