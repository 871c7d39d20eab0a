"""Flat parameter names of the plant (the node's ROS parameters, the scenario files).

ROS parameters are scalars or flat arrays, so structured fields are spelled out:
resonances as two parallel arrays, optional values as 0 meaning "off".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any, Final

from fsm_plant_sim.config import PlantConfig, Resonance
from fsm_plant_sim.errors import PlantError

#: name -> (description, unit)
PLANT_PARAMS: Final[dict[str, tuple[str, str]]] = {
    'model.num': ('Numerator of the true plant, highest power first (paper eq. 1)', 'model unit/V'),
    'model.den': ('Denominator of the true plant, highest power first (paper eq. 1)', ''),
    'model.unit_rad': ('Output unit of the model in rad (1e-3: V -> mrad)', 'rad'),
    'model.delay_s': ('Pure delay of the actuator path', 's'),
    'gain_error': ('Relative error of the true gain against the model', ''),
    'damping_error': ('Relative error of the true b1 (damping) against the model', ''),
    'stiffness_error': ('Relative error of the true b0 (stiffness) against the model', ''),
    'resonance_hz': ('Extra structural resonances in series (frequencies)', 'Hz'),
    'resonance_zeta': ('Damping ratios of the extra resonances', ''),
    'sensor.noise_rms': ('White sensor noise, RMS', 'rad'),
    'sensor.noise_color_hz': ('Noise colouring cutoff (first order, same RMS); 0 = white', 'Hz'),
    'sensor.quantization': ('Sensor resolution (quantization step); 0 = none', 'rad'),
    'sensor.bandwidth_hz': ('Sensor bandwidth (first-order low-pass); 0 = ideal', 'Hz'),
    'sensor.latency_samples': ('Measurement latency', 'samples'),
    'command_limit': ('Amplifier limit of the command', 'V'),
    'command_latency_samples': ('Computation/command latency', 'samples'),
    'substeps': ('Sub-steps per period for a disturbance given at a finer rate', ''),
    'coupling': (
        'Base acceleration -> input-equivalent disturbance, per axis (tip, tilt)',
        'V/(m/s^2)',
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
    unknown = set(flat) - set(PLANT_PARAMS)
    if unknown:
        msg = f'unknown plant parameter(s): {", ".join(sorted(unknown))}'
        raise PlantError(msg)
    model = cfg.model
    sensor = cfg.sensor
    top: dict[str, Any] = {}
    m: dict[str, Any] = {}
    s: dict[str, Any] = {}
    for key, value in flat.items():
        head, _, rest = key.partition('.')
        if head == 'model':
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
        elif key == 'coupling':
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
    try:
        return replace(
            cfg,
            model=replace(model, **m) if m else model,
            sensor=replace(sensor, **s) if s else sensor,
            **top,
        )
    except (TypeError, ValueError) as exc:
        if isinstance(exc, PlantError):
            raise
        raise PlantError(str(exc)) from exc


def plant_params(cfg: PlantConfig) -> dict[str, Any]:
    """Flatten a `PlantConfig` to the parameter names of `PLANT_PARAMS`."""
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
    }


__all__ = ['PLANT_PARAMS', 'plant_config_from_params', 'plant_params']
