"""Recorder and analysis benchmark.

    python bench/recorder.py [--json PATH] [--seconds S] [--rates 1000,5000,20000] [--no-flood]
                             [--minutes M] [--busy N]

1. Recorder throughput and loss: a synthetic publisher process publishes `measured` and
   `command` (Vector3Stamped, contract QoS: reliable, KEEP_LAST 1000) at each rate for S
   seconds while `fsm-analysis-node` records them with its defaults (zstd, 1 s flush with
   fsync, live analysis on). Counted: what the publisher sent vs what the bag holds, the
   recorder's CPU while recording, messages/s, bag MB/s. `flood` publishes as fast as one
   Python process can. `--busy N` runs N busy processes of normal priority meanwhile (the
   recorder must keep up beside one: a user's computer is never idle).
2. `fsm-analyze` time per recorded minute: a synthetic M-minute 5 kHz bag of the suite's
   topics (measured, command, controller/state, base_accel, controller/mode, /clock every
   10 samples; two mode switches and a static/vibration change), analyzed as a library call
   (tables only, and with figures + report) and through the command line.

ROS experiments use ROS_DOMAIN_ID (default 47 here) and localhost discovery only.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault('ROS_DOMAIN_ID', '47')
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
os.environ.setdefault('MPLBACKEND', 'Agg')

BIN = Path(sys.executable).parent
TICK = os.sysconf('SC_CLK_TCK')


# -- the synthetic publisher (a child process: `recorder.py --publish RATE SECONDS`) ---------


def publish(rate: float, seconds: float) -> None:
    """Publish measured + command at `rate` (0: flat out) for `seconds`; print the counts."""
    import rclpy
    from geometry_msgs.msg import Vector3Stamped

    from fsm_runtime import qos_profiles

    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    meas = node.create_publisher(Vector3Stamped, '/fsm/measured', qos_profiles.STREAM_PUB)
    cmd = node.create_publisher(Vector3Stamped, '/fsm/command', qos_profiles.STREAM_PUB)
    while min(meas.get_subscription_count(), cmd.get_subscription_count()) < 1:
        time.sleep(0.01)
    time.sleep(0.3)
    msg = Vector3Stamped()
    msg.header.frame_id = 'fsm_mirror'
    print('READY', flush=True)
    t0 = time.perf_counter()
    i = 0
    while True:
        now = time.perf_counter()
        if now - t0 >= seconds:
            break
        due = round((now - t0) * rate) if rate > 0 else i + 64
        if i >= due:
            time.sleep(0.0005)
            continue
        for _ in range(min(due - i, 256)):  # what is due goes out now, the deadline still holds
            ns = i * 200_000
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            msg.vector.x = float(i)
            meas.publish(msg)
            cmd.publish(msg)
            i += 1
    elapsed = time.perf_counter() - t0
    print(f'DONE {i} {elapsed:.6f}', flush=True)
    time.sleep(1.0)  # reliable delivery of the tail
    node.destroy_node()
    rclpy.try_shutdown()


# -- recorder runs ---------------------------------------------------------------------------


def _cpu_s(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def _wait_line(
    path: Path, pattern: str, proc: subprocess.Popen[bytes], timeout: float
) -> re.Match[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        match = re.search(pattern, path.read_text(errors='replace'))
        if match:
            return match
        if proc.poll() is not None:
            msg = f'{proc.args!r} exited: {path.read_text(errors="replace")[-2000:]}'
            raise RuntimeError(msg)
        time.sleep(0.02)
    msg = f'timeout waiting for {pattern!r} in {path}'
    raise RuntimeError(msg)


def record_run(rate: float, seconds: float, work: Path) -> dict[str, Any]:
    """One recorder run at `rate` samples/s (2 messages per sample)."""
    from fsm_bag import open_bag

    bag = work / f'bag_{int(rate)}'
    rec_log, pub_log = work / f'rec_{int(rate)}.log', work / f'pub_{int(rate)}.log'
    env = dict(os.environ)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        with open(rec_log, 'wb') as handle:
            rec = subprocess.Popen(
                [str(BIN / 'fsm-analysis-node'), '--ros-args', '-r', '__ns:=/fsm', '-p', f'output:={bag}', '-p', 'topics:=[measured, command]'],
                stdout=handle, stderr=subprocess.STDOUT, env=env, start_new_session=True,
            )  # fmt: skip
        procs.append(rec)
        _wait_line(rec_log, r'analysis ready', rec, 60)
        with open(pub_log, 'wb') as handle:
            pub = subprocess.Popen(
                [sys.executable, __file__, '--publish', str(rate), str(seconds)],
                stdout=handle, stderr=subprocess.STDOUT, env=env, start_new_session=True,
            )  # fmt: skip
        procs.append(pub)
        _wait_line(pub_log, r'READY', pub, 60)
        cpu0, wall0 = _cpu_s(rec.pid), time.monotonic()
        done = _wait_line(pub_log, r'DONE (\d+) ([\d.]+)', pub, seconds + 60)
        cpu1, wall1 = _cpu_s(rec.pid), time.monotonic()
        samples, elapsed = int(done.group(1)), float(done.group(2))
        pub.wait(timeout=30)
        time.sleep(1.5)  # the recorder drains its queue
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
    with open_bag(bag) as b:
        counts = {name: info.count for name, info in b.topics.items()}
        size = b.size
    published = 2 * samples
    recorded = counts.get('/fsm/measured', 0) + counts.get('/fsm/command', 0)
    log = rec_log.read_text(errors='replace')
    reported = sum(
        int(m) for m in re.findall(r'/fsm/(?:measured|command): \d+, (\d+) missing', log)
    )
    return {
        'target_rate_hz': rate,
        'achieved_rate_hz': samples / elapsed,
        'seconds': elapsed,
        'published': published,
        'recorded': recorded,
        'lost': published - recorded,
        'loss_percent': 100.0 * (published - recorded) / published if published else 0.0,
        'messages_per_s': recorded / elapsed,
        'bag_bytes': size,
        'bag_mb_per_s': size / elapsed / 1e6,
        'payload_mb_per_s': recorded * 52 / elapsed / 1e6,
        'recorder_cpu_percent': 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        'recorder_reported_missing': reported,
    }


# -- fsm-analyze timing -------------------------------------------------------------------


def synthetic_bag(path: Path, minutes: float) -> Path:
    """A `minutes` long 5 kHz recording with two mode switches and a vibration change."""
    import numpy as np

    from fsm_analysis.engine import Trace
    from fsm_analysis.synthetic import write_trace_bag

    n = round(minutes * 60 * 5000)
    rng = np.random.default_rng(0)
    measured = rng.normal(0.0, 2e-6, size=(n, 1, 2))
    measured[n // 2 :] *= 40.0
    mode_ids = np.zeros(n, dtype=np.int64)
    mode_ids[n // 4 : n // 2] = 2
    mode_ids[3 * n // 4 :] = 1
    trace = Trace(
        dt=2e-4,
        seeds=(0,),
        reference=np.zeros((n, 1, 2)),
        measured=measured,
        theta=measured,
        command=rng.normal(0.0, 0.1, size=(n, 1, 2)),
        disturbance=np.zeros((n, 1, 2)),
        estimate=rng.normal(0.0, 0.01, size=(n, 1, 2)),
        mode_ids=mode_ids,
    )
    accel = rng.normal(0.0, 17.0, size=(n, 2))
    accel[: n // 2] = 0.0
    return write_trace_bag(path, trace, accel=accel, clock_every=10)


def analyze_timing(minutes: float, work: Path) -> dict[str, Any]:
    """Seconds per recorded minute: library (tables), library (tables + figures), CLI."""
    from fsm_analysis.bag_analysis import analyze_bag, write_outputs
    from fsm_bag import open_bag

    t = time.perf_counter()
    bag = synthetic_bag(work / 'minutes', minutes)
    build = time.perf_counter() - t
    with open_bag(bag) as b:
        messages, size = b.message_count, b.size
    t = time.perf_counter()
    result = analyze_bag(bag)
    tables = time.perf_counter() - t
    t = time.perf_counter()
    write_outputs(result, work / 'report')
    figures = time.perf_counter() - t
    t = time.perf_counter()
    cli = subprocess.run(
        [str(BIN / 'fsm-analyze'), str(bag), '--out', str(work / 'cli'), '--json', str(work / 'cli.json'), '--quiet'],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    cli_s = time.perf_counter() - t
    if cli.returncode != 0:
        msg = f'fsm-analyze failed: {cli.stderr}'
        raise RuntimeError(msg)
    return {
        'minutes': minutes,
        'messages': messages,
        'bag_mb': size / 1e6,
        'segments': len(result.segments),
        'build_bag_s': build,
        'analyze_s_per_min': tables / minutes,
        'analyze_with_figures_s_per_min': (tables + figures) / minutes,
        'cli_s_per_min': cli_s / minutes,
    }


def main() -> int:
    """Run the benchmark and print the tables."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--json', type=Path, default=None, help='write the results here')
    p.add_argument('--seconds', type=float, default=5.0, help='publishing time per rate')
    p.add_argument('--rates', default='1000,5000,20000', help='samples/s (x2 messages)')
    p.add_argument('--no-flood', action='store_true', help='skip the flat-out run')
    p.add_argument(
        '--minutes', type=float, default=1.0, help='length of the analyzed bag (0: skip part 2)'
    )
    p.add_argument('--busy', type=int, default=0, help='busy processes while recording')
    p.add_argument(
        '--publish', nargs=2, type=float, metavar=('RATE', 'SECONDS'), help=argparse.SUPPRESS
    )
    args = p.parse_args()
    if args.publish:
        publish(args.publish[0], args.publish[1])
        return 0
    rates = [float(r) for r in args.rates.split(',') if r.strip()]
    if not args.no_flood:
        rates.append(0.0)
    work = Path(tempfile.mkdtemp(prefix='fsm-bench-recorder-'))
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(args.busy)]
    try:
        runs = []
        for rate in rates:
            print(
                f'recording at {rate:g} samples/s ...' if rate else 'recording flat out ...',
                file=sys.stderr,
                flush=True,
            )
            runs.append(record_run(rate, args.seconds, work))
        for hog in hogs:
            hog.kill()
            hog.wait()
        timing: dict[str, Any] | None = None
        if args.minutes > 0:
            print('analyzing ...', file=sys.stderr, flush=True)
            timing = analyze_timing(args.minutes, work)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
        shutil.rmtree(work, ignore_errors=True)
    print(
        f'Recorder: measured + command, {args.seconds:g} s per rate, defaults (zstd, 1 s flush + fsync, live analysis)'
        + (f', beside {args.busy} busy process(es)' if args.busy else '')
    )
    print(
        f'{"rate [Hz]":>10s} {"achieved":>9s} {"published":>10s} {"recorded":>9s} {"lost":>6s} {"reported":>9s} {"msg/s":>8s} {"bag MB/s":>9s} {"CPU %":>6s}'
    )
    for r in runs:
        label = f'{r["target_rate_hz"]:.0f}' if r['target_rate_hz'] else 'flood'
        print(
            f'{label:>10s} {r["achieved_rate_hz"]:9.0f} {r["published"]:10d} {r["recorded"]:9d} '
            f'{r["lost"]:6d} {r["recorder_reported_missing"]:9d} {r["messages_per_s"]:8.0f} {r["bag_mb_per_s"]:9.3f} {r["recorder_cpu_percent"]:6.0f}'
        )
    t = timing
    if t is not None:
        print(
            f'\nfsm-analyze, {t["minutes"]:g} min at 5 kHz ({t["messages"]} messages, {t["bag_mb"]:.1f} MB, '
            f'{t["segments"]} segments): tables {t["analyze_s_per_min"]:.2f} s/min, with figures '
            f'and report {t["analyze_with_figures_s_per_min"]:.2f} s/min, command line '
            f'{t["cli_s_per_min"]:.2f} s/min'
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            'recorder': runs,
            'analyze': timing,
            'seconds_per_rate': args.seconds,
            'busy': args.busy,
        }
        args.json.write_text(json.dumps(doc, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
