"""The accelerometer on the mirror base: a sensor of its own, not a copy of the truth.

What it reports of the base's linear acceleration (x, y) [m/s^2], per lane:

    a_s = M a + w,   M = [[1 + s_x, c_x], [c_y, 1 + s_y]]   (scale-factor error s, cross-axis c)
    f_k = p f_{k-1} + (1 - p) a_s,k                         (first-order bandwidth, matched pole)
    z_k = f_{k-L}                                           (latency L >= 1 samples)

with white noise w of density `noise_density_ug` [ug/sqrt(Hz)] over the sampled band (so the
reading's noise is that density through the bandwidth), seeded per lane like the sensor noise.
The plant reports z_k with sample k; L >= 1 because what the plant has of the base
acceleration when it reports sample k is what it integrated up to k.

The defaults are a low-noise MEMS accelerometer of the class of the Analog Devices ADXL355
(datasheet: 22.5 ug/sqrt(Hz) noise density on X and Y, output data rate up to 4 kHz with a
bandwidth of ODR/4 = 1 kHz, cross-axis sensitivity +-1 %); the scale-factor errors are those
of a unit calibrated to +-0.5 %. One sample of latency at 5 kHz (0.2 ms) stands for its
digital filter's group delay and the read-out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_plant_sim.errors import PlantError

FloatArray = NDArray[np.float64]
#: Standard gravity [m/s^2] (ug -> m/s^2).
G0 = 9.80665
#: Stream id that separates the accelerometer-noise stream of a seed from its other uses.
ACCEL_STREAM = 0x61636365


@dataclass(frozen=True, kw_only=True)
class AccelerometerConfig:
    """The accelerometer's imperfections (defaults: ADXL355 class, see the module docstring)."""

    noise_density_ug: float = 22.5
    bandwidth_hz: float = 1000.0
    latency_samples: int = 1
    scale_error: tuple[float, float] = (0.005, -0.005)
    cross_axis: tuple[float, float] = (0.01, 0.01)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_density_ug) and self.noise_density_ug >= 0):
            msg = f'accelerometer.noise_density_ug must be >= 0, got {self.noise_density_ug}'
            raise PlantError(msg)
        if not (math.isfinite(self.bandwidth_hz) and self.bandwidth_hz >= 0):
            msg = f'accelerometer.bandwidth_hz must be >= 0 (0: ideal), got {self.bandwidth_hz}'
            raise PlantError(msg)
        if int(self.latency_samples) != self.latency_samples or self.latency_samples < 1:
            msg = (
                'accelerometer.latency_samples must be an integer >= 1 (the plant reports what '
                f'it has integrated), got {self.latency_samples}'
            )
            raise PlantError(msg)
        for name in ('scale_error', 'cross_axis'):
            pair = tuple(float(v) for v in getattr(self, name))
            if len(pair) != 2 or not all(math.isfinite(v) and abs(v) < 0.5 for v in pair):
                msg = f'accelerometer.{name} must be two finite values in (-0.5, 0.5), got {pair}'
                raise PlantError(msg)
            object.__setattr__(self, name, pair)


class Accelerometer:
    """Lanes of the accelerometer (arrays of shape (lanes, 2)). Keyword arguments only."""

    def __init__(
        self, *, config: AccelerometerConfig, dt: float, seeds: Sequence[int] = (0,)
    ) -> None:
        self.config = config
        self.dt = float(dt)
        self.seeds = tuple(int(s) for s in seeds)
        self.shape = (len(self.seeds), 2)
        s, c = config.scale_error, config.cross_axis
        self._m = np.array([[1.0 + s[0], c[0]], [c[1], 1.0 + s[1]]])
        bw = config.bandwidth_hz
        self._p = math.exp(-2.0 * math.pi * bw * self.dt) if bw > 0 else 0.0
        # white over the sampled band: density * sqrt(Nyquist)
        self._sigma = config.noise_density_ug * 1e-6 * G0 * math.sqrt(0.5 / self.dt)
        self.reset()

    def reset(self) -> None:
        """At rest, noise streams restarted."""
        gens = [np.random.SeedSequence([s, ACCEL_STREAM]) for s in self.seeds]
        self._gens = [np.random.default_rng(g) for g in gens]
        self._f = np.zeros(self.shape)
        self._line = [np.zeros(self.shape) for _ in range(self.config.latency_samples)]

    def reading(self) -> FloatArray:
        """What the sensor reports with the current sample [m/s^2], shape (lanes, 2)."""
        return self._line[0].copy()

    def push(self, accel: ArrayLike) -> None:
        """Take the base acceleration of the sample just integrated (lanes, >= 2) [m/s^2]."""
        a = np.asarray(accel, dtype=float)[..., :2].reshape(self.shape)
        sensed = a @ self._m.T
        if self._sigma > 0:
            noise = np.stack([g.standard_normal(2) for g in self._gens])
            sensed = sensed + self._sigma * noise
        p = self._p
        self._f = p * self._f + (1.0 - p) * sensed
        self._line.append(self._f.copy())
        self._line.pop(0)
