"""Configuration shared by every control mode.

All three modes of the paper share the outer PID loop and the inner differential feedback
(velocity feedback, Figure 3); a mode adds its own compensation on top. `LoopConfig` holds
the shared part, each law file its own section (`dob.*`, `arc.*`). Field metadata gives the
ROS parameter descriptors (see `params.py`). Validation messages name the parameter.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Literal

from fsm_control.errors import ConfigError
from fsm_control.nominal import DEFAULT_ALPHA, DEFAULT_MODEL, NominalModel
from fsm_msgs_py.paramspec import param

AntiWindup = Literal['none', 'back_calculation', 'conditional_integration']
ANTI_WINDUP: tuple[str, ...] = ('none', 'back_calculation', 'conditional_integration')
DerivativeSource = Literal['error', 'velocity']
VelocitySource = Literal['difference', 'measured']


def require_number(name: str, value: object) -> None:
    """Raise ConfigError naming the parameter unless `value` is a real number (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        msg = f'{name} must be a number, got {value!r}'
        raise ConfigError(msg)


def _finite(name: str, value: float) -> None:
    require_number(name, value)
    if not math.isfinite(value):
        msg = f'{name} must be finite, got {value}'
        raise ConfigError(msg)


def _at_least(name: str, value: float, low: float, why: str = '') -> None:
    _finite(name, value)
    if value < low:
        msg = f'{name} must be >= {low:g}{f" ({why})" if why else ""}, got {value:g}'
        raise ConfigError(msg)


def _positive(name: str, value: float) -> None:
    _finite(name, value)
    if not value > 0:
        msg = f'{name} must be > 0, got {value:g}'
        raise ConfigError(msg)


@dataclass(frozen=True, kw_only=True)
class VelocityConfig:
    """Velocity estimate used by the differential feedback, the D term and ARC."""

    source: VelocitySource = param(
        'difference',
        'difference: backward difference of the measured angle through a first-order low-pass; '
        'measured: a velocity sensor signal passed to step()',
        choices=('difference', 'measured'),
    )
    cutoff_hz: float = param(
        1000.0, 'Cutoff of the first-order low-pass on the differenced angle', unit='Hz', min=0.0
    )

    def __post_init__(self) -> None:
        if self.source not in ('difference', 'measured'):
            msg = f"velocity.source must be 'difference' or 'measured', got {self.source!r}"
            raise ConfigError(msg)
        _positive('velocity.cutoff_hz', self.cutoff_hz)


@dataclass(frozen=True, kw_only=True)
class FeedbackConfig:
    """Differential feedback compensation (paper Figure 3, eq. 2): u = v - alpha * velocity."""

    alpha: float = param(
        DEFAULT_ALPHA,
        'Velocity feedback gain; the default raises the damping ratio to 0.7 (paper section 2.2)',
        unit='V/(rad/s)',
        min=0.0,
    )

    def __post_init__(self) -> None:
        _at_least('feedback.alpha', self.alpha, 0.0, 'velocity feedback only adds damping')


@dataclass(frozen=True, kw_only=True)
class PidConfig:
    """Outer PID loop of every mode (gains named as in ros2_control: p, i, d)."""

    p: float = param(
        104.7, 'Proportional gain (default: MIGO rule, see tuning.py)', unit='V/rad', min=0.0
    )
    i: float = param(1.186e5, 'Integral gain (default: MIGO rule)', unit='V/(rad s)', min=0.0)
    d: float = param(0.3497, 'Derivative gain (default: MIGO rule)', unit='V s/rad', min=0.0)
    d_cutoff_hz: float = param(
        1000.0, 'Cutoff of the first-order filter of the derivative term', unit='Hz', min=0.0
    )
    d_source: DerivativeSource = param(
        'error',
        'error: filtered difference of the error; velocity: -d * velocity estimate '
        '(derivative on measurement, or a measured velocity)',
        choices=('error', 'velocity'),
    )
    antiwindup: AntiWindup = param(
        'back_calculation',
        'Anti-windup strategy of the integrator; any but none also keeps ARC from winding up',
        choices=ANTI_WINDUP,
    )
    tracking_gain: float = param(
        0.0,
        'Back-calculation tracking gain (1/Tt); 0 picks 1/sqrt(Ti*Td), or i/p without D',
        unit='1/s',
        min=0.0,
    )
    i_clamp: float = param(10.0, 'Integrator clamp (integral term, in volts)', unit='V', min=0.0)
    output_clamp: float = param(
        math.inf, 'Clamp of the PID output (before compensation and saturation)', unit='V', min=0.0
    )

    def __post_init__(self) -> None:
        for name in ('p', 'i', 'd', 'tracking_gain'):
            _at_least(f'pid.{name}', getattr(self, name), 0.0)
        _positive('pid.d_cutoff_hz', self.d_cutoff_hz)
        if self.antiwindup not in ANTI_WINDUP:
            msg = f'pid.antiwindup must be one of {", ".join(ANTI_WINDUP)}, got {self.antiwindup!r}'
            raise ConfigError(msg)
        if self.d_source not in ('error', 'velocity'):
            msg = f"pid.d_source must be 'error' or 'velocity', got {self.d_source!r}"
            raise ConfigError(msg)
        require_number('pid.i_clamp', self.i_clamp)
        require_number('pid.output_clamp', self.output_clamp)
        if not self.i_clamp >= 0 or math.isnan(self.i_clamp):
            msg = f'pid.i_clamp must be >= 0, got {self.i_clamp}'
            raise ConfigError(msg)
        if not self.output_clamp > 0 or math.isnan(self.output_clamp):
            msg = f'pid.output_clamp must be > 0, got {self.output_clamp}'
            raise ConfigError(msg)

    def effective_tracking_gain(self) -> float:
        """Back-calculation gain actually used (rule of thumb Tt = sqrt(Ti Td), Astrom)."""
        if self.tracking_gain > 0:
            return self.tracking_gain
        if self.p <= 0 or self.i <= 0:
            return 0.0
        ti = self.p / self.i
        if self.d > 0:
            return 1.0 / math.sqrt(ti * self.d / self.p)
        return 1.0 / ti


@dataclass(frozen=True, kw_only=True)
class LoopConfig:
    """Everything the modes share: sample time, limit, nominal model, feedback, PID."""

    dt: float = param(
        2e-4, 'Control period (paper set-up: 5 kHz)', unit='s', min=1e-6, read_only=True
    )
    command_limit: float = param(10.0, 'Command limit, applied in every mode', unit='V', min=0.0)
    model: NominalModel = DEFAULT_MODEL
    velocity: VelocityConfig = VelocityConfig()
    feedback: FeedbackConfig = FeedbackConfig()
    pid: PidConfig = PidConfig()

    def __post_init__(self) -> None:
        _positive('dt', self.dt)
        _positive('command_limit', self.command_limit)
        nyquist = 0.5 / self.dt
        for name, value in (
            ('velocity.cutoff_hz', self.velocity.cutoff_hz),
            ('pid.d_cutoff_hz', self.pid.d_cutoff_hz),
        ):
            if value >= nyquist:
                msg = f'{name} must be below the Nyquist frequency {nyquist:g} Hz, got {value:g}'
                raise ConfigError(msg)

    @property
    def rate_hz(self) -> float:
        """Control rate [Hz]."""
        return 1.0 / self.dt
