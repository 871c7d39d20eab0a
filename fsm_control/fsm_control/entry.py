"""Console entries of this package's nodes: the shim handles SIGINT/SIGTERM before anything heavy."""

from __future__ import annotations

from fsm_runtime.shim import run_node


def main() -> int:
    """`fsm-controller`, `ros2 run fsm_control controller`."""
    return run_node('fsm_control.node:main')
