"""From the base's acceleration to the input-equivalent disturbance of one period.

The paper lumps every external effect into one disturbance d at the plant input (volts):
here, per axis,

    d = k * H(s) a  +  r * alpha

with `k` the coupling of the linear acceleration a (tip <- x, tilt <- y), H(s) the
disturbance path (1, or a second-order mode of its own: the mount's rocking, unit DC gain,
`coupling_path`), and `r` the coupling of the base's angular acceleration alpha, which an
accelerometer on the base does not see (`rotation_coupling`).

Within a period the disturbance is what the plant integrates over its sub-steps: held at the
sample value (`disturbance_hold: zero`, the paper set-up), or varying linearly from sample k
to sample k+1 (`linear`), as a real disturbance does between two samples of it; a
feedforward then faces the half-sample mismatch of a held command. With the defaults (held,
a pure gain, no rotation) `period` returns k * a exactly, as the plant always did.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from fsm_plant_sim.config import PlantConfig

FloatArray = NDArray[np.float64]


class DisturbancePath:
    """The disturbance of each period for lanes x 2 axes (keyword arguments only)."""

    def __init__(self, *, config: PlantConfig, dt: float, lanes: int) -> None:
        self.config = config
        self.dt = float(dt)
        self.shape = (int(lanes), 2)
        self.substeps = int(config.substeps)
        self._k = np.asarray(config.coupling, dtype=float)
        self._r = np.asarray(config.rotation_coupling, dtype=float)
        self._rotation = bool(np.any(self._r != 0.0))
        self._linear = config.disturbance_hold == 'linear'
        path = config.coupling_path
        self._path: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        if path is not None:
            w = 2.0 * math.pi * path.f_hz
            # H(s) = w^2 / (s^2 + 2 zeta w s + w^2), exact (ZOH) at the sub-step period
            A = np.array([[0.0, 1.0], [-w * w, -2.0 * path.zeta * w]])
            B = np.array([[0.0], [w * w]])
            C = np.array([[1.0, 0.0]])
            h = self.dt / self.substeps
            Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, np.zeros((1, 1))), h, 'zoh')
            self._path = (Ad, Bd[:, 0], Cd[0], Dd[0])
        self.reset()

    def set_coupling(self, coupling: ArrayLike) -> None:
        """A new coupling k (the plant's run-time parameter); the path keeps its state."""
        self._k = np.asarray(coupling, dtype=float).reshape(2)

    @property
    def plain(self) -> bool:
        """k * a held over the period: one value per period (the plant's fast path)."""
        return self._path is None and not self._linear and not self._rotation

    def reset(self) -> None:
        """At rest."""
        self._x = np.zeros((*self.shape, 2))

    def period(
        self,
        linear: ArrayLike,
        linear_next: ArrayLike | None = None,
        angular: ArrayLike | None = None,
        angular_next: ArrayLike | None = None,
    ) -> FloatArray:
        """The disturbance of period k from the base's accelerations at samples k and k+1.

        Shapes (lanes, 2); returns (lanes, 2) when `plain`, else (substeps, lanes, 2) [V].
        The next sample is needed only with the linear hold (without it: held).
        """
        a = np.asarray(linear, dtype=float).reshape(self.shape)
        if self.plain:
            return np.asarray(a * self._k, dtype=float)
        S = self.substeps
        a_sub = self._within(a, linear_next)
        if self._path is not None:
            Ad, Bd, Cd, Dd = self._path
            x = self._x
            out = np.empty_like(a_sub)
            for j in range(S):
                out[j] = x @ Cd + Dd[0] * a_sub[j]
                x = x @ Ad.T + a_sub[j][..., None] * Bd
            self._x = x
            a_sub = out
        d = a_sub * self._k
        if self._rotation and angular is not None:
            alpha = np.asarray(angular, dtype=float).reshape(self.shape)
            d = d + self._within(alpha, angular_next) * self._r
        return np.asarray(d, dtype=float)

    def _within(self, now: FloatArray, nxt: ArrayLike | None) -> FloatArray:
        """(substeps, lanes, 2): held, or linear from sample k to k+1 (sub-step midpoints)."""
        S = self.substeps
        if not self._linear or nxt is None:
            return np.broadcast_to(now, (S, *self.shape)).copy()
        step = np.asarray(nxt, dtype=float).reshape(self.shape) - now
        frac = (np.arange(S, dtype=float) + 0.5) / S
        return np.asarray(now[None] + frac[:, None, None] * step[None], dtype=float)
