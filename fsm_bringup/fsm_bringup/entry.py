"""Console entries of this package's nodes: the shim handles SIGINT/SIGTERM before anything heavy."""

from __future__ import annotations

from fsm_runtime.shim import run_node


def launch() -> int:
    """`fsm-launch`, `ros2 run fsm_bringup launch` (checks `stop_requested` itself)."""
    return run_node('fsm_bringup.launch:main')


def foxglove_bridge() -> int:
    """`fsm-foxglove-bridge`, `ros2 run fsm_bringup foxglove_bridge`."""
    return run_node('fsm_bringup.foxglove_bridge:main')
