"""Flat parameter names of the vibration source (the node's ROS parameters, scenario files)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from fsm_vibration.errors import VibrationError
from fsm_vibration.mount import MountConfig
from fsm_vibration.source import VibrationConfig
from fsm_vibration.synth import Tone

#: name -> (description, unit)
VIBRATION_PARAMS: Final[dict[str, tuple[str, str]]] = {
    'profile': ('PSD profile: a name (paper-table, airborne, ...) or a CSV/YAML file', ''),
    'rms_g': ('Rescale the profile to this table RMS; 0 keeps the profile level', 'g'),
    'mount.enabled': ('Pass the table motion through the mount to the mirror base', ''),
    'mount.f_n_hz': ('Mount natural frequency', 'Hz'),
    'mount.zeta': ('Mount damping ratio', ''),
    'tone_hz': ('Sine-on-random tone frequencies', 'Hz'),
    'tone_g': ('Tone amplitudes (peak)', 'g'),
    'tone_phase_rad': ('Tone phases (empty: all 0)', 'rad'),
    'seed': ('Random seed (same seed: same series)', ''),
    'resolution_hz': ('Frequency resolution of the synthesis filter', 'Hz'),
}


def vibration_config_from_params(flat: Mapping[str, Any]) -> VibrationConfig:
    """Build a validated `VibrationConfig` from flat parameters."""
    unknown = set(flat) - set(VIBRATION_PARAMS)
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
    }
