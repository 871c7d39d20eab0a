"""Console entries of this package's nodes: the shim handles SIGINT/SIGTERM before anything heavy."""

from __future__ import annotations

from fsm_runtime.shim import run_node


def main() -> int:
    """`fsm-plant-sim`, `ros2 run fsm_plant_sim plant_sim`."""
    return run_node('fsm_plant_sim.node:main')
