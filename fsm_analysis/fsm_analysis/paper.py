"""The published figures of the paper (Tables 2 and 3, urad) and the claims built on them."""

from __future__ import annotations

from typing import Final

MODES: Final = ('pid', 'dob', 'arc')
CONDITIONS: Final = ('static', 'vibration')
METRICS: Final = ('max', 'mean', 'rms')

#: Table 2 (static) and Table 3 (vibration): MAX, MEAN, RMS of the error in urad.
TABLES: Final[dict[str, dict[str, dict[str, float]]]] = {
    'static': {
        'pid': {'max': 8.1872, 'mean': 1.0041, 'rms': 1.6938},
        'dob': {'max': 67.8370, 'mean': 27.2953, 'rms': 33.4699},
        'arc': {'max': 9.3568, 'mean': 1.9641, 'rms': 2.8877},
    },
    'vibration': {
        'pid': {'max': 290.0618, 'mean': 67.3275, 'rms': 82.4228},
        'dob': {'max': 163.1598, 'mean': 34.4581, 'rms': 43.2125},
        'arc': {'max': 59.6498, 'mean': 13.4877, 'rms': 17.0788},
    },
}

#: Spectral statements of section 5.2.
PID_VIBRATION_PEAK_HZ: Final = 20.0
DOB_NOISE_PEAK_HZ: Final = 200.0
#: Ratios quoted in the abstract: ARC 4.8x better than PID and 1.9x better than DOB under vibration.
CLAIMED_PID_OVER_ARC: Final = 4.83
CLAIMED_DOB_OVER_ARC: Final = 1.9
