"""The plant simulator's ROS parameters: flat names <-> `PlantConfig`, in one place.

ROS parameters are scalars or flat arrays, so structured fields are spelled out:
resonances as two parallel arrays, optional values as 0 meaning "off". The plant node, the
scenario loader and the parameter reference all use `CORE_SPECS` and
`plant_config_from_params`; `NODE_SPECS` are the node's own (time model, pacing).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any, Final

from fsm_msgs_py.paramspec import ParamSpec, SpecRow, table_specs
from fsm_plant_sim.config import PlantConfig, Resonance
from fsm_plant_sim.errors import PlantError

#: Plant parameters that may change while the simulation runs.
RUNTIME: Final = frozenset({'sensor.noise_rms', 'coupling'})

#: name -> (description, unit, min, max): the core's own checks give the reasons.
_TABLE: Final[dict[str, SpecRow]] = {
    'model.num': (
        'Numerator of the true plant, highest power first (paper eq. 1)',
        'model unit/V',
        None,
        None,
    ),
    'model.den': (
        'Denominator of the true plant, highest power first (paper eq. 1)',
        '',
        None,
        None,
    ),
    'model.unit_rad': ('Output unit of the model in rad (1e-3: V -> mrad)', 'rad', 0.0, None),
    'model.delay_s': ('Pure delay of the actuator path', 's', 0.0, None),
    'gain_error': ('Relative error of the true gain against the model', '', -1.0, None),
    'damping_error': ('Relative error of the true b1 (damping) against the model', '', -1.0, None),
    'stiffness_error': (
        'Relative error of the true b0 (stiffness) against the model',
        '',
        -1.0,
        None,
    ),
    'resonance_hz': ('Extra structural resonances in series (frequencies)', 'Hz', None, None),
    'resonance_zeta': ('Damping ratios of the extra resonances', '', None, None),
    'sensor.noise_rms': ('White sensor noise, RMS', 'rad', 0.0, None),
    'sensor.noise_color_hz': (
        'Noise colouring cutoff (first order, same RMS); 0 = white',
        'Hz',
        0.0,
        None,
    ),
    'sensor.quantization': ('Sensor resolution (quantization step); 0 = none', 'rad', 0.0, None),
    'sensor.bandwidth_hz': ('Sensor bandwidth (first-order low-pass); 0 = ideal', 'Hz', 0.0, None),
    'sensor.latency_samples': ('Measurement latency', 'samples', 0, None),
    'command_limit': ('Amplifier limit of the command', 'V', 0.0, None),
    'command_latency_samples': ('Computation/command latency', 'samples', 0, None),
    'substeps': ('Sub-steps per period for a disturbance given at a finer rate', '', 1, 1000),
    'coupling': (
        'Base acceleration -> input-equivalent disturbance, per axis (tip, tilt)',
        'V/(m/s^2)',
        None,
        None,
    ),
    'coupling_path_hz': (
        'Mode of the disturbance path (the mount rocking, unit DC gain); 0 = a pure gain',
        'Hz',
        0.0,
        None,
    ),
    'coupling_path_zeta': ('Damping ratio of the disturbance path mode', '', 0.0, None),
    'rotation_coupling': (
        'Base angular acceleration -> disturbance, per axis (unseen by the accelerometer)',
        'V/(rad/s^2)',
        None,
        None,
    ),
    'disturbance_hold': (
        'Disturbance within a period: zero (held at the sample) or linear (to the next sample)',
        '',
        None,
        None,
    ),
    'accelerometer.noise_density_ug': ('Accelerometer noise density', 'ug/sqrt(Hz)', 0.0, None),
    'accelerometer.bandwidth_hz': (
        'Accelerometer bandwidth (first order); 0 = ideal',
        'Hz',
        0.0,
        None,
    ),
    'accelerometer.latency_samples': ('Accelerometer latency', 'samples', 1, None),
    'accelerometer.scale_error': ('Accelerometer scale-factor error (x, y)', '', None, None),
    'accelerometer.cross_axis': (
        'Accelerometer cross-axis sensitivity (x<-y, y<-x)',
        '',
        None,
        None,
    ),
}


def _opt(value: Any) -> float | None:
    v = float(value)
    return None if v == 0.0 else v


def plant_config_from_params(
    flat: Mapping[str, Any], base: PlantConfig | None = None
) -> PlantConfig:
    """Build a validated `PlantConfig` from flat parameters (unknown names are an error)."""
    cfg = base or PlantConfig()
    unknown = set(flat) - set(_TABLE)
    if unknown:
        msg = f'unknown plant parameter(s): {", ".join(sorted(unknown))}'
        raise PlantError(msg)
    model = cfg.model
    sensor = cfg.sensor
    top: dict[str, Any] = {}
    m: dict[str, Any] = {}
    s: dict[str, Any] = {}
    acc: dict[str, Any] = {}
    for key, value in flat.items():
        head, _, rest = key.partition('.')
        if head == 'accelerometer':
            if rest == 'latency_samples':
                acc[rest] = int(value)
            elif rest in ('scale_error', 'cross_axis'):
                acc[rest] = tuple(float(v) for v in value)
            else:
                acc[rest] = float(value)
        elif key in ('coupling_path_hz', 'coupling_path_zeta'):
            continue
        elif key == 'disturbance_hold':
            top[key] = str(value)
        elif head == 'model':
            m[rest] = tuple(float(v) for v in value) if rest in ('num', 'den') else float(value)
        elif head == 'sensor':
            if rest in ('noise_color_hz', 'bandwidth_hz'):
                s[rest] = _opt(value)
            elif rest == 'latency_samples':
                s[rest] = int(value)
            else:
                s[rest] = float(value)
        elif key in ('command_latency_samples', 'substeps'):
            top[key] = int(value)
        elif key in ('coupling', 'rotation_coupling'):
            top[key] = tuple(float(v) for v in value)
        elif key not in ('resonance_hz', 'resonance_zeta'):
            top[key] = float(value)
    if 'resonance_hz' in flat or 'resonance_zeta' in flat:
        hz = [float(v) for v in flat.get('resonance_hz', [r.f_hz for r in cfg.resonances])]
        zeta = [float(v) for v in flat.get('resonance_zeta', [r.zeta for r in cfg.resonances])]
        if len(hz) != len(zeta):
            msg = (
                f'resonance_hz and resonance_zeta need equal lengths, got {len(hz)} and {len(zeta)}'
            )
            raise PlantError(msg)
        top['resonances'] = tuple(Resonance(f_hz=f, zeta=z) for f, z in zip(hz, zeta, strict=True))
    if 'coupling_path_hz' in flat or 'coupling_path_zeta' in flat:
        old = cfg.coupling_path
        path_hz = float(flat.get('coupling_path_hz', old.f_hz if old else 0.0))
        path_zeta = float(flat.get('coupling_path_zeta', old.zeta if old else 0.1))
        top['coupling_path'] = Resonance(f_hz=path_hz, zeta=path_zeta) if path_hz > 0 else None
    try:
        return replace(
            cfg,
            model=replace(model, **m) if m else model,
            sensor=replace(sensor, **s) if s else sensor,
            accelerometer=replace(cfg.accelerometer, **acc) if acc else cfg.accelerometer,
            **top,
        )
    except (TypeError, ValueError) as exc:
        if isinstance(exc, PlantError):
            raise
        raise PlantError(str(exc)) from exc


def plant_params(cfg: PlantConfig) -> dict[str, Any]:
    """Flatten a `PlantConfig` to the parameter names of `CORE_SPECS`."""
    return {
        'model.num': list(cfg.model.num),
        'model.den': list(cfg.model.den),
        'model.unit_rad': cfg.model.unit_rad,
        'model.delay_s': cfg.model.delay_s,
        'gain_error': cfg.gain_error,
        'damping_error': cfg.damping_error,
        'stiffness_error': cfg.stiffness_error,
        'resonance_hz': [r.f_hz for r in cfg.resonances],
        'resonance_zeta': [r.zeta for r in cfg.resonances],
        'sensor.noise_rms': cfg.sensor.noise_rms,
        'sensor.noise_color_hz': cfg.sensor.noise_color_hz or 0.0,
        'sensor.quantization': cfg.sensor.quantization,
        'sensor.bandwidth_hz': cfg.sensor.bandwidth_hz or 0.0,
        'sensor.latency_samples': cfg.sensor.latency_samples,
        'command_limit': cfg.command_limit,
        'command_latency_samples': cfg.command_latency_samples,
        'substeps': cfg.substeps,
        'coupling': list(cfg.coupling),
        'coupling_path_hz': cfg.coupling_path.f_hz if cfg.coupling_path else 0.0,
        'coupling_path_zeta': cfg.coupling_path.zeta if cfg.coupling_path else 0.1,
        'rotation_coupling': list(cfg.rotation_coupling),
        'disturbance_hold': cfg.disturbance_hold,
        'accelerometer.noise_density_ug': cfg.accelerometer.noise_density_ug,
        'accelerometer.bandwidth_hz': cfg.accelerometer.bandwidth_hz,
        'accelerometer.latency_samples': cfg.accelerometer.latency_samples,
        'accelerometer.scale_error': list(cfg.accelerometer.scale_error),
        'accelerometer.cross_axis': list(cfg.accelerometer.cross_axis),
    }


def core_specs(cfg: PlantConfig | None = None) -> tuple[ParamSpec, ...]:
    """The plant parameters, defaults from `cfg`."""
    return table_specs(_TABLE, plant_params(cfg or PlantConfig()), runtime=RUNTIME)


CORE_SPECS: Final = core_specs()
NODE_SPECS: Final = (
    ParamSpec(
        name='rate_hz',
        default=5000.0,
        description='Control (sample) rate',
        unit='Hz',
        min=1.0,
        max=1e6,
        read_only=True,
    ),
    ParamSpec(
        name='time_mode',
        default='lockstep',
        description='lockstep: advance when the command arrives; realtime: wall-clock timer',
        choices=('lockstep', 'realtime'),
        read_only=True,
    ),
    ParamSpec(
        name='seed',
        default=0,
        description='Seed of the sensor noise (same seed: same noise)',
        min=0,
        max=2**31 - 1,
        read_only=True,
    ),
    ParamSpec(
        name='disturbance',
        default='base_accel',
        description='base_accel: wait for / use the vibration source; none: no disturbance',
        choices=('base_accel', 'none'),
        read_only=True,
    ),
    ParamSpec(
        name='duration_s',
        default=0.0,
        description='Stop after this much simulated time (0: run until stopped)',
        unit='s',
        min=0.0,
        read_only=True,
    ),
    ParamSpec(
        name='wait_for_subscribers',
        default=1,
        description='Start only when measured has this many subscribers',
        min=0,
        max=100,
        read_only=True,
    ),
    ParamSpec(
        name='resend_timeout',
        default=0.5,
        description='Lock-step: publish an unanswered sample again after this long',
        unit='s',
        min=0.01,
        max=60.0,
    ),
    ParamSpec(
        name='clock_every',
        default=10,
        description='Publish /clock every N samples (stamps carry every sample; /clock paces the vibration source and ROS time)',
        min=1,
        max=100000,
    ),
)


def parameter_specs() -> tuple[ParamSpec, ...]:
    """Everything the plant node declares."""
    return (*NODE_SPECS, *CORE_SPECS)


__all__ = [
    'CORE_SPECS',
    'NODE_SPECS',
    'RUNTIME',
    'core_specs',
    'parameter_specs',
    'plant_config_from_params',
    'plant_params',
]
