"""The analysis node's ROS parameters: flat names <-> recorder and live-analysis settings.

Used by the analysis node and the parameter reference; the node's gate, discovery and drain
parameters are read by the node itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from fsm_analysis.live import LiveSettings
from fsm_analysis.recorder import RecorderSettings
from fsm_msgs_py import topics
from fsm_msgs_py.paramspec import ParamSpec

NODE_SPECS: Final = (
    ParamSpec(
        name='topics',
        default=list(topics.DEFAULT_RECORD_TOPICS),
        description='Topics to record (relative names are under the node namespace)',
        read_only=True,
    ),
    ParamSpec(
        name='output',
        default='',
        description='Bag directory to record into (must not exist); empty: no recording',
        read_only=True,
    ),
    ParamSpec(
        name='compression',
        default='zstd',
        description='MCAP chunk compression',
        choices=('zstd', 'lz4', 'none'),
        read_only=True,
    ),
    ParamSpec(
        name='max_file_size',
        default=0,
        description='Split the bag when a file would exceed this (0: never)',
        unit='bytes',
        min=0,
        read_only=True,
    ),
    ParamSpec(
        name='max_file_duration_s',
        default=0.0,
        description='Split the bag after this much log time per file (0: never)',
        unit='s',
        min=0.0,
        read_only=True,
    ),
    ParamSpec(
        name='flush_interval_s',
        default=1.0,
        description='Write (and fsync) the chunk in progress at least this often; a SIGKILL loses at most this (0: only full chunks)',
        unit='s',
        min=0.0,
        max=3600.0,
        read_only=True,
    ),
    ParamSpec(
        name='fsync',
        default=True,
        description='fsync after each flush (survives power loss, not only a killed process)',
        read_only=True,
    ),
    ParamSpec(
        name='chunk_size',
        default=1 << 20,
        description='Uncompressed bytes per MCAP chunk',
        unit='bytes',
        min=1024,
        max=1 << 30,
        read_only=True,
    ),
    ParamSpec(
        name='history_depth',
        default=0,
        description=(
            'History of the recording subscriptions: 0 keeps all (acknowledges only what it '
            'holds, so a lock-step graph waits for the recorder and nothing is lost); N keeps '
            'the last N (a recorder that falls N behind loses samples, counted)'
        ),
        min=0,
        max=1000000,
        read_only=True,
    ),
    ParamSpec(
        name='discovery_period_s',
        default=0.5,
        description='Poll the graph for new topics / publishers this often',
        unit='s',
        min=0.05,
        max=60.0,
        read_only=True,
    ),
    ParamSpec(
        name='gate_topic',
        default=topics.MEASURED.name,
        description=(
            'Subscribed only once it has a publisher and every other subscription has matched '
            'the publishers the graph shows, the graph unchanged for 0.5 s (a lock-step plant '
            'waiting for its subscribers then starts when the recorder hears everything); '
            'empty: no gate'
        ),
        read_only=True,
    ),
    ParamSpec(
        name='gate_timeout_s',
        default=3.0,
        description=(
            'Open the gate at most this long after the gate topic got its first publisher, '
            'even if some publishers are not matched yet'
        ),
        unit='s',
        min=0.0,
        max=600.0,
        read_only=True,
    ),
    ParamSpec(
        name='gate_publishers',
        default=[''],
        description=(
            'Topics whose publisher the recorder must have matched before the gate opens, '
            'whether the graph shows it yet or not (fsm-launch lists what its nodes publish); '
            "[''] for none"
        ),
        read_only=True,
    ),
    ParamSpec(
        name='defer_topics',
        default=[''],
        description=(
            'Topics subscribed only after the first /clock message once the gate is open (at '
            'once when no /clock publisher exists), for sources that publish to whoever '
            "subscribes first; [''] for none (the suite's vibration source waits for /clock)"
        ),
        read_only=True,
    ),
    ParamSpec(
        name='drain_timeout_s',
        # A cap, not a wait: draining ends after 0.1 s without messages. 1 s takes a backlog
        # of ~30 k messages (a recorder that fell behind) and keeps fsm-launch's stop < 2 s.
        default=1.0,
        description=(
            'On shutdown, keep taking in-flight messages for up to this long (draining ends '
            'after 0.1 s without one; progress is logged as "drained N messages")'
        ),
        unit='s',
        min=0.0,
        max=60.0,
        read_only=True,
    ),
    ParamSpec(
        name='analysis',
        default=True,
        description='Live error statistics and spectrum',
        read_only=True,
    ),
    ParamSpec(
        name='window_s',
        default=1.0,
        description='Window of the rolling MAX / MEAN / RMS',
        unit='s',
        min=1e-3,
        max=3600.0,
        read_only=True,
    ),
    ParamSpec(
        name='asd_window_s',
        default=2.0,
        description='Window of the Welch ASD',
        unit='s',
        min=1e-3,
        max=3600.0,
        read_only=True,
    ),
    ParamSpec(
        name='asd_nperseg',
        default=1024,
        description='Welch segment length (samples)',
        min=8,
        max=1 << 20,
        read_only=True,
    ),
    ParamSpec(
        name='publish_rate_hz',
        default=2.0,
        description='Publish the live statistics this often',
        unit='Hz',
        min=0.01,
        max=100.0,
        read_only=True,
    ),
    ParamSpec(
        name='log_period_s',
        default=10.0,
        description='Log the live statistics and recording state this often (0: never)',
        unit='s',
        min=0.0,
        max=3600.0,
        read_only=True,
    ),
)


def recorder_settings(values: Mapping[str, Any], *, recorder: str) -> RecorderSettings:
    """What the recording parameters say (AnalysisError with the reason)."""
    return RecorderSettings(
        output=str(values['output']),
        compression=str(values['compression']),
        max_file_size=int(values['max_file_size']),
        max_file_duration_s=float(values['max_file_duration_s']),
        flush_interval_s=float(values['flush_interval_s']),
        fsync=bool(values['fsync']),
        chunk_size=int(values['chunk_size']),
        custom_data={'recorder': recorder},
    )


def live_settings(values: Mapping[str, Any]) -> LiveSettings:
    """What the live-analysis parameters say (AnalysisError with the reason)."""
    return LiveSettings(
        window_s=float(values['window_s']),
        asd_window_s=float(values['asd_window_s']),
        asd_nperseg=int(values['asd_nperseg']),
    )


def parameter_specs() -> tuple[ParamSpec, ...]:
    """Everything the analysis node declares."""
    return NODE_SPECS


__all__ = ['NODE_SPECS', 'live_settings', 'parameter_specs', 'recorder_settings']
