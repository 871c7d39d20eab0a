"""Synthetic publisher for the recorder tests: measured + command at a fixed rate.

Usage: python stream_publisher.py RATE_HZ SECONDS [--late TOPIC DELAY_S] [--subscribers N]
                                 [--linger S]

Sample i goes out on /fsm/measured and /fsm/command (contract QoS) as a Vector3Stamped with
x = i, y = -i, stamp i / RATE. It starts once both have N subscribers (default 1), prints
`READY`, then `PUBLISHED <i>` every 0.1 s and `DONE <n>` at the end. With --late, a
geometry_msgs/PointStamped publisher on TOPIC (best effort, depth 7) appears DELAY_S after
the start and publishes at 50 Hz (point.x = j), printing `LATE <j>` at the end. After the
end it stays `--linger` seconds (default 1: the reliable writers deliver) before it leaves.
"""

from __future__ import annotations

import argparse
import time

import rclpy
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from fsm_runtime import qos_profiles


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument('rate', type=float)
    p.add_argument('seconds', type=float)
    p.add_argument('--late', nargs=2, metavar=('TOPIC', 'DELAY_S'))
    p.add_argument('--subscribers', type=int, default=1)
    p.add_argument('--linger', type=float, default=1.0)
    args = p.parse_args()
    rclpy.init()
    node = rclpy.create_node('stream_publisher')
    meas = node.create_publisher(Vector3Stamped, '/fsm/measured', qos_profiles.STREAM_PUB)
    cmd = node.create_publisher(Vector3Stamped, '/fsm/command', qos_profiles.STREAM_PUB)
    while min(meas.get_subscription_count(), cmd.get_subscription_count()) < args.subscribers:
        time.sleep(0.01)
    print('READY', flush=True)
    period = 1.0 / args.rate
    n = round(args.seconds * args.rate)
    msg = Vector3Stamped()
    msg.header.frame_id = 'fsm_mirror'
    late = None
    late_j = 0
    t0 = time.perf_counter()
    next_print = t0 + 0.1
    next_late = 0.0
    for i in range(n):
        target = t0 + i * period
        now = time.perf_counter()
        if now < target:  # samples due within the same millisecond go out together
            time.sleep(max(target - now, 0.001))
            now = time.perf_counter()
        ns = round(i * period * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.vector.x, msg.vector.y = float(i), float(-i)
        meas.publish(msg)
        cmd.publish(msg)
        if args.late:
            if late is None and now - t0 >= float(args.late[1]):
                profile = QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=7,
                    reliability=ReliabilityPolicy.BEST_EFFORT,
                )
                late = node.create_publisher(PointStamped, args.late[0], profile)
                next_late = now + 0.2  # let it be discovered first
            if late is not None and now >= next_late:
                point = PointStamped()
                point.header.stamp = msg.header.stamp
                point.point.x = float(late_j)
                late.publish(point)
                late_j += 1
                next_late = now + 0.02
        if now >= next_print:
            print(f'PUBLISHED {i + 1}', flush=True)
            next_print = now + 0.1
    print(f'DONE {n}', flush=True)
    if args.late:
        print(f'LATE {late_j}', flush=True)
    time.sleep(args.linger)  # let the reliable writers deliver before the participant goes
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
