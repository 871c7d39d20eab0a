"""The controller's ROS parameters: flat names <-> `ControllerConfig`, in one place.

Every field of the config is a parameter, named by its dotted path (`pid.p`, `arc.k`), with
the spec its dataclass field carries; the sample time travels as `rate_hz` (ROS users think
in rates). The controller node, the scenario loader and the parameter reference all go
through `config_from_params` and `parameter_specs`, so a name maps to the config one way.
`NODE_SPECS` are the node's own parameters, which no core config validates.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from fsm_control.errors import ConfigError
from fsm_control.switching import ControllerConfig
from fsm_msgs_py.paramspec import ParamSpec
from fsm_msgs_py.units import BASE_FRAME, MIRROR_FRAME

__all__ = ['NODE_SPECS', 'config_from_params', 'core_specs', 'core_updates', 'parameter_specs']

NODE_SPECS: Final = (
    ParamSpec(
        name='autostart',
        default='active',
        description=(
            'Lifecycle state the node brings itself to at start: active (configure, then '
            'activate), inactive (configure only: fsm-launch --no-activate), unconfigured '
            '(a lifecycle manager drives it through the lifecycle_msgs services)'
        ),
        choices=('active', 'inactive', 'unconfigured'),
        read_only=True,
    ),
    ParamSpec(
        name='deactivate_output',
        default='zero',
        description=(
            'What the actuator gets on deactivate: zero (one 0 V command) or hold (no further '
            'command: the amplifier keeps the last one, and activation continues from it)'
        ),
        choices=('zero', 'hold'),
    ),
    ParamSpec(
        name='watchdog_timeout',
        default=0.2,
        description='No valid measurement for this long -> 0 V',
        unit='s',
        min=1e-4,
        max=60.0,
    ),
    ParamSpec(
        name='lossless',
        default=True,
        description='Reliable subscriptions (lock-step); false: sensor-data QoS',
        read_only=True,
    ),
    ParamSpec(
        name='measured_frame_id',
        default=MIRROR_FRAME,
        description=(
            'Frame id a measurement must carry (others are dropped and counted: a wrong topic '
            "wired into measured); '' accepts any"
        ),
        read_only=True,
    ),
    ParamSpec(
        name='accelerometer_type',
        default='accel',
        description=(
            'Message type of the feedforward input on accelerometer: accel '
            '(geometry_msgs/AccelStamped, linear x, y) or imu (sensor_msgs/Imu, its '
            'linear_acceleration x, y: what a gimbal IMU publishes)'
        ),
        choices=('accel', 'imu'),
        read_only=True,
    ),
    ParamSpec(
        name='accelerometer_frame_id',
        default=BASE_FRAME,
        description="Frame id a reading must carry (others are dropped and counted); '' any",
        read_only=True,
    ),
    ParamSpec(
        name='subscribe_accelerometer',
        default=False,
        description=(
            'Subscribe the accelerometer from the start, not only once a feedforward is on: a '
            'feedforward switched on at run time in lock-step then has the reading of every '
            'sample from its first one (the plant publishes readings only to listeners)'
        ),
        read_only=True,
    ),
    ParamSpec(
        name='accelerometer_sync',
        default='auto',
        description=(
            'stamp: a measurement waits for the reading of its own stamp (deterministic '
            'lock-step); latest: the newest reading; auto: stamp when lossless, else latest'
        ),
        choices=('auto', 'stamp', 'latest'),
        read_only=True,
    ),
    ParamSpec(
        name='accelerometer_timeout',
        default=0.01,
        description=(
            'A reading older than this (by stamp) than the measurement is stale, and a '
            'measurement waits at most this long (wall time) for its reading: the '
            'feedforward then drops out (fades), the feedback goes on'
        ),
        unit='s',
        min=1e-4,
        max=10.0,
    ),
    ParamSpec(
        name='law_engine',
        default='compiled',
        description=(
            'Step of PID, DOB and ARC: compiled (fsm_control.kernel, numba: the step the '
            'engine runs, ~4x cheaper per sample; it loads on a thread after configure and '
            'numpy steps until then, on the same states) or numpy (the reference '
            'implementation; equal within 1e-12)'
        ),
        choices=('compiled', 'numpy'),
        read_only=True,
    ),
    ParamSpec(
        name='state_every',
        default=1,
        description='Publish controller/state every N samples (0: never)',
        min=0,
        max=100000,
    ),
)
#: Names a flat parameter set may hold that are not the core's: the node's and ROS's own.
_NOT_CORE: Final = frozenset({s.name for s in NODE_SPECS} | {'use_sim_time'})


def core_specs(config: ControllerConfig | None = None) -> list[ParamSpec]:
    """The specs of every config field (`dt` as `rate_hz`), defaults from `config`."""
    specs = []
    for spec in (config or ControllerConfig()).params():
        if spec.name == 'dt':
            spec = ParamSpec(
                name='rate_hz',
                default=1.0 / spec.default,
                description='Control rate',
                unit='Hz',
                min=1.0,
                read_only=True,
            )
        specs.append(spec)
    return specs


def parameter_specs(config: ControllerConfig | None = None) -> list[ParamSpec]:
    """Everything the controller node declares."""
    return [*core_specs(config), *NODE_SPECS]


def core_updates(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Flat parameter values -> `ControllerConfig.with_updates` names and types.

    Node-level names are skipped; `rate_hz` becomes `dt`; arrays become tuples.
    """
    out: dict[str, Any] = {}
    for name, value in flat.items():
        if name in _NOT_CORE:
            continue
        if name == 'rate_hz':
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                msg = f'rate_hz must be > 0, got {value!r}'
                raise ConfigError(msg)
            out['dt'] = 1.0 / float(value)
        elif name in ('model.num', 'model.den'):
            out[name] = tuple(float(v) for v in value)
        else:
            out[name] = value
    return out


def config_from_params(
    flat: Mapping[str, Any], base: ControllerConfig | None = None
) -> ControllerConfig:
    """A validated config from flat parameters over `base` (ConfigError with the reason)."""
    updates = core_updates(flat)
    base = base or ControllerConfig()
    return base.with_updates(updates) if updates else base
