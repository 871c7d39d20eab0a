"""The records, options and results of an identification, and the limits it works within."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fsm_analysis.errors import SysIdError
from fsm_control import (
    ConfigError,
    NominalModel,
)
from fsm_control.nominal import DEFAULT_TARGET_DAMPING
from fsm_msgs_py.units import AXES
from fsm_plant_sim import PlantError
from fsm_plant_sim.config import TransferModel

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: Output unit of identified models: equation (1) maps volts to mrad.
MODEL_UNIT_RAD = 1e-3
#: Known total latency (command + measurement) when the record does not say: the contract's
#: plausible set-up, one sample each way.
DEFAULT_LATENCY_SAMPLES = 2
#: Fewest samples (after the skipped start) and Welch averages an identification accepts.
MIN_SAMPLES = 4096
MIN_AVERAGES = 4
#: Fewest frequencies in the fit band with enough coherence.
MIN_FIT_POINTS = 10
#: Smallest segment length and the default cap of the automatic choice.
MIN_NPERSEG = 1024
MAX_AUTO_NPERSEG = 8192
#: An excitation below this RMS [V] is no excitation.
MIN_EXCITATION_RMS = 1e-9
#: Coherence is clipped below 1 for the weights (a perfect estimate would weigh infinitely).
MAX_WEIGHT_COHERENCE = 0.999
#: Upper fit-band edge when the excitation band is unknown, as a fraction of the sample rate.
AUTO_F_MAX_FRACTION = 0.45
#: Longest delay the fit considers, in samples (beyond the known latency).
MAX_DELAY_SAMPLES = 20.0


@dataclass(frozen=True, kw_only=True, eq=False)
class SweepRecord:
    """Uniformly sampled signals of one identification experiment, arrays (samples, axes).

    `command` is what was applied [V] (after the limit), `measured` the sensor's angle [rad],
    aligned as in the lock-step graph and the offline engine: u_k answers y_k. `excitation`
    is the known excitation r_k [V] the closed-loop estimator needs (None: not recorded).
    """

    dt: float
    command: FloatArray
    measured: FloatArray
    excitation: FloatArray | None = None
    closed_loop: bool = False
    axes: tuple[str, ...] = AXES
    #: Excitation band [Hz] if known (None: found from the excitation's spectrum).
    band: tuple[float, float] | None = None
    #: Known total latency in samples (None: `SysIdOptions.latency_samples` or the default).
    latency_samples: int | None = None
    source: str = ''
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            msg = f'sample time must be > 0 s, got {self.dt}'
            raise SysIdError(msg)
        u = np.asarray(self.command, dtype=float)
        y = np.asarray(self.measured, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        if y.ndim == 1:
            y = y[:, None]
        if u.shape != y.shape or u.ndim != 2:
            msg = (
                f'command {u.shape} and measured {y.shape} must have the same (samples, axes) shape'
            )
            raise SysIdError(msg)
        object.__setattr__(self, 'command', u)
        object.__setattr__(self, 'measured', y)
        if self.excitation is not None:
            r = np.asarray(self.excitation, dtype=float)
            if r.ndim == 1:
                r = r[:, None]
            if r.shape != u.shape:
                msg = f'excitation {r.shape} must have the shape of the command {u.shape}'
                raise SysIdError(msg)
            object.__setattr__(self, 'excitation', r)
        if len(self.axes) != u.shape[1]:
            object.__setattr__(self, 'axes', tuple(f'axis{i}' for i in range(u.shape[1])))
        for name, arr in (('command', u), ('measured angle', y), ('excitation', self.excitation)):
            if arr is not None and not np.all(np.isfinite(arr)):
                bad = int(np.count_nonzero(~np.isfinite(arr)))
                msg = f'the {name} has {bad} non-finite samples; cut the record or recover the bag'
                raise SysIdError(msg)

    @property
    def n_samples(self) -> int:
        """Samples per axis."""
        return int(self.command.shape[0])

    @property
    def duration_s(self) -> float:
        """Length of the record [s]."""
        return self.n_samples * self.dt


@dataclass(frozen=True, kw_only=True)
class SysIdOptions:
    """What to fit and how (every field has a command-line option of `fsm-sysid`)."""

    #: Denominator order (2: equation 1).
    order: int = 2
    #: Numerator order (0: a constant, like equation 1 and the simulator's resonances).
    zeros: int = 0
    #: Fit a pure delay beyond the known latency (the simulator's `model.delay_s`).
    fit_delay: bool = False
    #: Known total latency in samples (None: the record's, else 2).
    latency_samples: int | None = None
    #: Welch segment length (None: the largest power of two giving >= 7 averages, <= 8192).
    nperseg: int | None = None
    #: Frequencies with less coherence are left out of the fit.
    min_coherence: float = 0.5
    #: Fit band [Hz] (None: the excitation band, within (2 df, 0.45 fs)).
    f_min: float | None = None
    f_max: float | None = None
    #: Start of the record left out (fade-in of the excitation, start-up transient) [s].
    skip_s: float = 0.2
    #: Run the time-domain refinement.
    refine: bool = True
    #: Weight the frequency fit per decade (1/f) rather than per Welch bin.
    log_weighting: bool = True
    #: Damping ratio the differential feedback is designed for (paper section 2.2: 0.7).
    target_damping: float = DEFAULT_TARGET_DAMPING

    def __post_init__(self) -> None:
        if int(self.order) != self.order or not 1 <= self.order <= 8:
            msg = f'order must be an integer in 1..8, got {self.order}'
            raise SysIdError(msg)
        if int(self.zeros) != self.zeros or not 0 <= self.zeros < self.order:
            msg = f'zeros must be an integer in 0..order-1 (strictly proper), got {self.zeros}'
            raise SysIdError(msg)
        if self.latency_samples is not None and (
            int(self.latency_samples) != self.latency_samples or self.latency_samples < 0
        ):
            msg = f'latency must be a whole number of samples >= 0, got {self.latency_samples}'
            raise SysIdError(msg)
        if self.nperseg is not None and (int(self.nperseg) != self.nperseg or self.nperseg < 64):
            msg = f'nperseg must be an integer >= 64, got {self.nperseg}'
            raise SysIdError(msg)
        if not 0.0 <= self.min_coherence < 1.0:
            msg = f'min coherence must be in [0, 1), got {self.min_coherence}'
            raise SysIdError(msg)
        for name in ('f_min', 'f_max'):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                msg = f'{name} must be > 0 Hz, got {v}'
                raise SysIdError(msg)
        if self.f_min is not None and self.f_max is not None and self.f_min >= self.f_max:
            msg = f'fit band is empty: {self.f_min:g} >= {self.f_max:g} Hz'
            raise SysIdError(msg)
        if not (math.isfinite(self.skip_s) and self.skip_s >= 0):
            msg = f'skip must be >= 0 s, got {self.skip_s}'
            raise SysIdError(msg)
        if not (math.isfinite(self.target_damping) and self.target_damping > 0):
            msg = f'target damping must be > 0, got {self.target_damping}'
            raise SysIdError(msg)


@dataclass(frozen=True, kw_only=True)
class IdentifiedModel:
    """Continuous G(s) = num(s)/den(s) e^{-s delay}, output in `unit_rad` rad per volt."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay_s: float = 0.0
    unit_rad: float = MODEL_UNIT_RAD

    def __post_init__(self) -> None:
        num = tuple(float(v) for v in self.num)
        den = tuple(float(v) for v in self.den)
        if not den or den[0] == 0.0:
            msg = f'model denominator must have a non-zero leading coefficient, got {den}'
            raise SysIdError(msg)
        lead = den[0]
        object.__setattr__(self, 'delay_s', float(self.delay_s))
        object.__setattr__(self, 'num', tuple(v / lead for v in num))
        object.__setattr__(self, 'den', tuple(v / lead for v in den))

    @property
    def order(self) -> int:
        """Denominator degree."""
        return len(self.den) - 1

    @property
    def n_zeros(self) -> int:
        """Numerator degree."""
        return len(self.num) - 1

    @property
    def poles(self) -> ComplexArray:
        """Roots of the denominator [rad/s]."""
        return np.asarray(np.roots(self.den), dtype=complex)

    @property
    def dc_gain(self) -> float:
        """G(0) in model units per volt."""
        return self.num[-1] / self.den[-1]

    def dominant_mode(self) -> tuple[float, float]:
        """(natural frequency [rad/s], damping ratio) of the lowest complex pole pair.

        Second order: sqrt(b0) and b1 / (2 sqrt(b0)) (also when overdamped).
        """
        if self.order == 2:
            b1, b0 = self.den[1], self.den[2]
            wn = math.sqrt(b0) if b0 > 0 else float('nan')
            return wn, b1 / (2.0 * wn)
        p = self.poles
        cplx = p[p.imag > 1e-9 * np.abs(p)]
        if cplx.size == 0:
            slow = p[np.argmin(np.abs(p))]
            return float(abs(slow)), 1.0
        q = cplx[np.argmin(np.abs(cplx))]
        return float(abs(q)), float(-q.real / abs(q))

    @property
    def natural_frequency_hz(self) -> float:
        """Natural frequency of the dominant mode [Hz]."""
        return self.dominant_mode()[0] / (2.0 * math.pi)

    @property
    def damping(self) -> float:
        """Damping ratio of the dominant mode."""
        return self.dominant_mode()[1]

    def response(self, f_hz: FloatArray) -> ComplexArray:
        """Continuous G(j 2 pi f) e^{-j 2 pi f delay} [model unit / V]."""
        s = 2j * math.pi * np.asarray(f_hz, dtype=float)
        h = np.polyval(self.num, s) / np.polyval(self.den, s) * np.exp(-s * self.delay_s)
        return np.asarray(h, dtype=complex)

    def is_nominal(self) -> bool:
        """Second order over a constant, no delay: what the controller's model can hold."""
        return self.order == 2 and self.n_zeros == 0 and self.delay_s == 0.0

    def nominal(self) -> NominalModel:
        """The controller's `NominalModel` (second order over a constant only)."""
        if self.order != 2 or self.n_zeros != 0:
            msg = (
                f'the controller model is k/(s^2 + b1 s + b0); this model has order '
                f'{self.order} with {self.n_zeros} zeros'
            )
            raise SysIdError(msg)
        try:
            return NominalModel(num=self.num, den=self.den, unit_rad=self.unit_rad)
        except ConfigError as exc:
            msg = f'identified model is not a valid controller model: {exc}'
            raise SysIdError(msg) from exc

    def transfer_model(self) -> TransferModel:
        """The plant simulator's `TransferModel` (model.num, model.den, model.delay_s)."""
        try:
            return TransferModel(
                num=self.num, den=self.den, unit_rad=self.unit_rad, delay_s=self.delay_s
            )
        except PlantError as exc:
            msg = f'identified model is not a valid plant model: {exc}'
            raise SysIdError(msg) from exc

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        wn, zeta = self.dominant_mode()
        return {
            'num': list(self.num),
            'den': list(self.den),
            'delay_s': self.delay_s,
            'unit_rad': self.unit_rad,
            'units': 'V -> mrad' if self.unit_rad == 1e-3 else f'V -> {self.unit_rad:g} rad',
            'damping': zeta,
            'natural_frequency_hz': wn / (2.0 * math.pi),
            'dc_gain': self.dc_gain,
            'poles': [[float(p.real), float(p.imag)] for p in self.poles],
        }


@dataclass(frozen=True, kw_only=True, eq=False)
class FrequencyResponse:
    """Estimated discrete response u -> y [rad/V] on the Welch grid, with coherence."""

    f_hz: FloatArray
    response: ComplexArray
    coherence: FloatArray
    per_axis: ComplexArray
    per_axis_coherence: FloatArray
    #: PSD of the signal the estimator refers to (u open loop, r closed loop), axes summed.
    reference_psd: FloatArray
    estimator: str
    nperseg: int
    averages: int
    axes: tuple[str, ...]


@dataclass(frozen=True, kw_only=True)
class ModelFit:
    """A frequency-domain fit and its time-domain refinement, with their errors [%]."""

    frequency_fit: IdentifiedModel
    refined: IdentifiedModel
    #: Coherence-weighted RMS relative error of the complex response (fit band).
    freq_error_before: float
    freq_error_after: float
    #: Normalised RMS error of the simulated angle, 100 ||y - y_sim|| / ||y - mean(y)||.
    time_error_before: float
    time_error_after: float
    refined_by_time_domain: bool


@dataclass(frozen=True, kw_only=True)
class FeedbackDesign:
    """Differential feedback compensation (paper eq. 2) designed on the controller model."""

    target_damping: float
    alpha: float
    damping_before: float
    damping_after: float
    compensated_den: tuple[float, float, float]
    note: str = ''


@dataclass(frozen=True, kw_only=True, eq=False)
class SysIdResult:
    """Everything an identification produced."""

    dt: float
    n_samples: int
    skipped_samples: int
    axes: tuple[str, ...]
    closed_loop: bool
    latency_samples: int
    band_hz: tuple[float, float]
    fit_points: int
    frf: FrequencyResponse
    fit: ModelFit
    controller_fit: ModelFit
    feedback: FeedbackDesign
    options: SysIdOptions
    source: str = ''
    notes: tuple[str, ...] = ()

    @property
    def model(self) -> IdentifiedModel:
        """The identified model (time-domain refined unless refinement was off)."""
        return self.fit.refined

    @property
    def controller_model(self) -> NominalModel:
        """Second-order model for the controller (`model.*` of /fsm/controller)."""
        return self.controller_fit.refined.nominal()
