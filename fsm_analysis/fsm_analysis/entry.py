"""Console entries of this package's nodes: the shim handles SIGINT/SIGTERM before anything heavy."""

from __future__ import annotations

from fsm_runtime.shim import run_node


def analysis() -> int:
    """`fsm-analysis-node`, `ros2 run fsm_analysis analysis`."""
    return run_node('fsm_analysis.node:main')


def replay() -> int:
    """`fsm-replay`, `ros2 run fsm_analysis replay`."""
    return run_node('fsm_analysis.player_node:main')
