"""Shared helpers of the control-core tests.

`Mirror` is the plant every closed-loop test runs against: the nominal model of paper eq. (1),
k / (s^2 + b1 s + b0), discretized exactly (zero-order hold, scipy's `cont2discrete`, not
`fsm_control.loop_analysis`), with whole-sample command and measurement latencies:

    at sample k the sensor reports theta_{k - meas_delay} (and its velocity); the law answers
    u_k; over [k, k+1) the mirror is driven by u_{k - cmd_delay} + d_k.

`simulate` closes the loop around anything with a `step(measured, reference[, velocity])`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy import signal

from fsm_control import NominalModel

FloatArray = NDArray[np.float64]


class Mirror:
    """Exact discrete nominal mirror, vectorized over `shape` (independent of fsm_control)."""

    def __init__(
        self,
        model: NominalModel,
        dt: float,
        shape: tuple[int, ...] = (2,),
        *,
        cmd_delay: int = 1,
        meas_delay: int = 1,
    ) -> None:
        k, b1, b0 = model.num[0] * model.unit_rad, model.den[1], model.den[2]
        a = np.array([[0.0, 1.0], [-b0, -b1]])
        b = np.array([[0.0], [k]])
        ad, bd, *_ = signal.cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), dt, method='zoh')
        self.ad = np.asarray(ad)
        self.bd = np.asarray(bd)[:, 0].reshape(2, *([1] * len(shape)))
        self.shape = shape
        self.x = np.zeros((2, *shape))
        self._cmd: deque[FloatArray] = deque(np.zeros(shape) for _ in range(cmd_delay))
        self._meas: deque[FloatArray] = deque(np.zeros((2, *shape)) for _ in range(meas_delay))

    @property
    def _seen(self) -> FloatArray:
        return self._meas[0] if self._meas else self.x

    @property
    def measured(self) -> FloatArray:
        """Angle the sensor reports now [rad] (noise-free)."""
        return self._seen[0].copy()

    @property
    def measured_velocity(self) -> FloatArray:
        """Velocity the (ideal) velocity sensor reports now [rad/s]."""
        return self._seen[1].copy()

    @property
    def theta(self) -> FloatArray:
        """True angle at this sample [rad]."""
        return self.x[0].copy()

    def advance(self, u: Any, d: Any = 0.0) -> None:
        """Apply command u (of this sample) and disturbance d [V] over one period."""
        if self._cmd:
            applied = self._cmd.popleft()
            self._cmd.append(np.array(u, dtype=float))
        else:
            applied = np.asarray(u, dtype=float)
        if self._meas:
            self._meas.append(self.x.copy())
            self._meas.popleft()
        self.x = np.tensordot(self.ad, self.x, axes=1) + self.bd * (applied + d)


@dataclass
class Run:
    """Sequences of a closed-loop run, each of shape (n, *shape)."""

    y: FloatArray  # what the law received (with noise)
    theta: FloatArray
    u: FloatArray


def simulate(
    step: Callable[..., FloatArray],
    mirror: Mirror,
    n: int,
    *,
    r: FloatArray | None = None,
    d: FloatArray | None = None,
    noise: FloatArray | None = None,
    velocity: bool = False,
    before_step: Callable[[int], None] | None = None,
) -> Run:
    """Close the loop for n samples; r, d, noise are (n, *shape) arrays (default 0)."""
    shape = mirror.shape
    ys, ths, us = (np.empty((n, *shape)) for _ in range(3))
    for k in range(n):
        if before_step is not None:
            before_step(k)
        y = mirror.measured + (0.0 if noise is None else noise[k])
        ref = np.zeros(shape) if r is None else r[k]
        u = step(y, ref, mirror.measured_velocity) if velocity else step(y, ref)
        ys[k], ths[k], us[k] = y, mirror.theta, u
        mirror.advance(u, 0.0 if d is None else d[k])
    return Run(y=ys, theta=ths, u=us)


def sine_amplitude(x: FloatArray, f_hz: float, dt: float) -> float:
    """Amplitude of the f_hz component of x (1-D, a whole number of periods long)."""
    t = np.arange(len(x)) * dt
    a = 2.0 / len(x) * float(np.sum(x * np.sin(2 * np.pi * f_hz * t)))
    b = 2.0 / len(x) * float(np.sum(x * np.cos(2 * np.pi * f_hz * t)))
    return float(np.hypot(a, b))


@pytest.fixture(scope='session')
def mirror_cls() -> type[Mirror]:
    return Mirror


@pytest.fixture(scope='session')
def sim() -> Callable[..., Run]:
    return simulate


@pytest.fixture(scope='session')
def amplitude() -> Callable[[FloatArray, float, float], float]:
    return sine_amplitude
