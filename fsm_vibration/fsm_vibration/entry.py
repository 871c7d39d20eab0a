"""Console entries of this package's nodes: the shim handles SIGINT/SIGTERM before anything heavy."""

from __future__ import annotations

from fsm_runtime.shim import run_node


def main() -> int:
    """`fsm-vibration`, `ros2 run fsm_vibration vibration_source`."""
    return run_node('fsm_vibration.node:main')
