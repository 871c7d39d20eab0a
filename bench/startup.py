"""Start-up time of every node, idle and beside busy processes (issue: the live graph holds).

For each load (0, 1, 2 busy processes of normal priority, `while True: pass`), each node's
console script is started `--starts` times on its own; the time from spawning it to its
"ready" log line (`fsm_runtime.markers.READY`) is taken, then it is stopped with SIGINT. The
graph row is `fsm-launch --duration 0`: spawning to the plant's first sample (the launcher's
"running" line), every node started at once.

    python bench/startup.py [--starts 10] [--busy 0,1,2] [--nodes ...] [--json PATH]

Prints median and max per node and load; targets: ready within 1.5 s idle and 3 s beside one
busy process.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

BIN = Path(sys.executable).parent
NODES = {
    'plant_sim': 'fsm-plant-sim',
    'controller': 'fsm-controller',
    'vibration': 'fsm-vibration',
    'analysis': 'fsm-analysis-node',
}
READY = re.compile(r'\bready: ')
RUNNING = re.compile(r'fsm-launch: running \(([\d.]+) s after launch\)')
BUSY = 'while True: pass'


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
        RCUTILS_LOGGING_BUFFERED_STREAM='0',
        PYTHONUNBUFFERED='1',
    )
    return env


def _time_to_line(argv: list[str], pattern: re.Pattern[str], env: dict[str, str]) -> float:
    """Seconds from spawning `argv` until a line matches `pattern` (then SIGINT it)."""
    t0 = time.monotonic()
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True
    )
    found = float('nan')
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            match = pattern.search(line)
            if match:
                found = time.monotonic() - t0
                if match.groups():  # the launcher's own measurement of its run start
                    found = float(match.group(1))
                break
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return found


def measure(name: str, starts: int, domain: int, ros_args: Sequence[str] = ()) -> list[float]:
    """`starts` start-up times of node `name` (or 'graph'), with `ros_args` (NAME:=VALUE)."""
    env = _env(domain)
    extra = ['--ros-args', *(a for kv in ros_args for a in ('-p', kv))] if ros_args else []
    out = []
    for i in range(starts):
        if name == 'graph':
            logs = Path(tempfile.mkdtemp(prefix='fsm-startup-'))
            argv = [str(BIN / 'fsm-launch'), '--duration', '0', '--log-dir', str(logs)]
            out.append(_time_to_line(argv, RUNNING, env))
        else:
            out.append(_time_to_line([str(BIN / NODES[name]), *extra], READY, env))
        print(f'    {name:10s} start {i + 1:2d}: {out[-1]:.2f} s', flush=True)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--starts', type=int, default=10)
    p.add_argument('--busy', default='0,1,2', help='comma-separated busy-process counts')
    p.add_argument('--nodes', nargs='*', default=[*NODES, 'graph'])
    p.add_argument('--json', type=Path, default=None)
    p.add_argument(
        '--param',
        action='append',
        default=[],
        help='NAME:=VALUE given to each node (e.g. law_engine:=numpy)',
    )
    args = p.parse_args()
    loads = [int(b) for b in args.busy.split(',')]
    domain = 90 + os.getpid() % 10
    results: dict[str, dict[str, dict[str, float]]] = {}
    for load in loads:
        hogs = [subprocess.Popen([sys.executable, '-c', BUSY]) for _ in range(load)]
        try:
            time.sleep(0.5)
            print(f'{load} busy process(es):', flush=True)
            for name in args.nodes:
                times = measure(name, args.starts, domain, args.param if name != 'graph' else ())
                results.setdefault(name, {})[str(load)] = {
                    'median_s': statistics.median(times),
                    'max_s': max(times),
                    'min_s': min(times),
                }
        finally:
            for h in hogs:
                h.kill()
                h.wait()
    print()
    header = ''.join(f' | {b} busy: median / max' for b in loads)
    print(f'| node{header} |')
    print('|---' + '|---:' * len(loads) + '|')
    for name, by_load in results.items():
        cells = ''.join(
            f' | {by_load[str(b)]["median_s"]:.2f} / {by_load[str(b)]["max_s"]:.2f} s'
            for b in loads
        )
        print(f'| {name}{cells} |')
    if args.json:
        args.json.write_text(json.dumps({'starts': args.starts, 'results': results}, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
