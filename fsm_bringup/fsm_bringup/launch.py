"""`fsm-launch`: the whole graph as separate processes, from a ROS 2 parameter file.

    fsm-launch [--params FILE] [--scenario NAME] [--namespace NS] [--record DIR]
               [--duration S] [--start-timeout S] [--stop-timeout S]
               [--time-mode lockstep|realtime] [--mode MODE] [--rt] [--rt-cpus LIST]

Parameters come from a scenario (default paper-vibration) overlaid with `--params FILE`
(standard `--ros-args --params-file` YAML). Every node runs in its own process. The run
starts when the plant publishes its first sample (lock-step) or starts its timer (real
time); `--duration` counts from there. A graph that is not running `--start-timeout` after
the launch is stopped, and the nodes that never became ready are named.

The stop: the loop nodes (plant, controller, vibration) leave first, each once its readers
have acknowledged what it published; then the recorder takes what is still in flight and
closes its bag, for as long as it makes progress (up to `--stop-timeout`): only a recorder
that makes none for 2 s is killed.

Exit status: 0 the run happened (and, with `--record`, the bag holds every sample of every
topic: none reported missing, the recorder not killed); 1 a node failed or was killed, or the
bag is not complete (the last lines say, per topic, how many samples it holds and lost);
2 bad arguments, or the graph did not start in time.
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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np

from fsm_bringup.paramfile import merge, node_params, read_ros_yaml, to_ros_yaml
from fsm_msgs_py import topics
from fsm_msgs_py.commandline import EXIT_USAGE, Parser, UsageError, integer, non_negative
from fsm_msgs_py.commandline import error as commandline_error
from fsm_runtime import markers, shim

EXECUTABLES = {
    'plant_sim': 'fsm-plant-sim',
    'vibration': 'fsm-vibration',
    'controller': 'fsm-controller',
    'analysis': 'fsm-analysis-node',
    'foxglove_bridge': 'fsm-foxglove-bridge',
}
# Only the recorder needs ROS time to be simulated time (its log times); the controller and
# the vibration source work from message stamps and /clock directly, so they skip the extra
# /clock subscription of use_sim_time on the 5 kHz path.
SIM_TIME_NODES = ('analysis',)
#: Stopped after the others, so the bag holds the end of the run and closes completely.
LAST_TO_STOP = ('analysis',)
#: `--rt`: real-time priorities. The loop nodes above everything else; the vibration source
#: and the recorder below them but above every normal process, so a busy computer cannot
#: starve them either (without `--rt` every node runs at normal priority, nice 0).
RT_PRIORITY = {'plant_sim': 80, 'controller': 80, 'vibration': 70, 'analysis': 60}
#: A recorder that has written nothing new for this long during its stop is stuck.
STUCK_S = 2.0
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 30.0
#: A loop node waits up to the stop timeout for its readers' acknowledgements (FSM_ACK_WAIT_S)
#: and then still has to leave: killed only this long after that.
LEAVE_GRACE_S = 5.0


def executable(name: str) -> str:
    """Console script next to this interpreter (a venv), else on PATH."""
    here = Path(sys.executable).parent / name
    return str(here) if here.exists() else name


def _block_signals() -> None:  # runs in the child before exec
    # A Ctrl-C before the interpreter can handle it would kill the child (-2). The mask
    # survives exec; fsm_runtime.shim unblocks once its handlers are in place, and the
    # signal, kept pending, then ends the start-up cleanly.
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})


@dataclass
class Child:
    """One started node, and what its log has said so far."""

    name: str
    proc: subprocess.Popen[bytes]
    log: Path
    handle: IO[bytes] | None = None
    killed: bool = False
    #: Why it was killed (for the last lines of the launcher).
    kill_reason: str = ''
    _seen: int = 0
    _text: str = ''

    def output(self) -> str:
        """The log so far (read incrementally)."""
        try:
            with self.log.open('rb') as fh:
                fh.seek(self._seen)
                new = fh.read()
        except OSError:
            return self._text
        self._seen += len(new)
        self._text += new.decode(errors='replace')
        return self._text

    @property
    def ready(self) -> bool:
        """The node logged its ready line (`fsm_runtime.markers.READY`)."""
        return markers.READY.search(self.output()) is not None

    def drained(self) -> int:
        """The recorder's latest `drained N messages` count (-1 before the first)."""
        found = markers.DRAINED.findall(self.output())
        return int(found[-1]) if found else -1

    def why(self) -> str:
        """The last line the node wrote (its reason for leaving)."""
        lines = [ln for ln in self.output().splitlines() if ln.strip()]
        return f': {lines[-1].strip()}' if lines else ''


@dataclass
class Graph:
    """The running processes of one launch."""

    namespace: str
    params_file: Path
    log_dir: Path
    env: Mapping[str, str] = field(default_factory=dict)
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
        # Log lines as they happen: the launcher reads them (ready, run started, drained).
        env = {
            **os.environ,
            'PYTHONUNBUFFERED': '1',
            'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
            **self.env,
        }
        proc = subprocess.Popen(
            argv, stdout=handle, stderr=subprocess.STDOUT, env=env, preexec_fn=_block_signals
        )
        child = Child(name=name, proc=proc, log=log, handle=handle)
        self.children.append(child)
        return child

    def alive(self) -> list[Child]:
        """Children still running."""
        return [c for c in self.children if c.proc.poll() is None]

    def child(self, name: str) -> Child | None:
        """The child running node `name`."""
        return next((c for c in self.children if c.name == name), None)

    def wait_running(
        self, timeout: float, *, stop: Callable[[], bool] = lambda: False
    ) -> tuple[str, list[str]]:
        """Wait until every node is ready and the plant has started.

        Returns ('running', []) or, when it does not happen, ('stopped' | 'exited' |
        'timeout', the nodes not ready, or those that left).
        """
        plant = self.child('plant_sim')
        deadline = time.monotonic() + timeout
        while True:
            # a stop first: a terminal's Ctrl-C reaches the nodes too, which then leave
            if stop():
                return 'stopped', [c.name for c in self.children if not c.ready]
            gone = [c for c in self.children if c.proc.poll() is not None]
            if gone:
                return 'exited', [c.name for c in gone]
            started = plant is None or markers.RUN_STARTED in plant.output()
            if started and all(c.ready for c in self.children):
                return 'running', []
            if time.monotonic() >= deadline:
                return 'timeout', [c.name for c in self.children if not c.ready]
            time.sleep(0.02)

    def stop(self, timeout: float = STOP_TIMEOUT_S, *, stuck_s: float = STUCK_S) -> dict[str, int]:
        """Stop everything; returns exit codes (a killed node: -9, and `killed` is set).

        The loop nodes get SIGINT first and `timeout` (+ `LEAVE_GRACE_S`) to leave (they wait
        up to `timeout` for their readers' acknowledgements). The recorder then gets SIGINT
        and its own `timeout`, and keeps going as long as it makes progress (its drain count
        or its log grows): one that makes none for `stuck_s` is killed.
        """
        first = [c for c in self.children if c.name not in LAST_TO_STOP]
        last = [c for c in self.children if c.name in LAST_TO_STOP]
        deadline = time.monotonic() + timeout + LEAVE_GRACE_S
        self._signal(first)
        for c in first:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self._kill(c, f'still running {timeout + LEAVE_GRACE_S:g} s after SIGINT')
        self._signal(last)
        deadline = time.monotonic() + timeout
        for c in last:
            self._wait_progressing(c, deadline, stuck_s)
        for c in self.children:
            if c.handle is not None:
                c.handle.close()
        return {c.name: int(c.proc.returncode) for c in self.children}

    @staticmethod
    def _signal(children: Sequence[Child]) -> None:
        for c in children:
            if c.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    c.proc.send_signal(signal.SIGINT)

    @staticmethod
    def _kill(child: Child, reason: str) -> None:
        if child.proc.poll() is None:
            child.killed = True
            child.kill_reason = reason
            child.proc.kill()
        child.proc.wait(timeout=5.0)

    def _wait_progressing(self, child: Child, deadline: float, stuck_s: float) -> None:
        mark = (child.drained(), len(child.output()))
        moved = time.monotonic()
        while child.proc.poll() is None:
            now = time.monotonic()
            seen = (child.drained(), len(child.output()))
            if seen != mark:
                mark, moved = seen, now
            if now - moved >= stuck_s or now >= deadline:
                reason = (
                    f'no progress for {stuck_s:g} s' if now - moved >= stuck_s else 'stop timeout'
                )
                self._kill(child, reason)
                return
            time.sleep(0.05)


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface."""
    p = Parser(prog='fsm-launch', description=__doc__.split('\n\n')[0])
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
        type=non_negative,
        default=None,
        help="stop this many seconds after the run started (the plant's first sample)",
    )
    p.add_argument(
        '--start-timeout',
        type=non_negative,
        default=START_TIMEOUT_S,
        help=f'give up when the graph is not running this long after launch (default {START_TIMEOUT_S:g} s; exit 2)',
    )
    p.add_argument(
        '--stop-timeout',
        type=non_negative,
        default=STOP_TIMEOUT_S,
        help=f'longest the stop may take while the nodes make progress (default {STOP_TIMEOUT_S:g} s)',
    )
    p.add_argument(
        '--time-mode', choices=('lockstep', 'realtime'), default=None, help='plant time model'
    )
    p.add_argument('--mode', default=None, help='initial control mode')
    p.add_argument(
        '--feedforward',
        default=None,
        choices=('none', 'fixed', 'adaptive'),
        help='initial accelerometer feedforward (feedforward.mode)',
    )
    p.add_argument('--no-vibration', action='store_true', help='run without the vibration source')
    p.add_argument(
        '--no-activate',
        action='store_true',
        help=(
            'leave the (managed) controller configured but inactive: it commands nothing until '
            "'fsm-ctl lifecycle controller activate'"
        ),
    )
    p.add_argument(
        '--rt',
        action='store_true',
        help='real-time scheduling (SCHED_FIFO, mlockall, frozen gc): see docs/nodes.md',
    )
    p.add_argument(
        '--rt-cpus',
        type=_cpus,
        default=(),
        help='with --rt: pin the plant and the controller to these CPUs (e.g. 1 or 0,1)',
    )
    p.add_argument(
        '--foxglove',
        type=integer(1),
        nargs='?',
        const=8765,
        default=None,
        metavar='PORT',
        help='serve the Foxglove WebSocket protocol on localhost:PORT (default 8765): live '
        'view and live tuning (fsm_bringup/foxglove/fsm.json is the layout)',
    )
    p.add_argument(
        '--log-dir',
        type=Path,
        default=None,
        help='folder for node logs and the merged parameter file',
    )
    p.add_argument(
        '--nodes',
        type=_node_list,
        default=None,
        metavar='NAME,...',
        help=(
            "start only these of the graph's nodes (plant_sim, vibration, controller, analysis, "
            'foxglove_bridge): one part of a graph split over two computers, each started '
            'with the same options and its own --nodes (docs/nodes.md, "Two computers")'
        ),
    )
    p.add_argument('--quiet', action='store_true', help='print less')
    return p


def _node_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(',') if n.strip())
    unknown = [n for n in names if n not in EXECUTABLES]
    if not names or unknown:
        msg = f'unknown node {unknown[0]!r}' if unknown else 'no node named'
        raise argparse.ArgumentTypeError(f'{msg}; the graph has: {", ".join(EXECUTABLES)}')
    return names


#: The streams stamped with the plant's samples: a cycle the plant missed is a gap in each.
PLANT_STAMPED = (topics.MEASURED, topics.ACCELEROMETER, topics.COMMAND, topics.CONTROLLER_STATE)


def missed_cycles(plant_log: str) -> int:
    """The cycles a real-time plant says it missed, from its stop line (0 without one)."""
    found = markers.MISSED_CYCLES.findall(plant_log)
    return int(found[-1]) if found else 0


def samples_made(plant_log: str) -> int | None:
    """The samples the plant made, from its stop line (None without one)."""
    found = markers.PLANT_STOPPED.findall(plant_log)
    return int(found[-1]) if found else None


def lockstep_rate(plant_log: str) -> tuple[int, float] | None:
    """(samples, samples per second) of a lock-step run, from the plant's log: its start
    marker and its last line, each with the log's own timestamp (None if either is missing)."""

    def stamp(line: str) -> float | None:
        # '[INFO] [1766051234.123456789] [fsm.plant_sim]: ...'
        parts = line.split('[')
        try:
            return float(parts[2].split(']')[0])
        except (IndexError, ValueError):
            return None

    t0 = None
    ends: dict[str, tuple[float | None, int]] = {}
    for line in plant_log.splitlines():
        if markers.RUN_STARTED in line:
            t0 = stamp(line)
            continue
        # the end of its duration, else its stop (Ctrl-C, fsm-launch --duration), which it
        # also logs after the first, once its readers have acknowledged
        for word in ('simulated ', 'plant stopped at sample '):
            if word in line and (word != 'simulated ' or ' samples (' in line):
                try:
                    ends[word] = (stamp(line), int(line.split(word)[1].split()[0]))
                except (IndexError, ValueError):
                    return None
    t1, samples = ends.get('simulated ') or ends.get('plant stopped at sample ') or (None, 0)
    if t0 is None or t1 is None or t1 <= t0 or samples <= 0:
        return None
    return samples, samples / (t1 - t0)


def _cpus(text: str) -> tuple[int, ...]:
    try:
        cpus = tuple(int(c) for c in text.split(',') if c.strip())
    except ValueError:
        msg = f'not a list of CPU numbers: {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    if not cpus or any(c < 0 for c in cpus):
        msg = f'CPU numbers are >= 0, got {text!r}'
        raise argparse.ArgumentTypeError(msg)
    return cpus


def rt_params(name: str, cpus: Sequence[int] = ()) -> dict[str, Any]:
    """The `rt.*` parameters `--rt` gives node `name` (see RT_PRIORITY)."""
    params: dict[str, Any] = {
        'rt.policy': 'fifo',
        'rt.priority': RT_PRIORITY[name],
        'rt.lock_memory': True,
        'rt.gc': 'freeze',
    }
    if cpus and name in ('plant_sim', 'controller'):
        params['rt.cpus'] = list(cpus)
    return params


def prepare(args: argparse.Namespace) -> tuple[dict[str, dict[str, Any]], Path]:
    """Merged parameters and the folder for this launch."""
    from fsm_analysis.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    per_node = node_params(scenario, mode=args.mode, time_mode=args.time_mode or 'lockstep')
    if args.rt:
        for name in per_node:
            per_node[name].update(rt_params(name, args.rt_cpus))
    if args.params is not None:
        user = read_ros_yaml(args.params)
        for line in params_warnings(user):
            print(f'fsm-launch: warning: {args.params}: {line}', file=sys.stderr)
        per_node = merge(per_node, user)
    if args.mode is not None:
        per_node['controller']['mode'] = args.mode
    if args.feedforward is not None:
        per_node['controller']['feedforward.mode'] = args.feedforward
    if args.time_mode is not None:
        for node in ('plant_sim', 'vibration'):
            per_node[node]['time_mode'] = args.time_mode
    if args.foxglove is not None:
        per_node['foxglove_bridge'] = {**per_node.get('foxglove_bridge', {}), 'port': args.foxglove}
    if args.no_activate:
        # The controller is a lifecycle node that configures and activates itself in that
        # order (autostart, its transition_event topic shows both); here it stops at inactive.
        per_node['controller']['autostart'] = 'inactive'
    if args.no_vibration:
        per_node['plant_sim']['disturbance'] = 'none'
    if per_node['plant_sim'].get('time_mode', 'lockstep') == 'realtime' and args.record is None:
        # A free-running loop takes the newest sample, as the plant's own subscriptions do:
        # sensor-data QoS, the newest accelerometer reading, a state built while anyone
        # listens. Lossless (for a complete bag), the controller builds every state whoever
        # listens yet, which at 5 kHz nearly doubled the measurement-to-command latency.
        per_node['controller'].setdefault('lossless', False)
    if args.record is not None:
        per_node['analysis']['output'] = str(args.record)
        # it takes what is in flight at the stop for as long as it makes progress
        per_node['analysis'].setdefault('drain_timeout_s', float(args.stop_timeout))
        # the controller and the recorder both see sample 0 (unless the user said otherwise)
        for node in ('plant_sim', 'vibration'):
            subs = int(per_node[node].get('wait_for_subscribers', 1))
            per_node[node]['wait_for_subscribers'] = max(subs, 2)
        gate_recorder(per_node, args.namespace, timeout_s=0.5 * args.start_timeout)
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


@dataclass(frozen=True, kw_only=True)
class BagCheck:
    """What the recorded bag holds, and whether that is the whole run."""

    lines: tuple[str, ...]
    complete: bool


#: Above this many messages the bag's stamps are not cross-checked (the recorder's own counts
#: still are): reading them all would take longer than the run's stop.
CROSS_CHECK_MAX = 2_000_000


def expected_streams(per_node: Mapping[str, Mapping[str, Any]], namespace: str) -> list[str]:
    """The streams a run of this graph publishes one sample of per measured sample."""
    ns = '/' + namespace.strip('/')
    out = [f'{ns}/command']
    if int(per_node.get('controller', {}).get('state_every', 1)) == 1:
        out.append(f'{ns}/controller/state')
    if per_node.get('plant_sim', {}).get('disturbance', 'base_accel') != 'none':
        out.append(f'{ns}/base_accel')
    return out


def gate_recorder(per_node: dict[str, dict[str, Any]], namespace: str, *, timeout_s: float) -> None:
    """Tell the recorder which publishers to match before it lets the run start (its gate,
    `fsm_analysis.node`): every stream of the run, the latched mode, the accelerometer and,
    in lock-step, /clock. A publisher the graph does not show yet is otherwise not waited
    for, and a writer that leaves before it matched a late reader never hands over its
    history (seen beside a busy process: a bag without a single command)."""
    ns = '/' + (namespace.strip('/') or 'fsm')
    wanted = [
        *expected_streams(per_node, namespace),
        f'{ns}/controller/state',
        f'{ns}/controller/mode',
        f'{ns}/accelerometer',
    ]
    if per_node['plant_sim'].get('time_mode', 'lockstep') == 'lockstep':
        wanted.append('/clock')
    rec = per_node['analysis']
    rec.setdefault('gate_publishers', list(dict.fromkeys(wanted)))
    rec.setdefault('gate_timeout_s', float(timeout_s))


def check_bag(
    path: Path,
    *,
    recorder: Child | None,
    namespace: str,
    streams: Sequence[str] = (),
    lockstep: bool = True,
    missed_cycles: int = 0,
    made: int | None = None,
) -> BagCheck:
    """Is the bag the whole run? Counts per topic, what the recorder reported missing, and
    (lock-step) whether every sample of the run has its command, state and acceleration.

    Real time: the recorder infers missing samples from gaps in the stamps, which cannot tell
    a cycle the plant missed from a sample lost and rounds timer jitter. With the samples the
    plant says it `made` (its stop line), a stream stamped with them lacks exactly what is not
    in the bag (the last sample's answer may come after the stop). Without it, or in a bag
    too large to read back, up to `missed_cycles` gaps per such stream are not counted."""
    from fsm_bag import BagError, bag_info, open_bag
    from fsm_msgs_py.cdr import header_stamps

    ns = '/' + namespace.strip('/')
    measured = f'{ns}/{topics.MEASURED.name}'
    problems: list[str] = []
    if recorder is not None and recorder.killed:
        problems.append(f'the recorder was killed ({recorder.kill_reason})')
    elif recorder is not None and recorder.proc.returncode != 0:
        problems.append(f'the recorder exited with code {recorder.proc.returncode}')
    try:
        info = bag_info(path)
    except BagError as exc:
        return BagCheck(lines=(*problems, f'bag {path}: {exc}'), complete=False)
    missing = dict(info.missing)
    excused: dict[str, int] = {}
    small = info.message_count <= CROSS_CHECK_MAX
    if not lockstep and made is not None and small:
        with open_bag(path) as bag:
            for spec in PLANT_STAMPED:
                name = f'{ns}/{spec.name}'
                if name in bag.topics:
                    held = np.unique(header_stamps(bag.topic_data(name)[1])).size
                    answer = spec in (topics.COMMAND, topics.CONTROLLER_STATE)
                    missing[name] = max(0, made - int(answer) - int(held))
    elif missed_cycles > 0:
        for name in (f'{ns}/{spec.name}' for spec in PLANT_STAMPED):
            if missing.get(name):
                excused[name] = min(missing[name], missed_cycles)
                missing[name] -= excused[name]
    counts = {t.name: t.count for t in info.topics}
    lacking: dict[str, int] = {}
    if lockstep and counts.get(measured) and small:
        with open_bag(path) as bag:
            run = np.unique(header_stamps(bag.topic_data(measured)[1]))[:-1]
            for name in streams:
                got = header_stamps(bag.topic_data(name)[1]) if name in bag.topics else run[:0]
                lacking[name] = int(np.setdiff1d(run, got).size)
    lines = [f'bag {path}: {info.message_count} messages, {info.status}']
    if missed_cycles > 0:
        lines.append(
            f'  the real-time plant missed {missed_cycles} cycles (samples it never made, '
            'not losses)'
        )
    for t in info.topics:
        lost = missing.get(t.name)
        lines.append(
            f'  {t.name}: {t.count} messages'
            + (f', {lost} missing' if lost else (', none missing' if lost == 0 else ''))
            + (f' ({excused[t.name]} gaps: missed cycles)' if excused.get(t.name) else '')
            + (
                f', {lacking[t.name]} samples of the run not in the bag'
                if lacking.get(t.name)
                else ''
            )
        )
    if not counts.get(measured):
        problems.append(f'no {measured} sample in the bag')
    for name in streams:
        if not counts.get(name):
            problems.append(f'no {name} sample in the bag')
        elif lacking.get(name):
            problems.append(f'{name}: {lacking[name]} samples of the run not in the bag')
    if any(missing.values()):
        problems.append(f'{sum(missing.values())} samples missing')
    if not info.missing and recorder is not None and not recorder.killed:
        problems.append('the recorder did not report its losses')
    return BagCheck(lines=(*lines, *problems), complete=not problems)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        commandline_error('fsm-launch', f'{exc} (see fsm-launch --help)')
        return EXIT_USAGE
    try:
        per_node, log_dir = prepare(args)
    except Exception as exc:
        print(f'fsm-launch: {exc}', file=sys.stderr)
        return 2
    ns = args.namespace.strip('/') or 'fsm'
    params_file = log_dir / 'params.yaml'
    params_file.write_text(to_ros_yaml(per_node, ns))
    env = {'FSM_ACK_WAIT_S': f'{args.stop_timeout:g}'} if args.record is not None else {}
    graph = Graph(namespace=ns, params_file=params_file, log_dir=log_dir, env=env)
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
    if args.foxglove is not None:
        names.insert(0, 'foxglove_bridge')
    if args.nodes is not None:
        absent = [n for n in args.nodes if n not in names]
        if absent:
            print(
                f'fsm-launch: --nodes: {absent[0]} is not in this graph (it has: '
                f'{", ".join(names)}; analysis needs --record, foxglove_bridge --foxglove)',
                file=sys.stderr,
            )
            return EXIT_USAGE
        # The other computer runs the rest: every node is configured for the whole graph
        # (its waits for readers and writers), only these start here.
        names = [n for n in names if n in args.nodes]
    for name in names:
        graph.start(name, sim_time=lockstep and name in SIM_TIME_NODES)
    if not args.quiet:
        print(
            f'fsm-launch: namespace /{ns}, {"lock-step" if lockstep else "real-time"}'
            f'{", real-time scheduling" if args.rt else ""}, parameters {params_file}'
        )
        for c in graph.children:
            print(f'  {c.name:10s} pid {c.proc.pid:<7d} node /{ns}/{c.name:10s} log {c.log}')
        print(
            f'  topics: /{ns}/measured /{ns}/command /{ns}/base_accel /{ns}/controller/state /clock /diagnostics'
        )
        if args.record is not None and graph.child('analysis') is not None:
            print(f'  recording: {args.record}')
        if args.nodes is not None:
            print('  the rest of the graph runs elsewhere (--nodes)')
        print(
            f'  switch the law: fsm-ctl --namespace /{ns} mode arc   (ros2 param set /{ns}/controller mode arc)'
        )
        print('  Ctrl-C stops everything.', flush=True)
    t_launch = time.monotonic()
    state, names_left = graph.wait_running(args.start_timeout, stop=lambda: stop['flag'])
    code = 0
    if state == 'running':
        t_run = time.monotonic()
        if not args.quiet:
            print(f'fsm-launch: running ({t_run - t_launch:.1f} s after launch)', flush=True)
        reason = 'interrupted'
        while not stop['flag']:
            if args.duration is not None and time.monotonic() - t_run >= args.duration:
                reason = f'duration {args.duration:g} s reached'
                break
            exited = [c for c in graph.children if c.proc.poll() is not None]
            if exited:
                c = exited[0]
                reason = f'{c.name} exited with code {c.proc.returncode}'
                if c.proc.returncode != 0:
                    reason += c.why()
                break
            time.sleep(0.02)
    elif state == 'stopped' or stop['flag']:
        reason = 'interrupted during start-up'
    elif state == 'exited':
        gone = graph.child(names_left[0])
        assert gone is not None
        reason = f'{gone.name} exited during start-up with code {gone.proc.returncode}{gone.why()}'
        code = 1
    else:
        reason = f'the graph did not start within {args.start_timeout:g} s: ' + (
            f'never ready: {", ".join(names_left)}'
            if names_left
            else 'every node is ready, but the plant did not start (see its log)'
        )
        code = 2
    codes = graph.stop(args.stop_timeout)
    if not args.quiet or code or any(codes.values()):
        print(
            f'fsm-launch: {reason}; stopped '
            + ', '.join(
                f'{c.name} ({codes[c.name]}{", killed" if c.killed else ""})'
                for c in graph.children
            ),
            file=sys.stderr if code else sys.stdout,
        )
    if code == 0 and any(codes.values()):
        code = 1
    plant = graph.child('plant_sim')
    rate = lockstep_rate(plant.output()) if plant is not None and lockstep else None
    if rate is not None and state == 'running':
        # the figure a lossy link shows: retransmissions slow the lock-step loop down
        print(f'fsm-launch: lock-step rate {rate[1]:,.0f} samples/s ({rate[0]} samples)')
    if args.record is not None and state == 'running' and graph.child('analysis') is not None:
        check = check_bag(
            args.record,
            recorder=graph.child('analysis'),
            namespace=ns,
            streams=expected_streams(per_node, ns),
            lockstep=lockstep,
            missed_cycles=0 if lockstep or plant is None else missed_cycles(plant.output()),
            made=None if lockstep or plant is None else samples_made(plant.output()),
        )
        for line in check.lines:
            print(f'fsm-launch: {line}')
        if not check.complete:
            code = code or 1
    return code


if __name__ == '__main__':
    os.environ.setdefault('PYTHONUNBUFFERED', '1')
    raise SystemExit(main())
