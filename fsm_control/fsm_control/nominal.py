"""Nominal mirror model and the differential feedback compensation (paper eqs. 1, 2, 9, 10).

The voice-coil mirror is J*theta'' + B*theta' + C*theta = u + d (eq. 9) or, as identified,
G(s) = k / (s^2 + b1*s + b0) with theta in the model's unit (eq. 1: V -> mrad). Internally
everything is SI (rad); `unit_rad` converts the model's output unit.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from fsm_control.errors import ConfigError
from fsm_msgs_py.paramspec import param


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass(frozen=True, kw_only=True)
class NominalModel:
    """Second-order nominal model k / (s^2 + b1 s + b0), output in `unit_rad` radians."""

    num: tuple[float, ...] = param(
        (455000.0,),
        'Numerator of the nominal model (paper eq. 1), highest power first',
        unit='model unit/V/s^2',
    )
    den: tuple[float, ...] = param(
        (1.0, 32.5, 77000.0), 'Monic denominator [1, b1, b0] of the nominal model (paper eq. 1)'
    )
    unit_rad: float = param(
        1e-3,
        'Output unit of the model in rad (1e-3: the model maps V to mrad)',
        unit='rad',
        min=1e-12,
    )

    def __post_init__(self) -> None:
        for name in ('num', 'den'):
            values = getattr(self, name)
            try:
                ok = all(_is_number(v) for v in values)
            except TypeError:
                ok = False
            if not ok:
                msg = f'model.{name} must be a sequence of numbers, got {values!r}'
                raise ConfigError(msg)
        if not _is_number(self.unit_rad):
            msg = f'model.unit_rad must be a number, got {self.unit_rad!r}'
            raise ConfigError(msg)
        num, den = tuple(float(v) for v in self.num), tuple(float(v) for v in self.den)
        object.__setattr__(self, 'num', num)
        object.__setattr__(self, 'den', den)
        if len(num) != 1 or len(den) != 3:
            msg = (
                'model must be second order with a constant numerator, k / (s^2 + b1 s + b0): '
                f'got num of length {len(num)} and den of length {len(den)}'
            )
            raise ConfigError(msg)
        if not all(math.isfinite(v) for v in (*num, *den, self.unit_rad)):
            msg = f'model coefficients must be finite, got num={num} den={den}'
            raise ConfigError(msg)
        if den[0] != 1.0:
            msg = f'model.den must be monic (leading 1), got {den[0]}'
            raise ConfigError(msg)
        if num[0] <= 0 or den[1] <= 0 or den[2] <= 0:
            msg = f'model must be stable with positive gain: need k, b1, b0 > 0, got k={num[0]}, b1={den[1]}, b0={den[2]}'
            raise ConfigError(msg)
        if not self.unit_rad > 0:
            msg = f'model.unit_rad must be > 0, got {self.unit_rad}'
            raise ConfigError(msg)

    @property
    def gain_rad(self) -> float:
        """k in rad/(V s^2)."""
        return self.num[0] * self.unit_rad

    @property
    def wn(self) -> float:
        """Natural frequency [rad/s]."""
        return math.sqrt(self.den[2])

    @property
    def zeta(self) -> float:
        """Damping ratio of the open-loop mirror."""
        return self.den[1] / (2.0 * self.wn)

    def jbc(self, alpha: float = 0.0) -> tuple[float, float, float]:
        """(J, B, C) of eq. 9 in SI (V s^2/rad, V s/rad, V/rad), with velocity feedback alpha."""
        k = self.gain_rad
        return 1.0 / k, self.den[1] / k + alpha, self.den[2] / k

    def compensated_den(self, alpha: float) -> tuple[float, float, float]:
        """Denominator of the compensated plant (eq. 2): s^2 + (b1 + k alpha) s + b0."""
        return 1.0, self.den[1] + self.gain_rad * alpha, self.den[2]


def alpha_for_damping(model: NominalModel, zeta: float) -> float:
    """Velocity-feedback gain [V/(rad/s)] that gives the compensated plant damping `zeta`.

    From eq. 2: 2*zeta*wn = b1 + k*alpha, so alpha = (2*zeta*wn - b1) / k.
    """
    if not zeta > 0:
        msg = f'target damping ratio must be > 0, got {zeta}'
        raise ConfigError(msg)
    alpha = (2.0 * zeta * model.wn - model.den[1]) / model.gain_rad
    if alpha < 0:
        msg = (
            f'target damping {zeta} is below the mirror own damping {model.zeta:.4f}; '
            'velocity feedback can only add damping'
        )
        raise ConfigError(msg)
    return alpha


DEFAULT_MODEL = NominalModel()
#: Design rule of the paper (section 2.2): raise the damping ratio to 0.7 (Figure 4).
DEFAULT_TARGET_DAMPING = 0.7
DEFAULT_ALPHA = alpha_for_damping(DEFAULT_MODEL, DEFAULT_TARGET_DAMPING)
