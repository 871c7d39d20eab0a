"""PID with differential feedback: the paper's baseline (and the outer loop of every mode)."""

from __future__ import annotations

import numpy as np

from fsm_control.base import ControlLaw, FloatArray
from fsm_control.registry import register


@register
class PidLaw(ControlLaw):
    """u = sat(mu - alpha v_hat): PID on the error plus velocity feedback (paper Figure 3)."""

    mode = 'pid'
    mode_id = 0
    compiled = True
    summary = 'PID on the error with differential (velocity) feedback'

    def _setup(self) -> None:
        self._zero = np.zeros(self.shape)

    def _compensate(self, y: FloatArray, mu: FloatArray, v: FloatArray) -> FloatArray:
        return self._zero
