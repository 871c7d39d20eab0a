"""`fsm-launch`: the whole graph as separate processes, from a ROS 2 parameter file.

    fsm-launch [--params FILE] [--scenario NAME] [--namespace NS] [--record DIR]
               [--duration S] [--time-mode lockstep|realtime] [--mode pid|dob|arc]

Parameters come from a scenario (default paper-vibration) overlaid with `--params FILE`
(standard `--ros-args --params-file` YAML). Every node runs in its own process; the launcher
prints where everything is and stops all of them -- SIGINT first, so each closes cleanly
(the recorder its bag) -- on Ctrl-C, SIGTERM, the end of `--duration`, or when the plant
finishes its simulated duration.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

from fsm_bringup.paramfile import merge, node_params, read_ros_yaml, to_ros_yaml
from fsm_runtime import shim

EXECUTABLES = {
    'plant_sim': 'fsm-plant-sim',
    'vibration': 'fsm-vibration',
    'controller': 'fsm-controller',
    'analysis': 'fsm-analysis-node',
}
# Only the recorder needs ROS time to be simulated time (its log times); the controller and
# the vibration source work from message stamps and /clock directly, so they skip the extra
# /clock subscription of use_sim_time on the 5 kHz path.
SIM_TIME_NODES = ('analysis',)


def executable(name: str) -> str:
    """Console script next to this interpreter (a venv), else on PATH."""
    here = Path(sys.executable).parent / name
    return str(here) if here.exists() else name


#: The recorder and the vibration source are off the lock-step critical path (the vibration
#: source keeps a lead of samples published ahead). On two cores they would otherwise compete
#: with the plant and the controller for the CPU at every sample; a lower priority (raising
#: niceness needs no privilege) lets the scheduler favour the loop.
BACKGROUND_NODES = ('analysis', 'vibration')
BACKGROUND_NICE = int(os.environ.get('FSM_BACKGROUND_NICE', '10'))
#: Stopped after the others, so the bag holds the end of the run and closes completely.
LAST_TO_STOP = ('analysis',)


@dataclass
class Child:
    """One started node."""

    name: str
    proc: subprocess.Popen[bytes]
    log: Path
    handle: IO[bytes] | None = None


@dataclass
class Graph:
    """The running processes of one launch."""

    namespace: str
    params_file: Path
    log_dir: Path
    children: list[Child] = field(default_factory=list)

    def start(self, name: str, extra: Sequence[str] = (), *, sim_time: bool) -> Child:
        """Start node `name` with the parameter file and namespace."""
        log = self.log_dir / f'{name}.log'
        handle = open(log, 'wb')  # noqa: SIM115 - kept open for the child's lifetime
        argv = [
            executable(EXECUTABLES[name]),
            '--ros-args',
            '-r',
            f'__ns:=/{self.namespace.strip("/")}',
            '--params-file',
            str(self.params_file),
        ]
        if sim_time:
            argv += ['-p', 'use_sim_time:=true']
        argv += list(extra)
        # -O drops the type assertions of the generated message setters (hot path).
        env = {**os.environ, 'PYTHONOPTIMIZE': os.environ.get('PYTHONOPTIMIZE', '1')}
        nice = BACKGROUND_NICE if name in BACKGROUND_NODES else 0

        def lower_priority() -> None:  # runs in the child before exec
            if nice:
                os.nice(nice)
            # A Ctrl-C before the interpreter can handle it would kill the child (-2). The mask
            # survives exec; fsm_runtime.shim unblocks once its handlers are in place, and
            # the signal, kept pending, then ends the start-up cleanly.
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})

        proc = subprocess.Popen(
            argv, stdout=handle, stderr=subprocess.STDOUT, env=env, preexec_fn=lower_priority
        )
        child = Child(name=name, proc=proc, log=log, handle=handle)
        self.children.append(child)
        return child

    def alive(self) -> list[Child]:
        """Children still running."""
        return [c for c in self.children if c.proc.poll() is None]

    def stop(self, timeout: float = 1.8) -> dict[str, int]:
        """Stop everything within `timeout`; returns exit codes.

        The loop nodes get SIGINT first, the recorder after them (it keeps recording what is
        still in flight and then closes its bag); whatever has not exited by its share of the
        time gets SIGKILL.
        """
        first = [c for c in self.children if c.name not in LAST_TO_STOP]
        last = [c for c in self.children if c.name in LAST_TO_STOP]
        t0 = time.monotonic()
        # The loop nodes typically leave in 0.6-0.7 s (their ack wait, runtime.ACK_WAIT_S, and
        # rclpy's shutdown); 70 % of the budget leaves them a margin, and the recorder gets
        # the rest, all of it after a quick first group.
        self._stop_group(first, t0 + 0.7 * timeout)
        self._stop_group(last, t0 + timeout)
        for c in self.children:
            if c.handle is not None:
                c.handle.close()
        return {c.name: int(c.proc.returncode) for c in self.children}

    @staticmethod
    def _stop_group(children: list[Child], deadline: float) -> None:
        for c in children:
            if c.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    c.proc.send_signal(signal.SIGINT)
        for c in children:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait(timeout=2.0)


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface."""
    p = argparse.ArgumentParser(prog='fsm-launch', description=__doc__.split('\n\n')[0])
    p.add_argument(
        '--params', type=Path, default=None, help='ROS 2 parameter YAML (overrides the scenario)'
    )
    p.add_argument(
        '--scenario', default='paper-vibration', help='scenario that provides the base parameters'
    )
    p.add_argument(
        '--namespace', default='fsm', help='namespace of every node and topic (default fsm)'
    )
    p.add_argument(
        '--record', type=Path, default=None, help='record a bag into this directory (analysis node)'
    )
    p.add_argument(
        '--duration',
        type=float,
        default=None,
        help='stop everything after this many seconds (wall clock)',
    )
    p.add_argument(
        '--time-mode', choices=('lockstep', 'realtime'), default=None, help='plant time model'
    )
    p.add_argument('--mode', default=None, help='initial control mode')
    p.add_argument('--no-vibration', action='store_true', help='run without the vibration source')
    p.add_argument(
        '--log-dir',
        type=Path,
        default=None,
        help='folder for node logs and the merged parameter file',
    )
    p.add_argument('--quiet', action='store_true', help='print less')
    return p


def prepare(args: argparse.Namespace) -> tuple[dict[str, dict[str, Any]], Path]:
    """Merged parameters and the folder for this launch."""
    from fsm_analysis.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    per_node = node_params(scenario, mode=args.mode, time_mode=args.time_mode or 'lockstep')
    if args.params is not None:
        user = read_ros_yaml(args.params)
        for line in params_warnings(user):
            print(f'fsm-launch: warning: {args.params}: {line}', file=sys.stderr)
        per_node = merge(per_node, user)
    if args.mode is not None:
        per_node['controller']['mode'] = args.mode
    if args.time_mode is not None:
        for node in ('plant_sim', 'vibration'):
            per_node[node]['time_mode'] = args.time_mode
    if args.no_vibration:
        per_node['plant_sim']['disturbance'] = 'none'
    if args.record is not None:
        per_node['analysis']['output'] = str(args.record)
        # the controller and the recorder both see sample 0 (unless the user said otherwise)
        subs = int(per_node['plant_sim'].get('wait_for_subscribers', 1))
        per_node['plant_sim']['wait_for_subscribers'] = max(subs, 2)
    stamp = datetime.now(UTC).strftime('%Y%m%d-%H%M%S')
    log_dir = args.log_dir or Path('runs') / f'{stamp}-launch'
    log_dir.mkdir(parents=True, exist_ok=True)
    return per_node, log_dir


#: Parameters every rclpy node has (not in the suite's tables).
_ROS_PARAMS = ('use_sim_time', 'start_type_description_service', 'qos_overrides.')


def params_warnings(user: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """What in a user's parameter file no node will use: a misspelt node or parameter is
    otherwise ignored in silence (ROS nodes skip overrides they do not declare)."""
    from fsm_bringup.paramdoc import node_specs

    known = {node: {s.name for s in specs} for node, specs in node_specs().items()}
    out = []
    for node, params in user.items():
        if node in ('*', '**'):
            continue
        if node not in known:
            out.append(
                f'no node {node!r} in the graph (nodes: {", ".join(sorted(known))}); ignored'
            )
            continue
        for name in params:
            if name not in known[node] and not name.startswith(_ROS_PARAMS):
                close = difflib.get_close_matches(name, known[node], n=1)
                hint = f' (did you mean {close[0]!r}?)' if close else ''
                out.append(f'{node} has no parameter {name!r}{hint}; ignored')
    return out


def _why(child: Child) -> str:
    """The last line a node wrote (its reason for leaving), for the launcher's summary."""
    try:
        lines = [ln for ln in Path(child.log).read_text(errors='replace').splitlines() if ln]
    except OSError:
        return ''
    return f': {lines[-1].strip()}' if lines else ''


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    args = build_parser().parse_args(argv)
    try:
        per_node, log_dir = prepare(args)
    except Exception as exc:
        print(f'fsm-launch: {exc}', file=sys.stderr)
        return 2
    ns = args.namespace.strip('/') or 'fsm'
    params_file = log_dir / 'params.yaml'
    params_file.write_text(to_ros_yaml(per_node, ns))
    graph = Graph(namespace=ns, params_file=params_file, log_dir=log_dir)
    stop = {'flag': False}

    def on_signal(signum: int, frame: Any) -> None:
        stop['flag'] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if shim.stop_requested():  # Ctrl-C during start-up: nothing is started
        return 0
    lockstep = per_node['plant_sim'].get('time_mode', 'lockstep') == 'lockstep'
    names = ['controller', 'plant_sim']
    if per_node['plant_sim'].get('disturbance', 'base_accel') != 'none':
        names.insert(0, 'vibration')
    if args.record is not None:
        names.insert(0, 'analysis')
    for name in names:
        graph.start(name, sim_time=lockstep and name in SIM_TIME_NODES)
    if not args.quiet:
        print(
            f'fsm-launch: namespace /{ns}, {"lock-step" if lockstep else "real-time"}, parameters {params_file}'
        )
        for c in graph.children:
            print(f'  {c.name:10s} pid {c.proc.pid:<7d} node /{ns}/{c.name:10s} log {c.log}')
        print(
            f'  topics: /{ns}/measured /{ns}/command /{ns}/base_accel /{ns}/controller/state /clock /diagnostics'
        )
        if args.record is not None:
            print(f'  recording: {args.record}')
        print(
            f'  switch the law: fsm-ctl --namespace /{ns} mode arc   (ros2 param set /{ns}/controller mode arc)'
        )
        print('  Ctrl-C stops everything.', flush=True)
    t0 = time.monotonic()
    reason = 'interrupted'
    while True:
        if stop['flag']:
            break
        if args.duration is not None and time.monotonic() - t0 >= args.duration:
            reason = f'duration {args.duration:g} s reached'
            break
        exited = [c for c in graph.children if c.proc.poll() is not None]
        if exited:
            c = exited[0]
            reason = f'{c.name} exited with code {c.proc.returncode}'
            if c.proc.returncode != 0:
                reason += _why(c)
            break
        time.sleep(0.02)
    codes = graph.stop()
    if not args.quiet:
        print(
            f'fsm-launch: {reason}; stopped '
            + ', '.join(f'{n} ({code})' for n, code in codes.items())
        )
    return 0 if all(code == 0 for code in codes.values()) else 1


if __name__ == '__main__':
    os.environ.setdefault('PYTHONUNBUFFERED', '1')
    raise SystemExit(main())
