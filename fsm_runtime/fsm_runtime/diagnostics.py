"""Periodic `/diagnostics` of one node.

Each status is named by the node's fully qualified name (`/fsm/controller`) and carries the
`hardware_id` of the device it speaks for (`HARDWARE_IDS`), so a `diagnostic_aggregator`
GenericAnalyzer groups them by name (`startswith: ['/fsm/']`) or by device; the shipped
analyser file is `fsm_bringup/fsm_bringup/config/diagnostics_aggregator.yaml` (see
docs/nodes.md, "Diagnostics").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Final

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from fsm_msgs_py.convert import ns_to_time
from fsm_msgs_py.topics import DIAGNOSTICS
from fsm_runtime import qos_profiles

# diagnostic_msgs levels as plain ints (the message constants are bytes)
OK: Final = 0
WARN: Final = 1
ERROR: Final = 2

#: The device each node's status speaks for (by node name); others: 'fsm'.
HARDWARE_IDS: Final = {
    'controller': 'fsm_mirror',
    'plant_sim': 'fsm_mirror_sim',
    'vibration': 'vibration_table',
    'analysis': 'fsm_recorder',
    'replay': 'fsm_player',
}


class Diagnostics:
    """Periodic `/diagnostics` publisher of one node (1 Hz by default)."""

    def __init__(
        self,
        node: Node,
        *,
        name: str,
        collect: Callable[[], tuple[int, str, Mapping[str, Any]]],
        period_s: float = 1.0,
        hardware_id: str | None = None,
        stamp_ns: Callable[[], int] | None = None,
    ) -> None:
        self.node = node
        #: The header stamp: the node's time base (one per run, see docs/nodes.md "Time").
        self.stamp_ns = stamp_ns or (lambda: node.get_clock().now().nanoseconds)
        self.name = name
        self.hardware_id = hardware_id or HARDWARE_IDS.get(node.get_name(), 'fsm')
        self.collect = collect
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name, qos_profiles.EVENTS)
        # Steady clock: under use_sim_time a ROS-time timer would follow the simulation.
        self.timer = node.create_timer(
            period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def publish(self) -> None:
        """Publish one status now."""
        level, message, values = self.collect()
        status = DiagnosticStatus(
            level=bytes([level]),
            name=self.name,
            message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = ns_to_time(max(0, int(self.stamp_ns())))
        self.pub.publish(arr)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)
