"""Benchmark of the ROS 2 graph (issue 5).

1. Raw rclpy ping-pong: two processes bounce a Vector3Stamped with the suite's stream QoS
   and executor; round trips per second.
2. Lock-step steps per second of the full graph (plant, vibration, controller as separate
   processes; optionally the recorder), measured in the same run, and the ratio to (1).
3. Real-time mode at 1 kHz for 30 s: period p50/p99/max and its error, missed cycles,
   measurement-to-command latency p50/p99 (from the plant's /diagnostics: whole-run figures).

    python bench/graph.py [--json PATH] [--realtime-s 30] [--samples 20000] [--record]
    python bench/graph.py --realtime [--realtime-s 60] [--rates 1000,5000] [--busy 0,1]
                          [--law-engine compiled|numpy]
    python bench/graph.py --foxglove [--repeat 3] [--samples 20000]

`--foxglove` runs only the lock-step graph without and with the Foxglove bridge and a viewer
(tests/fsm_bringup/foxglove_client/watch.mjs) of the shipped layout's topics, or of every
channel, alternating, and prints the rates and their ratios (issue 15's goal: >= 90 %).

`--realtime` runs only the real-time matrix: each rate, idle and beside busy processes, each
with and without `fsm-launch --rt`, and prints one table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

BIN = Path(sys.executable).parent
VIEWER = Path(__file__).parents[1] / 'tests' / 'fsm_bringup' / 'foxglove_client' / 'watch.mjs'
PING = textwrap.dedent("""
    import sys, time, rclpy, rclpy.executors
    from geometry_msgs.msg import Vector3Stamped
    from fsm_runtime import qos_profiles, spin as runtime
    role, n, raw = sys.argv[1], int(sys.argv[2]), sys.argv[3] == 'raw'
    rclpy.init()
    node = rclpy.create_node('bench_' + role)
    ex = runtime.make_executor(); ex.add_node(node)
    if role == 'pong':
        pub = node.create_publisher(Vector3Stamped, 'bench_pong', qos_profiles.STREAM_PUB)
        node.create_subscription(Vector3Stamped, 'bench_ping', pub.publish, qos_profiles.STREAM_SUB_LOSSLESS, raw=raw)
        t0 = time.time()
        try:  # ended by SIGTERM, which shuts the context down under spin_once
            while time.time() - t0 < 120 and rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
        except rclpy.executors.ExternalShutdownException:
            pass
    else:
        pub = node.create_publisher(Vector3Stamped, 'bench_ping', qos_profiles.STREAM_PUB)
        got = [0]
        def cb(m):
            got[0] += 1
            if got[0] < n:
                pub.publish(m)
        node.create_subscription(Vector3Stamped, 'bench_pong', cb, qos_profiles.STREAM_SUB_LOSSLESS, raw=raw)
        while pub.get_subscription_count() < 1 or node.count_publishers('bench_pong') < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        first = Vector3Stamped()
        if raw:
            from rclpy.serialization import serialize_message
            first = serialize_message(first)
        t = time.perf_counter(); pub.publish(first)
        while got[0] < n:
            ex.spin_once(timeout_sec=0.1)
        print(n / (time.perf_counter() - t), flush=True)
""")


def ping_pong(n: int, *, raw: bool = False) -> float:
    """Round trips per second; `raw` passes CDR bytes as the suite's hot path does."""
    env = dict(os.environ)
    mode = 'raw' if raw else 'msg'
    pong = subprocess.Popen([sys.executable, '-c', PING, 'pong', str(n), mode], env=env)
    try:
        out = subprocess.run(
            [sys.executable, '-c', PING, 'ping', str(n), mode],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
        )
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        pong.terminate()
        pong.wait(timeout=10)


def _launch(
    tmp: Path, params: dict[str, dict[str, Any]], extra: list[str]
) -> subprocess.CompletedProcess[str]:
    pfile = tmp / 'over.yaml'
    pfile.write_text(
        yaml.safe_dump({f'/fsm/{k}': {'ros__parameters': v} for k, v in params.items()})
    )
    return subprocess.run(
        [
            str(BIN / 'fsm-launch'),
            '--params',
            str(pfile),
            '--log-dir',
            str(tmp / 'logs'),
            '--quiet',
            '--duration',
            '600',
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )


def _stamp(line: str) -> float:
    return float(line.split('[')[2].split(']')[0])


def lockstep(
    samples: int, record: bool, *, foxglove: bool = False, watch: str = ''
) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        extra = ['--record', str(tmp / 'bag')] if record else []
        viewer = None
        if foxglove:
            port = _free_port()
            extra += ['--foxglove', str(port)]
            viewer = subprocess.Popen(
                ['node', str(VIEWER), f'ws://127.0.0.1:{port}', *([watch] if watch else [])],
                cwd=VIEWER.parent,
                stdout=subprocess.PIPE,
                text=True,
            )
        try:
            _launch(tmp, {'plant_sim': {'duration_s': samples / 5000.0}}, extra)
        finally:
            if viewer is not None:
                viewer.terminate()
                received = json.loads(viewer.communicate(timeout=30)[0] or '{}')
        log = (tmp / 'logs' / 'plant_sim.log').read_text().splitlines()
        start = next(_stamp(line) for line in log if 'graph complete' in line)
        end = next(_stamp(line) for line in log if 'samples (' in line)
        out: dict[str, Any] = {
            'samples': samples,
            'wall_s': end - start,
            'steps_per_s': samples / (end - start),
        }
        if foxglove:
            out['viewer_messages'] = received
        return out


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return int(sock.getsockname()[1])


def layout_topics() -> str:
    """The topics the shipped Foxglove layout shows (what a user's viewer subscribes)."""
    import re

    from fsm_bringup.foxglove_layout import render

    found = set(re.findall(r'"(/[a-z_/]+)\.[a-z]', render())) | {'/diagnostics'}
    return ','.join(sorted(found))


def foxglove_matrix(samples: int, repeat: int) -> dict[str, Any]:
    """Lock-step rate without the bridge, and with it and a viewer of the shipped layout's
    topics, and of every channel; alternating runs."""
    cases = {'without': None, 'layout': layout_topics(), 'every channel': ''}
    rates: dict[str, list[float]] = {k: [] for k in cases}
    seen: dict[str, Any] = {}
    for _ in range(repeat):
        for name, watch in cases.items():
            if watch is None:
                rates[name].append(lockstep(samples, record=False)['steps_per_s'])
                continue
            run = lockstep(samples, record=False, foxglove=True, watch=watch)
            rates[name].append(run['steps_per_s'])
            seen[name] = run['viewer_messages']
            if not seen[name]:
                print(f'warning: the viewer ({name}) received nothing in this run')
    base = float(np.median(rates['without']))
    doc: dict[str, Any] = {'runs': rates, 'viewer_messages': seen, 'layout_topics': cases['layout']}
    for name, values in rates.items():
        med = float(np.median(values))
        doc[f'ratio {name}'] = med / base
        runs = ', '.join(f'{x:,.0f}' for x in values)
        got = sum(seen.get(name, {}).values())
        extra = f'; viewer got {got} messages in the last run' if name in seen else ''
        print(
            f'lock-step, {name:13s}: {med:,.0f} steps/s, ratio {med / base:.3f} (runs: {runs}){extra}'
        )
    print(f'layout topics: {cases["layout"]}  (goal: ratio >= 0.90)')
    return doc


def realtime(
    seconds: float, rate: float, *, rt: bool = False, busy: int = 0, law_engine: str = 'compiled'
) -> dict[str, float]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    last: dict[str, str] = {}
    rclpy.init()
    node = rclpy.create_node('bench_diag')

    def cb(msg: Any) -> None:
        for st in msg.status:
            if st.name.endswith('/plant_sim'):
                last.clear()
                last.update({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, '/diagnostics', cb, 100)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            rclpy.spin_once(node, timeout_sec=0.1)

    th = threading.Thread(target=spin, daemon=True)
    th.start()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        # A timing run: the paper's 5 kHz gains cannot be used at 1 kHz (two samples of latency
        # are then 2 ms, beyond what the 44 Hz mirror tolerates), so a slow integral loop holds
        # the mirror while the node's timing is measured; no vibration (its profile exceeds 500 Hz).
        ctl = {
            'rate_hz': rate,
            'velocity.cutoff_hz': 200.0,
            'pid.d_cutoff_hz': 200.0,
            'feedback.alpha': 0.0,
            'pid.p': 0.0,
            'pid.i': 500.0,
            'pid.d': 0.0,
            'dob.q_cutoff_hz': 50.0,
            'law_engine': law_engine,
        }
        params = {'plant_sim': {'rate_hz': rate, 'duration_s': seconds}, 'controller': ctl}
        hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(busy)]
        try:
            run = _launch(
                tmp,
                params,
                ['--time-mode', 'realtime', '--no-vibration', *(['--rt'] if rt else [])],
            )
        finally:
            for h in hogs:
                h.kill()
                h.wait()
        if run.returncode != 0:
            print(run.stdout[-2000:], run.stderr[-2000:], file=sys.stderr)
    time.sleep(0.5)
    stop.set()
    th.join()
    node.destroy_node()
    rclpy.shutdown()
    period = 1e6 / rate
    out = {
        k: float(v)
        for k, v in last.items()
        if k.startswith(('period_', 'meas_to_cmd', 'missed', 'samples'))
    }
    for k in ('p50', 'p99', 'max'):
        if f'period_{k}_us' in out:
            out[f'period_error_{k}_us'] = out[f'period_{k}_us'] - period
    ticks = out.get('period_count', 0.0) + out.get('missed_cycles', 0.0)
    out['missed_percent'] = 100.0 * out.get('missed_cycles', 0.0) / ticks if ticks else math.nan
    return out


def realtime_matrix(
    seconds: float, rates: list[float], loads: list[int], law_engine: str = 'compiled'
) -> list[dict[str, Any]]:
    """Every rate x load x (no --rt, --rt); prints the table the docs show."""
    rows = []
    for rate in rates:
        for load in loads:
            for rt in (False, True):
                got = realtime(seconds, rate, rt=rt, busy=load, law_engine=law_engine)
                rows.append(
                    {'rate_hz': rate, 'busy': load, 'rt': rt, 'law_engine': law_engine, **got}
                )
                print(
                    f'  {rate:5.0f} Hz, {load} busy, {"--rt" if rt else "no rt"}: '
                    + ', '.join(f'{k} {v:.1f}' for k, v in sorted(got.items())),
                    flush=True,
                )
    print()
    print(
        '| rate | busy | --rt | period p50 / p99 / max [us] | p99 error [us] | missed | '
        'latency p50 / p99 [us] |'
    )
    print('|---:|---:|---|---|---:|---:|---|')
    nan = float('nan')
    for r in rows:
        print(
            f'| {r["rate_hz"]:.0f} Hz | {r["busy"]} | {"yes" if r["rt"] else "no"} | '
            f'{r.get("period_p50_us", nan):.0f} / {r.get("period_p99_us", nan):.0f} / '
            f'{r.get("period_max_us", nan):.0f} | {r.get("period_error_p99_us", nan):.0f} | '
            f'{r.get("missed_percent", nan):.2f} % | '
            f'{r.get("meas_to_cmd_latency_p50_us", nan):.0f} / '
            f'{r.get("meas_to_cmd_latency_p99_us", nan):.0f} |'
        )
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--json', type=Path, default=None)
    p.add_argument('--samples', type=int, default=20000, help='lock-step samples')
    p.add_argument('--realtime-s', type=float, default=30.0)
    p.add_argument(
        '--record', action='store_true', help='also measure the lock-step with the recorder'
    )
    p.add_argument('--realtime', action='store_true', help='only the real-time matrix')
    p.add_argument('--rates', default='1000,5000', help='real-time matrix: rates [Hz]')
    p.add_argument('--busy', default='0,1', help='real-time matrix: busy-process counts')
    p.add_argument(
        '--law-engine',
        choices=('compiled', 'numpy'),
        default='compiled',
        help="real-time matrix: the controller's law_engine",
    )
    p.add_argument('--foxglove', action='store_true', help='only: without / with the bridge')
    p.add_argument('--repeat', type=int, default=3, help='--foxglove: runs of each')
    args = p.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.foxglove:
        doc = foxglove_matrix(args.samples, args.repeat)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps({'foxglove': doc}, indent=2) + '\n')
        return 0
    if args.realtime:
        rows = realtime_matrix(
            args.realtime_s,
            [float(r) for r in args.rates.split(',')],
            [int(b) for b in args.busy.split(',')],
            args.law_engine,
        )
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps({'realtime': rows}, indent=2) + '\n')
        return 0
    pp = ping_pong(5000)
    pp_raw = ping_pong(5000, raw=True)
    executor = os.environ.get('FSM_EXECUTOR', 'events')
    print(f'raw rclpy ping-pong ({executor} executor), message objects: {pp:,.0f} round trips/s')
    print(
        f'raw rclpy ping-pong ({executor} executor), CDR bytes:       {pp_raw:,.0f} round trips/s'
    )
    ls = lockstep(args.samples, record=False)
    rate = ls['steps_per_s']
    print(
        f'lock-step graph (plant + vibration + controller): {rate:,.0f} steps/s -> ratio '
        f'{rate / pp:.2f} to the message ping-pong, {rate / pp_raw:.2f} to the bytes one '
        '(target >= 0.7)'
    )
    doc: dict[str, Any] = {
        'ping_pong_round_trips_per_s': pp,
        'ping_pong_raw_round_trips_per_s': pp_raw,
        'lockstep': ls,
        'ratio': rate / pp,
        'ratio_raw': rate / pp_raw,
    }
    if args.record:
        lr = lockstep(args.samples, record=True)
        print(
            f'lock-step graph + recorder: {lr["steps_per_s"]:,.0f} steps/s -> ratio '
            f'{lr["steps_per_s"] / pp:.2f} / {lr["steps_per_s"] / pp_raw:.2f}'
        )
        doc['lockstep_recording'] = lr
    if args.realtime_s > 0:
        rt = realtime(args.realtime_s, 1000.0)
        print(
            f'real-time 1 kHz for {args.realtime_s:g} s: period p50 {rt.get("period_p50_us", float("nan")):.0f} us, '
            f'p99 {rt.get("period_p99_us", float("nan")):.0f} us, max {rt.get("period_max_us", float("nan")):.0f} us; '
            f'missed cycles {rt.get("missed_cycles", float("nan")):.0f}; '
            f'measurement-to-command latency p99 {rt.get("meas_to_cmd_latency_p99_us", float("nan")):.0f} us'
        )
        doc['realtime_1khz'] = rt
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
