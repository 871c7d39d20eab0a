"""fsm_vibration: random vibration, sine-on-random, mount transmissibility and replay.

Pure core (numpy/scipy, no rclpy): a table acceleration synthesized from a PSD profile
(breakpoints in g^2/Hz, log-log) or replayed from a recording, passed through a single-DOF
mount to the mirror base, and coupled into an input-equivalent disturbance. Seeded, and
streamed in any request sizes bitwise identical to one long run. See docs/vibration.md.
"""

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
