"""Topic names and types of the suite (all names relative, under `/fsm` by default)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

QosKind = Literal['stream', 'latched', 'events', 'clock']

DEFAULT_NAMESPACE: Final = '/fsm'
#: Prefix of the mode entry in the names of `controller/state` (`CONTROLLER_STATE`).
MODE_PREFIX: Final = 'mode/'


@dataclass(frozen=True, kw_only=True)
class TopicSpec:
    """One topic of the contract.

    `qos` names the profile in `fsm_msgs_py.qos`: `stream` for per-sample data (reliable,
    transient-local publisher with a deep history, so lock-step, sensor-data and recording
    subscribers can all match), `latched` for transient-local state, `events` for low-rate
    event topics (ROS's own, the analysis outputs), `clock` for `/clock`.
    """

    name: str
    type: str
    unit: str
    description: str
    qos: QosKind = 'stream'
    #: Who publishes it in a graph of this suite (or beside it), for the README's table.
    publisher: str = ''


MEASURED: Final = TopicSpec(
    name='measured',
    type='geometry_msgs/msg/Vector3Stamped',
    unit='rad',
    description='Measured mirror angle: x tip, y tilt (z unused, 0). Stamp = sample time.',
    publisher='plant sim or a mirror driver',
)
REFERENCE: Final = TopicSpec(
    name='reference',
    type='geometry_msgs/msg/Vector3Stamped',
    unit='rad',
    description='Line-of-sight reference from the gimbal stack: x tip, y tilt. Default 0.',
    publisher='gimbal stack (default 0)',
)
COMMAND: Final = TopicSpec(
    name='command',
    type='geometry_msgs/msg/Vector3Stamped',
    unit='V',
    description='Voice-coil voltage command: x tip, y tilt. Stamp = stamp of the measurement.',
    publisher="controller (stamp = the measurement's)",
)
BASE_ACCEL: Final = TopicSpec(
    name='base_accel',
    type='geometry_msgs/msg/AccelStamped',
    unit='m/s^2, rad/s^2',
    description='Acceleration of the mirror base (after the mount): linear x -> tip, y -> tilt.',
    publisher='vibration source',
)
ACCELEROMETER: Final = TopicSpec(
    name='accelerometer',
    type='geometry_msgs/msg/AccelStamped',
    unit='m/s^2',
    description=(
        'What the accelerometer on the mirror base reads (its noise, bandwidth, latency, scale '
        'and cross-axis errors): linear x, y. Stamp = the sample it comes with. The '
        'feedforward input (a gimbal IMU may stand in: sensor_msgs/Imu, by parameter).'
    ),
    publisher='plant sim, or a gimbal IMU / accelerometer driver',
)
CONTROLLER_STATE: Final = TopicSpec(
    name='controller/state',
    type='sensor_msgs/msg/JointState',
    unit='rad, rad/s, V',
    description=(
        'Controller state, one JointState per sample: name = [tip, tilt, mode/<label>] '
        '(label: the mode, or <mode>+<feedforward> while a feedforward is on, e.g. arc+adaptive), '
        'position = [error tip, error tilt, mode id] (rad), '
        'velocity = [velocity estimate tip, tilt, 0] (rad/s), '
        'effort = [disturbance estimate tip, tilt (V, input-equivalent), 0]'
    ),
    publisher='controller',
)
CONTROLLER_MODE: Final = TopicSpec(
    name='controller/mode',
    type='std_msgs/msg/String',
    unit='',
    description='Active control mode, latched (transient local); published on every change.',
    qos='latched',
    publisher='controller',
)
ERROR_STATS: Final = TopicSpec(
    name='analysis/error_stats',
    type='std_msgs/msg/Float64MultiArray',
    unit='rad',
    description='Rolling MAX, MEAN, RMS of the error per axis: rows tip, tilt; columns max, mean, rms.',
    qos='events',
    publisher='analysis node',
)
ERROR_SPECTRUM: Final = TopicSpec(
    name='analysis/error_asd',
    type='std_msgs/msg/Float64MultiArray',
    unit='rad/sqrt(Hz)',
    description='Welch amplitude spectral density of the error: rows frequency (Hz), tip, tilt.',
    qos='events',
    publisher='analysis node',
)
CLOCK: Final = TopicSpec(
    name='/clock',
    type='rosgraph_msgs/msg/Clock',
    unit='s',
    description='Simulated time, owned by the plant simulator in lock-step mode.',
    qos='clock',
    publisher='plant sim in lock-step',
)
DIAGNOSTICS: Final = TopicSpec(
    name='/diagnostics',
    type='diagnostic_msgs/msg/DiagnosticArray',
    unit='',
    description='Health of every node: loop timing, rejected inputs, saturation, mode, watchdog.',
    qos='events',
    publisher='every node',
)
PARAMETER_EVENTS: Final = TopicSpec(
    name='/parameter_events',
    type='rcl_interfaces/msg/ParameterEvent',
    unit='',
    description='ROS parameter changes (mode switches appear here).',
    qos='events',
    publisher='every node (rcl)',
)

ALL_TOPICS: Final = (
    MEASURED,
    REFERENCE,
    COMMAND,
    BASE_ACCEL,
    ACCELEROMETER,
    CONTROLLER_STATE,
    CONTROLLER_MODE,
    ERROR_STATS,
    ERROR_SPECTRUM,
    CLOCK,
    DIAGNOSTICS,
    PARAMETER_EVENTS,
)

#: What the analysis node records by default.
DEFAULT_RECORD_TOPICS: Final = (
    MEASURED.name,
    REFERENCE.name,
    COMMAND.name,
    BASE_ACCEL.name,
    ACCELEROMETER.name,
    CONTROLLER_STATE.name,
    CONTROLLER_MODE.name,
    CLOCK.name,
    PARAMETER_EVENTS.name,
    DIAGNOSTICS.name,
)


def spec_for(name: str) -> TopicSpec:
    """Look a topic up by its relative (or absolute, for `/clock` etc.) name."""
    bare = name.rsplit('/fsm/', 1)[-1] if name.startswith('/fsm/') else name
    for spec in ALL_TOPICS:
        if spec.name in (name, bare):
            return spec
    msg = f'unknown topic {name!r}; known: {", ".join(s.name for s in ALL_TOPICS)}'
    raise KeyError(msg)


def resolve(name: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Fully qualified topic name: relative names go under `namespace`."""
    if name.startswith('/'):
        return name
    ns = namespace.strip('/')
    return f'/{ns}/{name}' if ns else f'/{name}'
