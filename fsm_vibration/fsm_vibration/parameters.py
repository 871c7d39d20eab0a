"""The vibration source's ROS parameters: flat names <-> `VibrationConfig`, in one place.

Used by the vibration node, the scenario loader and the parameter reference. `CORE_SPECS`
describe the vibration itself; `NODE_SPECS` are the node's own (time model, replay, gain).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from fsm_msgs_py.paramspec import ParamSpec, SpecRow, table_specs
from fsm_vibration.errors import VibrationError
from fsm_vibration.mount import MountConfig
from fsm_vibration.source import VibrationConfig
from fsm_vibration.synth import Tone

#: name -> (description, unit, min, max): the core's own checks give the reasons.
_TABLE: Final[dict[str, SpecRow]] = {
    'profile': (
        'PSD profile: a name (paper-table, airborne, ...) or a CSV/YAML file',
        '',
        None,
        None,
    ),
    'rms_g': ('Rescale the profile to this table RMS; 0 keeps the profile level', 'g', 0.0, None),
    'mount.enabled': ('Pass the table motion through the mount to the mirror base', '', None, None),
    'mount.f_n_hz': ('Mount natural frequency', 'Hz', 0.0, None),
    'mount.zeta': ('Mount damping ratio', '', 0.0, None),
    'tone_hz': ('Sine-on-random tone frequencies', 'Hz', None, None),
    'tone_g': ('Tone amplitudes (peak)', 'g', None, None),
    'tone_phase_rad': ('Tone phases (empty: all 0)', 'rad', None, None),
    'seed': ('Random seed (same seed: same series)', '', 0, None),
    'resolution_hz': ('Frequency resolution of the synthesis filter', 'Hz', 0.0, None),
    'rotation_scale': (
        'Angular acceleration of the base: an independent series of the same spectrum, '
        'times this (0: none); what a linear accelerometer misses',
        '(rad/s^2)/(m/s^2)',
        0.0,
        None,
    ),
}


def vibration_config_from_params(flat: Mapping[str, Any]) -> VibrationConfig:
    """Build a validated `VibrationConfig` from flat parameters."""
    unknown = set(flat) - set(_TABLE)
    if unknown:
        msg = f'unknown vibration parameter(s): {", ".join(sorted(unknown))}'
        raise VibrationError(msg)
    base = VibrationConfig()
    mount: MountConfig | None = base.mount
    if flat.get('mount.enabled', True) in (False, 'false', 0):
        mount = None
    else:
        m = base.mount or MountConfig()
        mount = MountConfig(
            f_n_hz=float(flat.get('mount.f_n_hz', m.f_n_hz)),
            zeta=float(flat.get('mount.zeta', m.zeta)),
        )
    hz = [float(v) for v in flat.get('tone_hz', [])]
    amp = [float(v) for v in flat.get('tone_g', [])]
    phase = [float(v) for v in flat.get('tone_phase_rad', [])] or [0.0] * len(hz)
    if not len(hz) == len(amp) == len(phase):
        msg = f'tone_hz, tone_g and tone_phase_rad need equal lengths, got {len(hz)}, {len(amp)}, {len(phase)}'
        raise VibrationError(msg)
    rms = float(flat.get('rms_g', 0.0))
    return VibrationConfig(
        profile=str(flat.get('profile', base.profile)),
        rms_g=None if rms == 0.0 else rms,
        tones=tuple(
            Tone(frequency_hz=f, amplitude_g=a, phase_rad=p)
            for f, a, p in zip(hz, amp, phase, strict=True)
        ),
        mount=mount,
        seed=int(flat.get('seed', 0)),
        resolution_hz=float(flat.get('resolution_hz', base.resolution_hz)),
        rotation_scale=float(flat.get('rotation_scale', base.rotation_scale)),
    )


def vibration_params(cfg: VibrationConfig) -> dict[str, Any]:
    """Flatten a `VibrationConfig` (profile objects are written by name)."""
    profile = cfg.profile if isinstance(cfg.profile, str) else cfg.resolved_profile().name
    return {
        'profile': profile,
        'rms_g': cfg.rms_g or 0.0,
        'mount.enabled': cfg.mount is not None,
        'mount.f_n_hz': cfg.mount.f_n_hz if cfg.mount else MountConfig().f_n_hz,
        'mount.zeta': cfg.mount.zeta if cfg.mount else MountConfig().zeta,
        'tone_hz': [t.frequency_hz for t in cfg.tones],
        'tone_g': [t.amplitude_g for t in cfg.tones],
        'tone_phase_rad': [t.phase_rad for t in cfg.tones],
        'seed': cfg.seed if cfg.seed is not None else 0,
        'resolution_hz': cfg.resolution_hz,
        'rotation_scale': cfg.rotation_scale,
    }


def core_specs(cfg: VibrationConfig | None = None) -> tuple[ParamSpec, ...]:
    """The vibration parameters (all fixed at start-up), defaults from `cfg`."""
    return table_specs(_TABLE, vibration_params(cfg or VibrationConfig()))


CORE_SPECS: Final = core_specs()
NODE_SPECS: Final = (
    ParamSpec(
        name='rate_hz',
        default=5000.0,
        description='Sample rate (the plant rate)',
        unit='Hz',
        min=1.0,
        max=1e6,
        read_only=True,
    ),
    ParamSpec(
        name='time_mode',
        default='lockstep',
        description='lockstep: follow /clock; realtime: wall-clock timer',
        choices=('lockstep', 'realtime'),
        read_only=True,
    ),
    ParamSpec(
        name='enabled',
        default=True,
        description='Publish the vibration (false: zeros, the series keeps advancing)',
    ),
    ParamSpec(
        name='gain',
        default=1.0,
        description='Scale of the published acceleration',
        min=0.0,
        max=1e3,
    ),
    ParamSpec(
        name='lead_s',
        default=0.05,
        description='Lock-step: publish this far ahead of /clock',
        unit='s',
        min=0.001,
        max=10.0,
        read_only=True,
    ),
    ParamSpec(
        name='block_s',
        default=0.01,
        description='Real-time: publish period and block length',
        unit='s',
        min=0.0005,
        max=1.0,
        read_only=True,
    ),
    ParamSpec(
        name='replay',
        default='',
        description='Replay a recording instead: CSV of table acceleration (t, ax, ay[, az]) or a bag with base_accel',
        read_only=True,
    ),
    ParamSpec(name='replay_loop', default=False, description='Loop the recording', read_only=True),
    ParamSpec(
        name='wait_for_subscribers',
        default=1,
        description=(
            'Publish only once base_accel has this many matched readers (the plant, and a '
            'recorder: fsm-launch --record sets 2, so the recorder gets every sample); a '
            'reader that leaves after that does not stop the publishing'
        ),
        min=0,
        max=100,
        read_only=True,
    ),
)


def parameter_specs() -> tuple[ParamSpec, ...]:
    """Everything the vibration node declares."""
    return (*NODE_SPECS, *CORE_SPECS)


__all__ = [
    'CORE_SPECS',
    'NODE_SPECS',
    'core_specs',
    'parameter_specs',
    'vibration_config_from_params',
    'vibration_params',
]
