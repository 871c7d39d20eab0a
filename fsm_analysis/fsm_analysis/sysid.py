"""System identification of the mirror (paper section 2): sweep -> response -> fit -> correction.

The paper identifies its mirror from a white-noise sweep (Figure 2, blue), fits a second-order
model (green) and corrects it by hand until the simulated step response matches the measured
one (red, equation 1: 455000/(s^2 + 32.5 s + 77000), V -> mrad). Here every step is explicit:

1. Frequency response by Welch cross/auto spectra (Hann window, 50 % overlap), with coherence:
   open loop the H1 estimator from the applied command u to the measured angle y,
   G = S_uy / S_uu; closed loop (the excitation r added to the controller's command) the
   indirect H1 estimator from the known excitation, G = S_ry / S_ru -- unbiased by the sensor
   noise the feedback puts into u, where S_uy / S_uu would drift toward -1/C (the inverse of
   the controller) wherever the noise dominates. Tip and tilt share one model: their spectra
   are averaged (per-axis responses are kept for the plots).
2. Frequency-domain fit of a continuous G(s) = b(s)/a(s) (a monic; order 2 over a constant by
   default, higher orders, zeros and a pure delay optional), weighted by the coherence
   (w = gamma^2 / (1 - gamma^2): the inverse relative variance of the estimate): a linear
   Levy fit refined by Sanathanan-Koerner iterations on the response with the known latency
   and the hold's half sample removed, then nonlinear least squares on the complex response of
   the *exact* discrete model -- zero-order hold, the known latency of L samples and the delay,
   the same period model the plant simulator runs (`fsm_plant_sim.linear_plant`).
3. Time-domain refinement (the paper's manual step-response correction, done by optimization):
   the fitted model's response to the recorded command is simulated and the squared error to
   the recorded angle is minimised over the same parameters (output error, all samples after
   the start-up). The normalised error is reported before and after.

The model is in the units of equation (1): volts to mrad (`unit_rad` = 1e-3); coefficients are
continuous-time, highest power first, the denominator monic. The controller's nominal model is
always second order over a constant (k / (s^2 + b1 s + b0)); when a higher order is asked for,
a second-order fit is made alongside for the controller. The differential feedback (eq. 2) is
designed on it: alpha for a target damping ratio (`fsm_control.model.alpha_for_damping`).

No rclpy here. Bag reading/writing is in `sysid_bag`, figures in `sysid_plots`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy import linalg, optimize, signal

from fsm_analysis.engine import Trace, simulate
from fsm_analysis.errors import SysIdError
from fsm_control import (
    ConfigError,
    ControllerConfig,
    LoopAnalysis,
    LoopConfig,
    Margins,
    NominalModel,
    alpha_for_damping,
    create,
    nominal_plant,
)
from fsm_control.laws.excitation import ExciteConfig
from fsm_control.model import DEFAULT_TARGET_DAMPING
from fsm_msgs_py.units import AXES
from fsm_plant_sim import PlantConfig, PlantError
from fsm_plant_sim.config import SensorConfig, TransferModel
from fsm_plant_sim.model import linear_plant, true_transfer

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


# -- data ---------------------------------------------------------------------------------------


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


# -- exact discrete model -------------------------------------------------------------------------


def _plant_config(model: IdentifiedModel, latency: int) -> PlantConfig:
    meas = min(1, int(latency))
    return PlantConfig(
        model=model.transfer_model(),
        sensor=SensorConfig(noise_rms=0.0, latency_samples=meas),
        command_latency_samples=int(latency) - meas,
        substeps=1,
    )


def _expm1_over(p: ComplexArray, t: float) -> ComplexArray:
    """(e^{p t} - 1) / p, t where p = 0."""
    small = np.abs(p) * t < 1e-9
    safe = np.where(small, 1.0, p)
    out: ComplexArray = np.where(small, t + 0.5 * p * t * t, np.expm1(p * t) / safe)
    return out


@dataclass(frozen=True, kw_only=True)
class _Modal:
    """Exact period model in modal form: y = z^-shift sum_i (g0_i z^-1 + g1_i z^-2)/(1 - a_i z^-1)."""

    a: ComplexArray
    g0: ComplexArray
    g1: ComplexArray
    shift: int


def _modal(model: IdentifiedModel, dt: float, latency: int) -> _Modal | None:
    """Modal form of the ZOH period model (None when the poles are repeated).

    G(s) = sum r_i / (s - p_i) (strictly proper, distinct poles), delay = (m + phi) dt: over a
    period the input of m samples ago acts during the last (1 - phi) dt, the one before during
    the first phi dt -- the modified z-transform, what `fsm_plant_sim.linear_plant` builds with
    matrix exponentials (the consistency is tested), here without any matrix function.
    """
    den = np.asarray(model.den, dtype=float)
    num = np.asarray(model.num, dtype=float) * model.unit_rad
    p = np.roots(den).astype(complex)
    n = len(p)
    if n == 0:
        return None
    scale = max(float(np.max(np.abs(p))), 1.0)
    if n > 1:
        gaps = np.abs(p[:, None] - p[None, :]) + np.eye(n) * scale
        if float(gaps.min()) < 1e-7 * scale:
            return None
    r = np.polyval(num, p) / np.polyval(np.polyder(den), p)
    delay = model.delay_s
    m_whole = math.floor(delay / dt + 1e-12)
    frac = delay - m_whole * dt
    if frac < 1e-12 * dt:
        frac = 0.0
    late = dt - frac
    a = np.exp(p * dt)
    g0 = r * _expm1_over(p, late)
    g1 = np.exp(p * late) * r * _expm1_over(p, frac) if frac > 0 else np.zeros_like(p)
    return _Modal(a=a, g0=g0, g1=g1, shift=int(latency) + m_whole)


def discrete_transfer(
    model: IdentifiedModel, dt: float, latency: int
) -> tuple[FloatArray, FloatArray]:
    """(b, a) in powers of z^-1 of u_k -> y_k: zero-order hold, delay, `latency` samples.

    The plant simulator's exact period model (`fsm_plant_sim.linear_plant`) of this model.
    """
    md = _modal(model, dt, latency)
    if md is None:
        lp = linear_plant(_plant_config(model, latency), dt)
        b, a = signal.ss2tf(lp.A, lp.B[:, :1], lp.C[:1], np.zeros((1, 1)))
        return np.asarray(b[0], dtype=float), np.asarray(a, dtype=float)
    den = np.poly(md.a)  # prod (1 - a_i z^-1), coefficients of z^0, z^-1, ...
    n = len(md.a)
    num = np.zeros(n + 2, dtype=complex)
    for i in range(n):
        rest = np.poly(np.delete(md.a, i)) if n > 1 else np.ones(1, dtype=complex)
        term = np.convolve([0.0, md.g0[i], md.g1[i]], rest)
        num[: len(term)] += term
    b = np.concatenate([np.zeros(md.shift), num.real])
    return np.asarray(b, dtype=float), np.asarray(den.real, dtype=float)


def discrete_response(
    model: IdentifiedModel, f_hz: FloatArray, dt: float, latency: int
) -> ComplexArray:
    """Exact discrete response u -> y [rad/V] of `model` at `f_hz`."""
    zi = np.exp(-2j * math.pi * np.asarray(f_hz, dtype=float) * dt)  # z^-1
    md = _modal(model, dt, latency)
    if md is None:
        b, a = discrete_transfer(model, dt, latency)
        h = np.polyval(b[::-1], zi) / np.polyval(a[::-1], zi)
        return np.asarray(h, dtype=complex)
    terms = (md.g0[None, :] * zi[:, None] + md.g1[None, :] * zi[:, None] ** 2) / (
        1.0 - md.a[None, :] * zi[:, None]
    )
    out: ComplexArray = terms.sum(axis=1) * zi**md.shift
    return out


def simulate_output(
    model: IdentifiedModel, command: FloatArray, dt: float, latency: int
) -> FloatArray:
    """Angle [rad] the model gives for the command [V] (each axis from rest, means removed)."""
    b, a = discrete_transfer(model, dt, latency)
    u = np.asarray(command, dtype=float)
    out: FloatArray = signal.lfilter(b, a, u - u.mean(axis=0), axis=0)
    return out


def step_response(
    model: IdentifiedModel, dt: float, latency: int, duration_s: float = 0.25
) -> tuple[FloatArray, FloatArray]:
    """(t [s], angle [model unit]) for a 1 V step of the command."""
    n = max(2, round(duration_s / dt))
    b, a = discrete_transfer(model, dt, latency)
    y = np.asarray(signal.lfilter(b, a, np.ones(n)), dtype=float) / model.unit_rad
    t: FloatArray = np.arange(n, dtype=float) * dt
    return t, y


# -- frequency response ---------------------------------------------------------------------------


def auto_nperseg(n: int) -> int:
    """Largest power of two with >= 7 Hann/50 % averages in n samples, in [1024, 8192]."""
    p = 2 ** math.floor(math.log2(max(n, 2) / 4.0))
    return int(min(MAX_AUTO_NPERSEG, max(MIN_NPERSEG, p)))


def _averages(n: int, nperseg: int) -> int:
    if n < nperseg:
        return 0
    return (n - nperseg) // (nperseg - nperseg // 2) + 1


def _spectra(
    a: FloatArray, b: FloatArray, dt: float, nperseg: int
) -> tuple[FloatArray, ComplexArray]:
    f, s = signal.csd(
        a,
        b,
        fs=1.0 / dt,
        window='hann',
        nperseg=nperseg,
        noverlap=nperseg // 2,
        detrend='constant',
        axis=0,
    )
    return np.asarray(f, dtype=float), np.asarray(s, dtype=complex)


def estimate_frf(record: SweepRecord, *, nperseg: int, skip: int = 0) -> FrequencyResponse:
    """H1 (open loop) or indirect H1 via the excitation (closed loop), with coherence."""
    u = record.command[skip:]
    y = record.measured[skip:]
    dt = record.dt
    if record.closed_loop:
        if record.excitation is None:
            msg = (
                'closed-loop record without the excitation signal: the estimate G = S_ry/S_ru '
                'needs r (controller/state effort of mode excite at every sample)'
            )
            raise SysIdError(msg)
        r = record.excitation[skip:]
        f, s_ry = _spectra(r, y, dt, nperseg)
        _, s_ru = _spectra(r, u, dt, nperseg)
        _, s_rr = _spectra(r, r, dt, nperseg)
        _, s_uu = _spectra(u, u, dt, nperseg)
        _, s_yy = _spectra(y, y, dt, nperseg)
        rr, uu, yy = s_rr.real, s_uu.real, s_yy.real

        def combined(ry: ComplexArray, ru: ComplexArray, r2: Any, u2: Any, y2: Any) -> Any:
            with np.errstate(divide='ignore', invalid='ignore'):
                g_ry = np.abs(ry) ** 2 / (r2 * y2)
                g_ru = np.abs(ru) ** 2 / (r2 * u2)
                # Relative variance of a ratio of two estimates adds: (1-g)/g = sum of both.
                q = (1.0 - g_ry) / g_ry + (1.0 - g_ru) / g_ru
                return np.nan_to_num(1.0 / (1.0 + q), nan=0.0)

        with np.errstate(divide='ignore', invalid='ignore'):
            per_axis = np.nan_to_num(s_ry / s_ru)
            joint = np.nan_to_num(s_ry.sum(axis=1) / s_ru.sum(axis=1))
        per_coh = combined(s_ry, s_ru, rr, uu, yy)
        coh = combined(
            s_ry.sum(axis=1), s_ru.sum(axis=1), rr.sum(axis=1), uu.sum(axis=1), yy.sum(axis=1)
        )
        ref_psd = rr.sum(axis=1)
        estimator = 'closed loop: indirect H1 from the excitation r, G = S_ry / S_ru'
    else:
        f, s_uy = _spectra(u, y, dt, nperseg)
        _, s_uu = _spectra(u, u, dt, nperseg)
        _, s_yy = _spectra(y, y, dt, nperseg)
        uu, yy = s_uu.real, s_yy.real
        with np.errstate(divide='ignore', invalid='ignore'):
            per_axis = np.nan_to_num(s_uy / uu)
            joint = np.nan_to_num(s_uy.sum(axis=1) / uu.sum(axis=1))
            per_coh = np.nan_to_num(np.abs(s_uy) ** 2 / (uu * yy))
            coh = np.nan_to_num(np.abs(s_uy.sum(axis=1)) ** 2 / (uu.sum(axis=1) * yy.sum(axis=1)))
        ref_psd = uu.sum(axis=1)
        estimator = 'open loop: H1 from the command u, G = S_uy / S_uu'
    n_axes = u.shape[1]
    return FrequencyResponse(
        f_hz=f,
        response=np.asarray(joint, dtype=complex),
        coherence=np.clip(np.asarray(coh, dtype=float), 0.0, 1.0),
        per_axis=np.asarray(per_axis, dtype=complex),
        per_axis_coherence=np.clip(np.asarray(per_coh, dtype=float), 0.0, 1.0),
        reference_psd=np.asarray(ref_psd, dtype=float),
        estimator=estimator,
        nperseg=nperseg,
        averages=_averages(len(u), nperseg) * n_axes,
        axes=record.axes,
    )


def excited_band(f_hz: FloatArray, psd: FloatArray, *, floor: float = 1e-4) -> tuple[float, float]:
    """Band where the excitation's PSD is within `floor` of its maximum [Hz]."""
    pos = f_hz > 0
    if not np.any(pos) or not np.max(psd[pos]) > 0:
        return float('nan'), float('nan')
    on = pos & (psd >= floor * np.max(psd[pos]))
    return float(f_hz[on].min()), float(f_hz[on].max())


def coherence_weights(coherence: FloatArray) -> FloatArray:
    """gamma^2 / (1 - gamma^2): the inverse relative variance of an H1 estimate."""
    g = np.clip(coherence, 0.0, MAX_WEIGHT_COHERENCE)
    out: FloatArray = g / (1.0 - g)
    return out


# -- fitting --------------------------------------------------------------------------------------


def _stabilize(den: FloatArray) -> FloatArray:
    """Reflect right-half-plane roots into the left half (keeps the magnitude response)."""
    roots = np.roots(den)
    if roots.size == 0:
        return den
    scale = max(float(np.max(np.abs(roots))), 1e-12)
    re = -np.maximum(np.abs(roots.real), 1e-6 * scale)
    fixed = re + 1j * roots.imag
    out: FloatArray = np.real(np.poly(fixed)) * den[0]
    return out


def levy_sk(
    f_hz: FloatArray,
    h: ComplexArray,
    weights: FloatArray,
    *,
    order: int,
    zeros: int,
    iterations: int = 15,
) -> tuple[FloatArray, FloatArray]:
    """Continuous (num, den) fitting h(f) by Levy + Sanathanan-Koerner iterations.

    Minimises sum w |b(s) - h a(s)|^2 / |a_prev(s)|^2 with a monic (linear least squares per
    iteration), in the normalised variable s / w0 for conditioning. Weights are relative:
    w / |h|^2 makes the error relative to the response.
    """
    w0 = 2.0 * math.pi * math.sqrt(float(f_hz.min()) * float(f_hz.max()))
    s = 2j * math.pi * f_hz / w0
    n, m = order, zeros
    wt = np.sqrt(weights) / np.maximum(np.abs(h), 1e-300)
    a_prev = np.ones_like(s)
    coef = np.zeros(m + 1 + n)
    for _ in range(iterations):
        sw = wt / np.abs(a_prev)
        cols = [s**k for k in range(m + 1)] + [-h * s**k for k in range(n)]
        mat = np.stack(cols, axis=1) * sw[:, None]
        rhs = h * s**n * sw
        big = np.vstack([mat.real, mat.imag])
        vec = np.concatenate([rhs.real, rhs.imag])
        norms = np.linalg.norm(big, axis=0)
        norms[norms == 0] = 1.0
        sol, *_ = np.linalg.lstsq(big / norms, vec, rcond=None)
        new = sol / norms
        a_poly = np.concatenate([[1.0], new[m + 1 :][::-1]])  # highest power first
        a_prev = np.polyval(a_poly, s)
        if np.allclose(new, coef, rtol=1e-10, atol=0.0):
            coef = new
            break
        coef = new
    b = coef[: m + 1]
    a = np.concatenate([coef[m + 1 :], [1.0]])  # lowest power first, a_n = 1
    # G(s) = sum b_k (s/w0)^k / sum a_k (s/w0)^k; multiply both by w0^n.
    num = np.array([b[k] * w0 ** (n - k) for k in range(m, -1, -1)])
    den = np.array([a[k] * w0 ** (n - k) for k in range(n, -1, -1)])
    den = _stabilize(den)
    return num / den[0], den / den[0]


class _Params:
    """Packing of a model into the optimiser's vector.

    Denominator coefficients (all positive for a stable polynomial) by their logarithms; a
    constant numerator by the logarithm of its magnitude (its sign fixed); a numerator with
    zeros linearly, scaled by its largest initial coefficient; the delay in samples.
    """

    def __init__(self, model: IdentifiedModel, *, fit_delay: bool, dt: float) -> None:
        self.n = model.order
        self.m = model.n_zeros
        self.dt = dt
        self.unit = model.unit_rad
        self.fit_delay = fit_delay
        self.delay = model.delay_s
        self.sign = 1.0 if model.num[0] >= 0 else -1.0
        self.scale = max(abs(v) for v in model.num) or 1.0

    def pack(self, model: IdentifiedModel) -> FloatArray:
        if self.m == 0:
            x_num = [math.log(max(abs(model.num[0]), 1e-300))]
        else:
            x_num = [v / self.scale for v in model.num]
        x_den = [math.log(max(v, 1e-300)) for v in model.den[1:]]
        x = [*x_num, *x_den]
        if self.fit_delay:
            x.append(min(max(model.delay_s / self.dt, 1e-3), MAX_DELAY_SAMPLES - 1e-3))
        return np.asarray(x, dtype=float)

    def unpack(self, x: FloatArray) -> IdentifiedModel:
        k = self.m + 1
        if self.m == 0:
            num: tuple[float, ...] = (self.sign * math.exp(float(x[0])),)
        else:
            num = tuple(float(v) * self.scale for v in x[:k])
        den = (1.0, *(math.exp(float(v)) for v in x[k : k + self.n]))
        delay = float(x[k + self.n]) * self.dt if self.fit_delay else self.delay
        return IdentifiedModel(num=num, den=den, delay_s=delay, unit_rad=self.unit)

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        size = self.m + 1 + self.n + (1 if self.fit_delay else 0)
        lo = np.full(size, -np.inf)
        hi = np.full(size, np.inf)
        if self.fit_delay:
            lo[-1], hi[-1] = 0.0, MAX_DELAY_SAMPLES
        return lo, hi


def _safe(fun: Callable[[FloatArray], FloatArray], size: int) -> Callable[[FloatArray], FloatArray]:
    """A residual function that answers a huge residual where the model cannot be built."""

    def wrapped(x: FloatArray) -> FloatArray:
        try:
            r = fun(x)
        except (PlantError, SysIdError, linalg.LinAlgError, ValueError, OverflowError):
            return np.full(size, 1e6)
        if not np.all(np.isfinite(r)):
            return np.full(size, 1e6)
        return r

    return wrapped


def frequency_error(
    model: IdentifiedModel,
    frf: FrequencyResponse,
    mask: NDArray[np.bool_],
    weights: FloatArray,
    dt: float,
    latency: int,
) -> float:
    """Coherence-weighted RMS relative error of the complex response over the fit band [%]."""
    f = frf.f_hz[mask]
    h = frf.response[mask] / model.unit_rad
    hm = discrete_response(model, f, dt, latency) / model.unit_rad
    w = weights[mask]
    e = np.abs(hm - h) ** 2 / np.abs(h) ** 2
    return 100.0 * math.sqrt(float(np.sum(w * e) / np.sum(w)))


def _peak_start(f: FloatArray, hc: ComplexArray) -> tuple[FloatArray, FloatArray] | None:
    """Second-order start by peak picking: resonance, half-power bandwidth, gain."""
    mag = np.abs(hc)
    i = int(np.argmax(mag))
    fp = float(f[i])
    if fp <= 0:
        return None
    half = mag[i] / math.sqrt(2.0)
    lo = np.flatnonzero((f < fp) & (mag <= half))
    hi = np.flatnonzero((f > fp) & (mag <= half))
    if lo.size and hi.size:
        zeta = min(max((float(f[hi[0]]) - float(f[lo[-1]])) / (2.0 * fp), 1e-3), 1.0)
    else:
        zeta = 0.5
    wn = 2.0 * math.pi * fp
    sign = 1.0 if float(np.real(hc[0])) >= 0 else -1.0
    # Gain from the low-frequency plateau if there is one, else from the peak k/(2 zeta wn^2).
    low = f[0] < fp / 3.0
    k = float(mag[0]) * wn * wn if low else float(mag[i]) * 2.0 * zeta * wn * wn
    return np.array([sign * k]), np.array([1.0, 2.0 * zeta * wn, wn * wn])


def _starts(
    f: FloatArray,
    hc: ComplexArray,
    w: FloatArray,
    *,
    order: int,
    zeros: int,
    dt: float,
) -> list[tuple[FloatArray, FloatArray]]:
    """Starting models: Levy/SK over nested bands (the hold is mild below fs/4), peak picking."""
    need = max(MIN_FIT_POINTS, 2 * (order + zeros + 1))
    f_peak = float(f[int(np.argmax(np.abs(hc) * (f <= 0.25 / dt)))])
    out: list[tuple[FloatArray, FloatArray]] = []
    for top in (0.25 / dt, 10.0 * f_peak, 3.0 * f_peak):
        sub = f <= top
        if np.count_nonzero(sub) < need:
            continue
        try:
            out.append(levy_sk(f[sub], hc[sub], w[sub], order=order, zeros=zeros))
        except (linalg.LinAlgError, ValueError):
            continue
    if order == 2 and zeros == 0:
        peak = _peak_start(f, hc)
        if peak is not None:
            out.append(peak)
    return out


def fit_frequency_response(
    frf: FrequencyResponse,
    mask: NDArray[np.bool_],
    weights: FloatArray,
    *,
    dt: float,
    latency: int,
    order: int,
    zeros: int,
    fit_delay: bool,
    unit_rad: float = MODEL_UNIT_RAD,
    n_refine: int = 3,
) -> IdentifiedModel:
    """Levy/SK (and peak-picking) starts, then nonlinear least squares on the exact response.

    Every start is scored by the weighted error of its exact discrete response; the best
    `n_refine` are refined by least squares and the best result wins. With `fit_delay`, the
    starts are made for delays of 0..4 samples.
    """
    f = frf.f_hz[mask]
    h = frf.response[mask] / unit_rad  # model units per volt
    w = weights[mask]
    omega = 2.0 * math.pi * f
    delays = np.arange(0.0, 4.01, 0.5) * dt if fit_delay else np.array([0.0])
    # Polarity from the lowest frequencies (latency removed): a constant numerator keeps it.
    hc0 = h * np.exp(1j * omega * (latency + 0.5) * dt)
    sign = 1.0 if float(np.real(hc0[: max(3, len(f) // 50)].mean())) >= 0 else -1.0
    scored: list[tuple[float, IdentifiedModel]] = []
    for tau in delays:
        hc = h * np.exp(1j * omega * ((latency + 0.5) * dt + tau))
        for num, den in _starts(f, hc, w, order=order, zeros=zeros, dt=dt):
            if zeros == 0:
                num = np.array([sign * abs(float(num[0]))])
            try:
                cand = IdentifiedModel(
                    num=tuple(num), den=tuple(den), delay_s=float(tau), unit_rad=unit_rad
                )
                err = frequency_error(cand, frf, mask, weights, dt, latency)
            except (PlantError, SysIdError, linalg.LinAlgError, ValueError):
                continue
            if math.isfinite(err):
                scored.append((err, cand))
    if not scored:
        msg = 'the frequency response could not be fitted (no stable starting model found)'
        raise SysIdError(msg)
    scored.sort(key=lambda item: item[0])
    sw = np.sqrt(w) / np.abs(h)
    best = scored[0]
    for _, start in scored[:n_refine]:
        par = _Params(start, fit_delay=fit_delay, dt=dt)

        def residual(x: FloatArray, par: _Params = par) -> FloatArray:
            hm = discrete_response(par.unpack(x), f, dt, latency) / unit_rad
            e = (hm - h) * sw
            return np.concatenate([e.real, e.imag])

        sol = optimize.least_squares(
            _safe(residual, 2 * len(f)),
            par.pack(start),
            method='trf',
            x_scale='jac',
            bounds=par.bounds(),
            max_nfev=300,
        )
        fitted = par.unpack(sol.x)
        err = frequency_error(fitted, frf, mask, weights, dt, latency)
        if math.isfinite(err) and err < best[0]:
            best = (err, fitted)
    return best[1]


def time_error(model: IdentifiedModel, record: SweepRecord, latency: int, skip: int) -> float:
    """Normalised RMS error of the simulated angle after `skip` samples [%]."""
    y = record.measured - record.measured.mean(axis=0)
    ys = simulate_output(model, record.command, record.dt, latency)
    e = (y - ys)[skip:]
    ref = y[skip:]
    return 100.0 * math.sqrt(float(np.sum(e * e)) / float(np.sum(ref * ref)))


def refine_time_domain(
    model: IdentifiedModel, record: SweepRecord, *, latency: int, fit_delay: bool, skip: int
) -> IdentifiedModel:
    """Output-error refinement: minimise ||y - G u|| over the model's parameters."""
    y = record.measured - record.measured.mean(axis=0)
    u = record.command
    scale = float(np.std(y[skip:])) or 1.0
    par = _Params(model, fit_delay=fit_delay, dt=record.dt)
    size = int(y[skip:].size)

    def residual(x: FloatArray) -> FloatArray:
        ys = simulate_output(par.unpack(x), u, record.dt, latency)
        out: FloatArray = ((y - ys)[skip:] / scale).ravel()
        return out

    fun = _safe(residual, size)
    sol = optimize.least_squares(
        fun, par.pack(model), method='trf', x_scale='jac', bounds=par.bounds(), max_nfev=200
    )
    refined = par.unpack(sol.x)
    if time_error(refined, record, latency, skip) > time_error(model, record, latency, skip):
        return model
    return refined


def fit_model(
    frf: FrequencyResponse,
    mask: NDArray[np.bool_],
    weights: FloatArray,
    record: SweepRecord,
    *,
    latency: int,
    order: int,
    zeros: int,
    fit_delay: bool,
    skip: int,
    refine: bool,
) -> ModelFit:
    """Frequency-domain fit, then the time-domain refinement, with both errors."""
    dt = record.dt
    ff = fit_frequency_response(
        frf, mask, weights, dt=dt, latency=latency, order=order, zeros=zeros, fit_delay=fit_delay
    )
    refined = (
        refine_time_domain(ff, record, latency=latency, fit_delay=fit_delay, skip=skip)
        if refine
        else ff
    )
    return ModelFit(
        frequency_fit=ff,
        refined=refined,
        freq_error_before=frequency_error(ff, frf, mask, weights, dt, latency),
        freq_error_after=frequency_error(refined, frf, mask, weights, dt, latency),
        time_error_before=time_error(ff, record, latency, skip),
        time_error_after=time_error(refined, record, latency, skip),
        refined_by_time_domain=refine,
    )


# -- differential feedback, margins -----------------------------------------------------------------


def design_feedback(model: NominalModel, target_damping: float) -> FeedbackDesign:
    """Alpha of the differential feedback (eq. 2) for `target_damping` on `model`."""
    try:
        alpha = alpha_for_damping(model, target_damping)
        note = ''
    except ConfigError as exc:
        alpha, note = 0.0, str(exc)
    den = model.compensated_den(alpha)
    return FeedbackDesign(
        target_damping=target_damping,
        alpha=alpha,
        damping_before=model.zeta,
        damping_after=den[1] / (2.0 * math.sqrt(den[2])),
        compensated_den=den,
        note=note,
    )


def compensated_response(model: IdentifiedModel, alpha: float, f_hz: FloatArray) -> ComplexArray:
    """G / (1 + alpha s G) (velocity feedback around the model, eq. 2 for second order)."""
    g = model.response(f_hz)
    s = 2j * math.pi * np.asarray(f_hz, dtype=float)
    out: ComplexArray = g / (1.0 + alpha * s * g * model.unit_rad)
    return out


def loop_margins(
    model: NominalModel,
    loop: LoopConfig | None = None,
    *,
    measurement_latency: int = 1,
    command_latency: int = 1,
) -> Margins:
    """Margins of the PID loop of `loop` (default: the default controller) on `model`."""
    cfg = loop or LoopConfig()
    law = create('pid', loop=cfg, shape=(1,))
    plant = nominal_plant(
        model, cfg.dt, measurement_latency=measurement_latency, command_latency=command_latency
    )
    return LoopAnalysis.of(law, plant).margins()


# -- the pipeline -----------------------------------------------------------------------------------


def _excited_axes(ref: FloatArray, axes: tuple[str, ...]) -> list[int]:
    rms = np.sqrt(np.mean((ref - ref.mean(axis=0)) ** 2, axis=0))
    return [i for i in range(len(axes)) if rms[i] > MIN_EXCITATION_RMS]


def _select_axes(record: SweepRecord, keep: Sequence[int]) -> SweepRecord:
    idx = list(keep)
    return replace(
        record,
        command=record.command[:, idx],
        measured=record.measured[:, idx],
        excitation=None if record.excitation is None else record.excitation[:, idx],
        axes=tuple(record.axes[i] for i in idx),
    )


def identify(record: SweepRecord, options: SysIdOptions | None = None) -> SysIdResult:
    """Identify the mirror from a sweep record (see the module docstring)."""
    opt = options or SysIdOptions()
    dt = record.dt
    notes = list(record.notes)
    skip = round(opt.skip_s / dt)
    n_eff = record.n_samples - skip
    nperseg = int(opt.nperseg) if opt.nperseg else auto_nperseg(n_eff)
    need = max(MIN_SAMPLES, nperseg + (MIN_AVERAGES - 1) * (nperseg - nperseg // 2))
    if n_eff < need:
        msg = (
            f'record too short: {max(n_eff, 0)} samples ({max(n_eff, 0) * dt:.3g} s) after '
            f'skipping {opt.skip_s:g} s, need at least {need} ({need * dt:.3g} s) for '
            f'{MIN_AVERAGES} averages of {nperseg}-sample segments; record longer'
        )
        raise SysIdError(msg)
    # Excitation present, and on which axes.
    if record.closed_loop and record.excitation is None:
        msg = (
            'closed-loop record without the excitation signal r: G = S_ry/S_ru needs it '
            '(record controller/state at every sample, state_every = 1)'
        )
        raise SysIdError(msg)
    ref = (
        record.excitation
        if record.closed_loop and record.excitation is not None
        else record.command
    )
    keep = _excited_axes(ref[skip:], record.axes)
    if not keep:
        what = 'excitation signal' if record.closed_loop else 'command'
        rms = float(np.sqrt(np.mean((ref[skip:] - ref[skip:].mean(axis=0)) ** 2)))
        msg = (
            f'no excitation: the {what} is constant (RMS variation {rms:.3g} V) on every axis; '
            'run the excite mode (fsm-launch --mode excite, or fsm-ctl mode excite)'
        )
        raise SysIdError(msg)
    if len(keep) < len(record.axes):
        dropped = [a for i, a in enumerate(record.axes) if i not in keep]
        notes.append(f'not excited, left out: {", ".join(dropped)}')
        record = _select_axes(record, keep)
    y_rms = np.sqrt(np.mean((record.measured[skip:] - record.measured[skip:].mean(axis=0)) ** 2))
    if not y_rms > 0:
        msg = 'the measured angle does not move: no response to the excitation (sensor off?)'
        raise SysIdError(msg)
    lim = float(np.max(np.abs(record.command)))
    sat = float(np.mean(np.abs(record.command[skip:]) >= lim * (1 - 1e-12)))
    if sat > 0.01 and lim > 0:
        notes.append(
            f'{100 * sat:.1f} % of the commands sit at {lim:g} V (the limit?): '
            'lower excite.amplitude'
        )
    latency = (
        int(opt.latency_samples)
        if opt.latency_samples is not None
        else (
            int(record.latency_samples)
            if record.latency_samples is not None
            else DEFAULT_LATENCY_SAMPLES
        )
    )
    frf = estimate_frf(record, nperseg=nperseg, skip=skip)
    # Fit band: the excitation's, within (2 df, 0.45 fs), narrowed by the options.
    df = 1.0 / (nperseg * dt)
    lo, hi = record.band if record.band is not None else excited_band(frf.f_hz, frf.reference_psd)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = 0.0, math.inf
    lo = max(lo, 2.0 * df, opt.f_min or 0.0)
    hi = min(hi, AUTO_F_MAX_FRACTION / dt, opt.f_max or math.inf)
    band = (frf.f_hz >= lo) & (frf.f_hz <= hi)
    if not np.any(band):
        msg = f'fit band {lo:g}..{hi:g} Hz holds no frequency of the {df:.3g} Hz grid'
        raise SysIdError(msg)
    good = band & (frf.coherence >= opt.min_coherence)
    n_params = opt.order + opt.zeros + 1 + (1 if opt.fit_delay else 0)
    if np.count_nonzero(good) < max(MIN_FIT_POINTS, 2 * n_params):
        med = float(np.median(frf.coherence[band]))
        msg = (
            f'coherence too low: only {int(np.count_nonzero(good))} of '
            f'{int(np.count_nonzero(band))} frequencies in {lo:.3g}..{hi:.3g} Hz reach '
            f'{opt.min_coherence:g} (median {med:.2f}); raise excite.amplitude, record longer '
            'or check that the command reaches the mirror'
        )
        raise SysIdError(msg)
    covered = float(np.count_nonzero(good)) / float(np.count_nonzero(band))
    if covered < 0.5:
        notes.append(
            f'only {100 * covered:.0f} % of the fit band has coherence >= {opt.min_coherence:g}'
        )
    weights = coherence_weights(frf.coherence)
    if opt.log_weighting:
        # Equal weight per decade: the linear Welch grid would give the top decade 90 %.
        weights = weights * np.where(frf.f_hz > 0, 1.0 / np.maximum(frf.f_hz, 1e-300), 0.0)
    fit = fit_model(
        frf,
        good,
        weights,
        record,
        latency=latency,
        order=opt.order,
        zeros=opt.zeros,
        fit_delay=opt.fit_delay,
        skip=skip,
        refine=opt.refine,
    )
    if opt.order == 2 and opt.zeros == 0 and not opt.fit_delay:
        ctl_fit = fit
    else:
        ctl_fit = fit_model(
            frf,
            good,
            weights,
            record,
            latency=latency,
            order=2,
            zeros=0,
            fit_delay=False,
            skip=skip,
            refine=opt.refine,
        )
        notes.append('controller model: a second-order fit made alongside (k/(s^2 + b1 s + b0))')
    feedback = design_feedback(ctl_fit.refined.nominal(), opt.target_damping)
    if feedback.note:
        notes.append(f'differential feedback: {feedback.note}')
    return SysIdResult(
        dt=dt,
        n_samples=record.n_samples,
        skipped_samples=skip,
        axes=record.axes,
        closed_loop=record.closed_loop,
        latency_samples=latency,
        band_hz=(float(lo), float(hi)),
        fit_points=int(np.count_nonzero(good)),
        frf=frf,
        fit=fit,
        controller_fit=ctl_fit,
        feedback=feedback,
        options=opt,
        source=record.source,
        notes=tuple(notes),
    )


# -- the sweep on the simulator -------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, eq=False)
class SimulatedSweep:
    """A sweep run through the offline engine, and the truth it ran on."""

    record: SweepRecord
    trace: Trace
    controller: ControllerConfig
    plant: PlantConfig
    excite: ExciteConfig
    truth: IdentifiedModel


def truth_model(plant: PlantConfig) -> IdentifiedModel:
    """The simulator's true plant (errors and resonances applied) in model units."""
    num, den = true_transfer(plant)
    unit = plant.model.unit_rad
    return IdentifiedModel(
        num=tuple(float(v) / unit for v in num),
        den=tuple(float(v) for v in den),
        delay_s=plant.model.delay_s,
        unit_rad=unit,
    )


def simulate_sweep(
    *,
    controller: ControllerConfig | None = None,
    plant: PlantConfig | None = None,
    excite: ExciteConfig | None = None,
    duration_s: float = 10.0,
    seed: int = 0,
) -> SimulatedSweep:
    """Run mode `excite` on the plant simulator through the offline engine.

    Defaults: the paper-static scenario's controller and plant (equation 1, 5 kHz, two samples
    of latency, sensor noise 1.62 urad RMS) and the default `excite.*` section.
    """
    if controller is None or plant is None:
        from fsm_analysis.scenario import load_scenario

        sc = load_scenario('paper-static')
        controller = controller or sc.controller
        plant = plant or sc.plant
    ex = excite or controller.section('excite')
    if not isinstance(ex, ExciteConfig):
        msg = 'the controller has no excite section (is the excite law registered?)'
        raise SysIdError(msg)
    try:
        ctl = ControllerConfig(
            mode='excite', loop=controller.loop, sections={**controller.sections, 'excite': ex}
        )
    except ConfigError as exc:
        msg = f'invalid excitation: {exc}'
        raise SysIdError(msg) from exc
    dt = ctl.loop.dt
    n = round(duration_s / dt)
    if n < 1:
        msg = f'duration must be at least one sample, got {duration_s} s'
        raise SysIdError(msg)
    trace = simulate(controller=ctl, plant=plant, n_steps=n, seeds=(int(seed),))
    record = record_from_trace(trace, excite=ex, latency=plant.total_latency_samples)
    return SimulatedSweep(
        record=record,
        trace=trace,
        controller=ctl,
        plant=plant,
        excite=ex,
        truth=truth_model(plant),
    )


def record_from_trace(
    trace: Trace, *, excite: ExciteConfig, latency: int | None = None, lane: int = 0
) -> SweepRecord:
    """The `SweepRecord` of one lane of an engine trace run in mode excite."""
    return SweepRecord(
        dt=trace.dt,
        command=trace.command[:, lane, :],
        measured=trace.measured[:, lane, :],
        excitation=trace.estimate[:, lane, :],
        closed_loop=excite.closed_loop,
        band=excite.band(trace.dt),
        latency_samples=latency,
        source=f'offline engine, seed {trace.seeds[lane]}',
    )


# -- outputs ----------------------------------------------------------------------------------------


def model_params(result: SysIdResult, *, include_alpha: bool = True) -> dict[str, dict[str, Any]]:
    """ROS parameters per node: plant_sim gets the model, controller the second-order model."""
    m = result.model
    ctl = result.controller_fit.refined
    plant = {
        'model.num': list(m.num),
        'model.den': list(m.den),
        'model.unit_rad': m.unit_rad,
        'model.delay_s': m.delay_s,
    }
    controller: dict[str, Any] = {
        'model.num': list(ctl.num),
        'model.den': list(ctl.den),
        'model.unit_rad': ctl.unit_rad,
    }
    if include_alpha and not result.feedback.note:
        controller['feedback.alpha'] = result.feedback.alpha
    return {'plant_sim': plant, 'controller': controller}


def params_yaml(result: SysIdResult, *, namespace: str = 'fsm', include_alpha: bool = True) -> str:
    """ROS 2 parameter file (`--params-file`, `fsm-launch --params`) with the identified model."""
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    params = model_params(result, include_alpha=include_alpha)
    doc = {f'{ns}/{node}': {'ros__parameters': p} for node, p in params.items()}
    m = result.model
    head = [
        '# Identified by fsm-sysid: continuous-time, highest power first, den monic, V -> mrad.',
        f'# {result.source or "record"}; {result.frf.estimator}.',
        f'# damping {m.damping:.4f}, natural frequency {m.natural_frequency_hz:.3f} Hz; '
        f'time-domain fit error {result.fit.time_error_before:.3g} % -> '
        f'{result.fit.time_error_after:.3g} % after refinement.',
    ]
    if include_alpha and not result.feedback.note:
        head.append(
            f'# feedback.alpha: differential feedback for damping '
            f'{result.feedback.target_damping:g} (paper eq. 2) on the controller model.'
        )
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    return '\n'.join(head) + '\n' + body


def _fit_dict(fit: ModelFit) -> dict[str, Any]:
    return {
        'frequency_fit': fit.frequency_fit.as_dict(),
        'refined': fit.refined.as_dict(),
        'frequency_error_percent': {'before': fit.freq_error_before, 'after': fit.freq_error_after},
        'time_error_percent': {'before': fit.time_error_before, 'after': fit.time_error_after},
        'refined_by_time_domain': fit.refined_by_time_domain,
    }


def result_dict(
    result: SysIdResult,
    *,
    files: Mapping[str, str] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """JSON-ready summary: `model.num` / `model.den` (V -> mrad), fits, errors, design."""
    fb = result.feedback
    out: dict[str, Any] = {
        'model': result.model.as_dict(),
        'controller_model': result.controller_fit.refined.as_dict(),
        'params': model_params(result),
        'estimator': result.frf.estimator,
        'closed_loop': result.closed_loop,
        'axes': list(result.axes),
        'sample_time_s': result.dt,
        'samples': result.n_samples,
        'skipped_samples': result.skipped_samples,
        'latency_samples': result.latency_samples,
        'band_hz': list(result.band_hz),
        'fit_points': result.fit_points,
        'welch': {'nperseg': result.frf.nperseg, 'averages': result.frf.averages},
        'coherence_in_band': _coherence_summary(result),
        'order': result.options.order,
        'zeros': result.options.zeros,
        'fit_delay': result.options.fit_delay,
        'fit': _fit_dict(result.fit),
        'controller_fit': _fit_dict(result.controller_fit),
        'differential_feedback': {
            'target_damping': fb.target_damping,
            'alpha': fb.alpha,
            'alpha_unit': 'V/(rad/s)',
            'damping_before': fb.damping_before,
            'damping_after': fb.damping_after,
            'compensated_den': list(fb.compensated_den),
            'note': fb.note,
        },
        'source': result.source,
        'notes': list(result.notes),
    }
    if files:
        out['files'] = dict(files)
    if extra:
        out.update(extra)
    return out


def _coherence_summary(result: SysIdResult) -> dict[str, float]:
    lo, hi = result.band_hz
    band = (result.frf.f_hz >= lo) & (result.frf.f_hz <= hi)
    c = result.frf.coherence[band]
    return {'min': float(c.min()), 'median': float(np.median(c)), 'mean': float(c.mean())}


def relative_errors(fitted: IdentifiedModel, truth: IdentifiedModel) -> dict[str, float]:
    """Relative coefficient errors of two models of the same structure [-] (else empty).

    Second order over a constant: k, b1, b0; otherwise num[i] and den[i]. Also the damping of
    the dominant mode and, when either has one, the delay.
    """
    if fitted.order != truth.order or fitted.n_zeros != truth.n_zeros:
        return {}
    out: dict[str, float] = {}
    if fitted.order == 2 and fitted.n_zeros == 0:
        out['k'] = fitted.num[0] / truth.num[0] - 1.0
        out['b1'] = fitted.den[1] / truth.den[1] - 1.0
        out['b0'] = fitted.den[2] / truth.den[2] - 1.0
    else:
        for i, (x, y) in enumerate(zip(fitted.num, truth.num, strict=True)):
            out[f'num[{i}]'] = x / y - 1.0 if y else x - y
        for i, (x, y) in enumerate(zip(fitted.den[1:], truth.den[1:], strict=True), start=1):
            out[f'den[{i}]'] = x / y - 1.0 if y else x - y
    out['damping'] = fitted.damping / truth.damping - 1.0
    if truth.delay_s > 0:
        out['delay_s'] = fitted.delay_s / truth.delay_s - 1.0
    return out


__all__ = [
    'DEFAULT_LATENCY_SAMPLES',
    'MODEL_UNIT_RAD',
    'FeedbackDesign',
    'FrequencyResponse',
    'IdentifiedModel',
    'ModelFit',
    'SimulatedSweep',
    'SweepRecord',
    'SysIdOptions',
    'SysIdResult',
    'compensated_response',
    'design_feedback',
    'discrete_response',
    'discrete_transfer',
    'estimate_frf',
    'excited_band',
    'fit_frequency_response',
    'identify',
    'levy_sk',
    'loop_margins',
    'model_params',
    'params_yaml',
    'record_from_trace',
    'refine_time_domain',
    'relative_errors',
    'result_dict',
    'simulate_output',
    'simulate_sweep',
    'step_response',
    'time_error',
    'truth_model',
]
