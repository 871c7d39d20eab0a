"""Configuration of the simulated mirror: true plant, actuator, sensor, timing.

The default true plant is the paper's equation (1), k/(s^2 + b1 s + b0) mapping volts to
mrad (`unit_rad` = 1e-3); topics and the core run in rad. The true plant may differ from the
controller's nominal model (paper section 3.2, point 3) by relative parameter errors, extra
structural resonances in series and a sensor bandwidth, so model error can be studied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from fsm_plant_sim.accelerometer import AccelerometerConfig
from fsm_plant_sim.errors import PlantError


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise PlantError(msg)


@dataclass(frozen=True, kw_only=True)
class TransferModel:
    """Continuous transfer function num/den (highest power first), output in `unit_rad` rad."""

    num: tuple[float, ...] = (455000.0,)
    den: tuple[float, ...] = (1.0, 32.5, 77000.0)
    unit_rad: float = 1e-3
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        num = tuple(float(v) for v in self.num)
        den = tuple(float(v) for v in self.den)
        object.__setattr__(self, 'num', num)
        object.__setattr__(self, 'den', den)
        _check(len(den) >= 2, f'model.den needs at least 2 coefficients, got {den}')
        _check(len(num) >= 1, 'model.num must not be empty')
        _check(all(math.isfinite(v) for v in (*num, *den)), 'model coefficients must be finite')
        _check(den[0] != 0.0, 'model.den must have a non-zero leading coefficient')
        _check(len(num) < len(den), f'model must be strictly proper: num {num}, den {den}')
        _check(math.isfinite(self.unit_rad) and self.unit_rad > 0, 'model.unit_rad must be > 0')
        _check(
            math.isfinite(self.delay_s) and self.delay_s >= 0.0,
            f'model.delay_s must be >= 0, got {self.delay_s}',
        )


@dataclass(frozen=True, kw_only=True)
class Resonance:
    """A structural mode in series: wr^2 / (s^2 + 2 zeta wr s + wr^2) (unit DC gain)."""

    f_hz: float
    zeta: float = 0.02

    def __post_init__(self) -> None:
        _check(
            math.isfinite(self.f_hz) and self.f_hz > 0,
            f'resonance.f_hz must be > 0, got {self.f_hz}',
        )
        _check(
            math.isfinite(self.zeta) and self.zeta > 0,
            f'resonance.zeta must be > 0, got {self.zeta}',
        )


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """Position sensor: bandwidth, noise, quantization, latency."""

    noise_rms: float = 1.62e-6
    noise_color_hz: float | None = None
    quantization: float = 0.0
    bandwidth_hz: float | None = None
    latency_samples: int = 1

    def __post_init__(self) -> None:
        _check(
            math.isfinite(self.noise_rms) and self.noise_rms >= 0,
            f'sensor.noise_rms must be >= 0 rad, got {self.noise_rms}',
        )
        if self.noise_color_hz is not None:
            _check(
                math.isfinite(self.noise_color_hz) and self.noise_color_hz > 0,
                f'sensor.noise_color_hz must be > 0, got {self.noise_color_hz}',
            )
        _check(
            math.isfinite(self.quantization) and self.quantization >= 0,
            f'sensor.quantization must be >= 0 rad, got {self.quantization}',
        )
        if self.bandwidth_hz is not None:
            _check(
                math.isfinite(self.bandwidth_hz) and self.bandwidth_hz > 0,
                f'sensor.bandwidth_hz must be > 0, got {self.bandwidth_hz}',
            )
        _check(
            int(self.latency_samples) == self.latency_samples and self.latency_samples >= 0,
            f'sensor.latency_samples must be an integer >= 0, got {self.latency_samples}',
        )


@dataclass(frozen=True, kw_only=True)
class PlantConfig:
    """The simulated mirror axis (every axis and lane gets the same physics)."""

    model: TransferModel = field(default_factory=TransferModel)
    #: Relative errors of the true plant against `model`: gain, b1 (damping), b0 (stiffness),
    #: applied to the last three coefficients (k, b1, b0 for the second-order model).
    gain_error: float = 0.0
    damping_error: float = 0.0
    stiffness_error: float = 0.0
    resonances: tuple[Resonance, ...] = ()
    sensor: SensorConfig = field(default_factory=SensorConfig)
    command_limit: float = 10.0
    command_latency_samples: int = 1
    substeps: int = 4
    #: Input-equivalent coupling of the base acceleration: d [V] = k * a [m/s^2] per axis
    #: (tip <- linear x, tilt <- linear y), e.g. an eccentric mirror mass.
    coupling: tuple[float, float] = (0.0, 0.0)
    #: The disturbance path's own mode (unit DC gain), e.g. the mount's rocking: None = k * a.
    coupling_path: Resonance | None = None
    #: Coupling of the base's angular acceleration (x -> tip, y -> tilt) [V/(rad/s^2)]: a part
    #: of the disturbance the accelerometer on the base does not see.
    rotation_coupling: tuple[float, float] = (0.0, 0.0)
    #: How the disturbance varies within a period: held (zero) or linear to the next sample.
    disturbance_hold: Literal['zero', 'linear'] = 'zero'
    #: The accelerometer on the mirror base (what a feedforward gets of the acceleration).
    accelerometer: AccelerometerConfig = field(default_factory=AccelerometerConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'resonances', tuple(self.resonances))
        try:
            k = tuple(float(v) for v in self.coupling)
        except (TypeError, ValueError):
            k = ()
        _check(
            len(k) == 2 and all(math.isfinite(v) for v in k),
            f'coupling must be two finite gains (tip, tilt) in V/(m/s^2), got {self.coupling!r}',
        )
        object.__setattr__(self, 'coupling', k)
        try:
            r = tuple(float(v) for v in self.rotation_coupling)
        except (TypeError, ValueError):
            r = ()
        _check(
            len(r) == 2 and all(math.isfinite(v) for v in r),
            f'rotation_coupling must be two finite gains (tip, tilt), got {self.rotation_coupling!r}',
        )
        object.__setattr__(self, 'rotation_coupling', r)
        _check(
            self.disturbance_hold in ('zero', 'linear'),
            f"disturbance_hold must be 'zero' or 'linear', got {self.disturbance_hold!r}",
        )
        for name in ('gain_error', 'damping_error', 'stiffness_error'):
            v = getattr(self, name)
            _check(math.isfinite(v) and v > -1.0, f'{name} must be > -1 (relative), got {v}')
        _check(
            math.isfinite(self.command_limit) and self.command_limit > 0,
            f'command_limit must be > 0 V, got {self.command_limit}',
        )
        _check(
            int(self.command_latency_samples) == self.command_latency_samples
            and self.command_latency_samples >= 0,
            f'command_latency_samples must be an integer >= 0, got {self.command_latency_samples}',
        )
        _check(
            int(self.substeps) == self.substeps and 1 <= self.substeps <= 1000,
            f'substeps must be an integer in [1, 1000], got {self.substeps}',
        )

    @property
    def total_latency_samples(self) -> int:
        """Measurement plus command latency [samples]."""
        return int(self.sensor.latency_samples) + int(self.command_latency_samples)
