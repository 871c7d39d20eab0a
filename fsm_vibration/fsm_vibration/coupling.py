"""Coupling of mirror-base acceleration into an input-equivalent disturbance.

The paper lumps every external effect into one disturbance d acting at the plant input
(volts, as the command). Here d = k_c * a per axis: tip is driven by the linear x and tilt by
the linear y acceleration of the mirror base. k_c [V/(m/s^2)] is the suite's vibration
calibration knob (fixed by the paper's PID vibration RMS), so it has no default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from fsm_vibration._blocks import FloatArray
from fsm_vibration.errors import VibrationError


@dataclass(frozen=True, kw_only=True)
class Coupling:
    """Input-equivalent disturbance gains (k_tip, k_tilt) [V/(m/s^2)]: tip <- x, tilt <- y."""

    gain: tuple[float, float]

    def __post_init__(self) -> None:
        try:
            k_tip, k_tilt = (float(k) for k in self.gain)
        except (TypeError, ValueError) as exc:
            msg = f'coupling gain must be a pair (k_tip, k_tilt) in V/(m/s^2), got {self.gain!r}'
            raise VibrationError(msg) from exc
        if not (math.isfinite(k_tip) and math.isfinite(k_tilt)):
            msg = f'coupling gains must be finite, got {self.gain!r}'
            raise VibrationError(msg)
        object.__setattr__(self, 'gain', (k_tip, k_tilt))

    def disturbance(self, accel: ArrayLike) -> FloatArray:
        """d [V], shape (..., 2), from mirror-base acceleration (..., >= 2) [m/s^2] (x, y, [z])."""
        a = np.asarray(accel, dtype=np.float64)
        if a.ndim == 0 or a.shape[-1] < 2:
            msg = f'acceleration must have at least 2 components (x, y) on its last axis, got shape {a.shape}'
            raise VibrationError(msg)
        return np.asarray(a[..., :2] * np.asarray(self.gain), dtype=np.float64)
