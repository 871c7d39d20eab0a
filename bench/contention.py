"""The process tests that matter, run again and again beside busy processes.

For each load (0, 1, 2 busy processes of normal priority, `while True: pass`), each process
test runs `--runs` times (its idle variant: this script supplies the load) and passes or
fails; `fsm-launch --duration 2 --record` runs as often, timed: from spawning to the run's
first sample ("start") and from the end of the duration to the launcher's exit ("stop").

    python bench/contention.py [--runs 10] [--busy 0,1,2] [--tests ...] [--json PATH]

Prints a table of pass counts per test and load, and the start/stop times (median / max).
The goal: 10/10 everywhere beside one busy process.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
BUSY = 'while True: pass'
#: The process tests (their idle variants): launch + record, the quick demo, a mode switch
#: at a known sample, watchdog trip and recovery after a plant restart, Ctrl-C stop.
TESTS = {
    'launch+record': 'tests/fsm_analysis/test_node.py::test_fsm_launch_record[idle]',
    'demo --quick': 'tests/nodes/test_demo.py::test_quick_demo_runs_the_paper_experiment_through_the_graph[idle]',
    'mode switch': 'tests/nodes/test_lockstep.py::test_mode_switch_through_fsm_ctl_is_bumpless_at_a_known_sample[idle]',
    'watchdog + restart': 'tests/nodes/test_robustness.py::test_watchdog_trips_on_plant_loss_and_recovers[idle]',
    'Ctrl-C stop': 'tests/nodes/test_robustness.py::test_launch_stops_everything_within_2_s[2-idle]',
}
RUNNING = re.compile(r'fsm-launch: running \(([\d.]+) s after launch\)')


def run_test(nodeid: str) -> tuple[bool, float, str]:
    """One pytest run of `nodeid`: passed, seconds, the tail of its output."""
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '-x', nodeid],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    return proc.returncode == 0, time.monotonic() - t0, (proc.stdout + proc.stderr)[-1500:]


def timed_launch() -> tuple[bool, float, float]:
    """`fsm-launch --duration 2 --record`: exit 0, start time, stop time."""
    folder = Path(tempfile.mkdtemp(prefix='fsm-contention-'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(80 + os.getpid() % 10))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    try:
        time.monotonic()
        proc = subprocess.Popen(
            [
                str(BIN / 'fsm-launch'),
                '--duration',
                '2',
                '--record',
                str(folder / 'bag'),
                '--log-dir',
                str(folder / 'logs'),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        start = float('nan')
        assert proc.stdout is not None
        for line in proc.stdout:
            match = RUNNING.search(line)
            if match:
                start = float(match.group(1))
                t_run = time.monotonic()
                break
        rest = proc.stdout.read()
        code = proc.wait(timeout=120)
        stop = time.monotonic() - t_run - 2.0 if start == start else float('nan')
        if code != 0:
            print(rest[-1500:], flush=True)
        return code == 0, start, stop
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--runs', type=int, default=10)
    p.add_argument('--busy', default='0,1,2')
    p.add_argument('--tests', nargs='*', default=list(TESTS))
    p.add_argument('--json', type=Path, default=None)
    args = p.parse_args()
    loads = [int(b) for b in args.busy.split(',')]
    passes: dict[str, dict[int, int]] = {t: {} for t in [*args.tests, 'timed launch']}
    seconds: dict[str, dict[int, list[float]]] = {t: {} for t in args.tests}
    starts: dict[int, list[float]] = {}
    stops: dict[int, list[float]] = {}
    for load in loads:
        hogs = [subprocess.Popen([sys.executable, '-c', BUSY]) for _ in range(load)]
        try:
            print(f'== {load} busy process(es)', flush=True)
            for name in args.tests:
                ok_count = 0
                for i in range(args.runs):
                    ok, took, tail = run_test(TESTS[name])
                    ok_count += ok
                    seconds[name].setdefault(load, []).append(took)
                    print(f'  {name:20s} run {i + 1:2d}: {"pass" if ok else "FAIL"} ({took:.0f} s)')
                    if not ok:
                        print(tail, flush=True)
                passes[name][load] = ok_count
            ok_count = 0
            for i in range(args.runs):
                ok, start, stop = timed_launch()
                ok_count += ok
                starts.setdefault(load, []).append(start)
                stops.setdefault(load, []).append(stop)
                print(
                    f'  timed launch         run {i + 1:2d}: {"pass" if ok else "FAIL"} '
                    f'start {start:.2f} s, stop {stop:.2f} s',
                    flush=True,
                )
            passes['timed launch'][load] = ok_count
        finally:
            for h in hogs:
                h.kill()
                h.wait()
    print()
    print('| test | ' + ' | '.join(f'{b} busy' for b in loads) + ' |')
    print('|---|' + '---:|' * len(loads))
    for name, by_load in passes.items():
        print(f'| {name} | ' + ' | '.join(f'{by_load[b]}/{args.runs}' for b in loads) + ' |')

    def stat(values: list[float]) -> str:
        good = [v for v in values if v == v]
        return f'{statistics.median(good):.2f} / {max(good):.2f} s' if good else 'n/a'

    print(
        '| start (spawn to first sample), median / max | '
        + ' | '.join(stat(starts[b]) for b in loads)
        + ' |'
    )
    print(
        '| stop (end of duration to exit), median / max | '
        + ' | '.join(stat(stops[b]) for b in loads)
        + ' |'
    )
    if args.json:
        doc = {
            'runs': args.runs,
            'passes': {n: {str(b): v for b, v in d.items()} for n, d in passes.items()},
            'test_seconds': {n: {str(b): v for b, v in d.items()} for n, d in seconds.items()},
            'start_s': {str(b): v for b, v in starts.items()},
            'stop_s': {str(b): v for b, v in stops.items()},
        }
        args.json.write_text(json.dumps(doc, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
