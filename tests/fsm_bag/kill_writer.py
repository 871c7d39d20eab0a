"""Recorder stand-in for the kill test: writes at a steady rate until it is SIGKILLed.

Usage: python kill_writer.py BAG_DIR RATE_HZ FLUSH_INTERVAL_S COMPRESSION [MAX_FILE_SIZE]

Message i on /fsm/measured is a Vector3Stamped (rclpy class, serialize_message) with
x = i, y = -i, z = 0.5 and stamp i * period; every 10th sample also goes to /fsm/base_accel.
After every flush the process prints `DURABLE <n>` (n = messages on disk, all topics) and
`MEASURED <k>` (k = measured samples on disk), so the test knows what must survive.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import AccelStamped, Vector3Stamped
from rclpy.serialization import serialize_message

from fsm_bag import BagWriter, BagWriterOptions, contract_qos


def main() -> None:
    path, rate, interval, compression = (
        sys.argv[1],
        float(sys.argv[2]),
        float(sys.argv[3]),
        sys.argv[4],
    )
    max_size = int(sys.argv[5]) if len(sys.argv) > 5 else None
    period_ns = round(1e9 / rate)
    options = BagWriterOptions(
        compression=compression,  # type: ignore[arg-type]
        flush_interval_s=interval,
        chunk_size=64 * 1024,
        max_file_size=max_size,
    )
    writer = BagWriter(path, options=options)
    writer.add_topic(
        '/fsm/measured', 'geometry_msgs/msg/Vector3Stamped', qos=contract_qos('stream')
    )
    writer.add_topic(
        '/fsm/base_accel', 'geometry_msgs/msg/AccelStamped', qos=contract_qos('stream')
    )
    msg = Vector3Stamped()
    msg.header.frame_id = 'fsm_mirror'
    acc = AccelStamped()
    acc.header.frame_id = 'fsm_base'
    print('READY', flush=True)
    durable = 0
    measured_written: list[int] = []  # messages count at which each measured sample was written
    start = time.monotonic()
    i = 0
    while True:
        stamp = i * period_ns
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.vector.x, msg.vector.y, msg.vector.z = float(i), -float(i), 0.5
        writer.write('/fsm/measured', 10**9 + stamp, serialize_message(msg))
        measured_written.append(writer.message_count)
        if i % 10 == 0:
            acc.header.stamp = msg.header.stamp
            acc.accel.linear.x = float(i)
            writer.write('/fsm/base_accel', 10**9 + stamp, serialize_message(acc))
        now_durable = writer.durable_message_count
        if now_durable != durable:
            durable = now_durable
            # measured samples whose write finished at or before the durable count
            k = sum(1 for c in measured_written if c <= durable)
            print(f'DURABLE {durable} MEASURED {k}', flush=True)
        i += 1
        delay = start + i / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)


if __name__ == '__main__':
    main()
