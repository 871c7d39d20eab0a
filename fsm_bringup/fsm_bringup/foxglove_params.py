"""The Foxglove bridge's parameters (light: the launcher checks parameter files by them)."""

from __future__ import annotations

from typing import Final

from fsm_msgs_py.paramspec import ParamSpec

SPECS: Final = (
    ParamSpec(
        name='host',
        default='127.0.0.1',
        description='Address the WebSocket server listens on (0.0.0.0: every interface)',
        read_only=True,
    ),
    ParamSpec(
        name='port',
        default=8765,
        description='WebSocket port (Foxglove: Open connection -> Foxglove WebSocket)',
        min=1,
        max=65535,
        read_only=True,
    ),
    ParamSpec(
        name='sample_rate_hz',
        default=50.0,
        description='Per-sample streams: the newest message of each, this often',
        unit='Hz',
        min=1.0,
        max=1000.0,
        read_only=True,
    ),
    ParamSpec(
        name='target',
        default='controller',
        description="Node whose parameters Foxglove's Parameters panel shows and sets",
        read_only=True,
    ),
    ParamSpec(
        name='service_timeout_s',
        default=5.0,
        description='How long a parameter read or set through the target node may take',
        unit='s',
        min=0.1,
        max=60.0,
        read_only=True,
    ),
)
