"""fsm_vibration: random vibration, sine-on-random, mount transmissibility and replay.

Pure core (numpy/scipy, no rclpy): a table acceleration synthesized from a PSD profile
(breakpoints in g^2/Hz, log-log) or replayed from a recording, passed through a single-DOF
mount to the mirror base, and coupled into an input-equivalent disturbance. Seeded, and
streamed in any request sizes bitwise identical to one long run. See docs/vibration.md.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fsm_vibration.coupling import Coupling
    from fsm_vibration.errors import (
        NyquistError,
        ProfileError,
        ReplayError,
        ReplayExhaustedError,
        VibrationError,
    )
    from fsm_vibration.mount import MountConfig, MountFilter, mirror_ms_g2, mirror_rms_g
    from fsm_vibration.profiles import (
        ALIASES,
        G0,
        PROFILES,
        PsdProfile,
        get_profile,
        load_profile,
        profile_names,
    )
    from fsm_vibration.replay import Recording, ReplayStream, load_recording, write_recording
    from fsm_vibration.source import (
        AccelSource,
        ReplayConfig,
        ReplaySource,
        VibrationBlock,
        VibrationConfig,
        VibrationSource,
        open_source,
    )
    from fsm_vibration.synth import RandomVibration, Tone, design_fir

#: Public name -> its module: imported on first use, so a console entry of this package
#: (the node shim) runs before numpy and scipy load.
_WHERE = {
    'ALIASES': 'fsm_vibration.profiles',
    'G0': 'fsm_vibration.profiles',
    'PROFILES': 'fsm_vibration.profiles',
    'AccelSource': 'fsm_vibration.source',
    'Coupling': 'fsm_vibration.coupling',
    'MountConfig': 'fsm_vibration.mount',
    'MountFilter': 'fsm_vibration.mount',
    'NyquistError': 'fsm_vibration.errors',
    'ProfileError': 'fsm_vibration.errors',
    'PsdProfile': 'fsm_vibration.profiles',
    'RandomVibration': 'fsm_vibration.synth',
    'Recording': 'fsm_vibration.replay',
    'ReplayConfig': 'fsm_vibration.source',
    'ReplayError': 'fsm_vibration.errors',
    'ReplayExhaustedError': 'fsm_vibration.errors',
    'ReplaySource': 'fsm_vibration.source',
    'ReplayStream': 'fsm_vibration.replay',
    'Tone': 'fsm_vibration.synth',
    'VibrationBlock': 'fsm_vibration.source',
    'VibrationConfig': 'fsm_vibration.source',
    'VibrationError': 'fsm_vibration.errors',
    'VibrationSource': 'fsm_vibration.source',
    'design_fir': 'fsm_vibration.synth',
    'get_profile': 'fsm_vibration.profiles',
    'load_profile': 'fsm_vibration.profiles',
    'load_recording': 'fsm_vibration.replay',
    'mirror_ms_g2': 'fsm_vibration.mount',
    'mirror_rms_g': 'fsm_vibration.mount',
    'open_source': 'fsm_vibration.source',
    'profile_names': 'fsm_vibration.profiles',
    'write_recording': 'fsm_vibration.replay',
}

__all__ = [
    'ALIASES',
    'G0',
    'PROFILES',
    'AccelSource',
    'Coupling',
    'MountConfig',
    'MountFilter',
    'NyquistError',
    'ProfileError',
    'PsdProfile',
    'RandomVibration',
    'Recording',
    'ReplayConfig',
    'ReplayError',
    'ReplayExhaustedError',
    'ReplaySource',
    'ReplayStream',
    'Tone',
    'VibrationBlock',
    'VibrationConfig',
    'VibrationError',
    'VibrationSource',
    'design_fir',
    'get_profile',
    'load_profile',
    'load_recording',
    'mirror_ms_g2',
    'mirror_rms_g',
    'open_source',
    'profile_names',
    'write_recording',
]


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(import_module(_WHERE[name]), name)
    globals()[name] = value  # later lookups skip this function
    return value
