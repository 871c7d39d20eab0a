"""Accelerometer feedforward on top of any feedback law: a designed filter, or one that learns.

The disturbance of the paper is input-equivalent (d at the plant input, volts), and the base
acceleration a that causes it is measurable: an accelerometer on the mirror base reads x ~ a.
A feedforward command u_ff = F(x) added to the law's command before the saturation cancels
d where F matches the path from a to d; it does not change the feedback loop, so every margin
of the law stays what it was (`LoopAnalysis` never sees it).

- `fixed`: F(z) = -k * H(z) * R(z) * P(z): the coupling k per axis, the path's own mode H
  (`path_hz`, unit DC gain; none: a pure gain), a first-order roll-off R that keeps the filter
  proper and the accelerometer's noise out, and a linear predictor P(z) = (1 + L) - L z^-1 that
  leads by L = `lead_samples` (the command and accelerometer latency, and half a sample for a
  disturbance that varies within a sample). Coefficients come from `fsm-sysid --disturbance`
  or from parameters.
- `adaptive`: a filtered-x normalized LMS FIR (`taps` weights per axis on x), in the
  modified form that suits a slow secondary path. With G_L the nominal plant with the loop's
  latency (command [V] -> measured angle), r = y - G_L u (u the applied command) is what the
  command does not explain: the disturbance at the sensor, G_L d, whatever the feedback law.
  The filter minimizes e = r + sum_i w_i xf_{k-i} (xf = G_L x, the filtered regressor): the
  error the current weights would leave had they been applied all along. That is a plain
  regression, so the normalized step is stable for 0 < mu < 2 however slow G_L is (the
  plain FxLMS, which waits for the plant to show each weight change, is not at this step).
  Weights have leakage and are projected on [-bound, bound] (ARC's idea); they are frozen
  while the command saturates or the accelerometer is missing, and kept across mode
  switches.

Every change of `mode` and every drop-out of the accelerometer fades (raised cosine over
`fade_s`): the command never jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_control.blocks import SosFilter, tustin_sos
from fsm_control.config import LoopConfig
from fsm_control.errors import ConfigError
from fsm_control.lti import DiscreteSS
from fsm_msgs_py.paramspec import param

FloatArray = NDArray[np.float64]
FeedforwardMode = Literal['none', 'fixed', 'adaptive']
MODES: tuple[str, ...] = ('none', 'fixed', 'adaptive')
#: Largest |acceleration| accepted from the accelerometer [m/s^2] (100 g): beyond it, broken.
ACCEL_LIMIT = 1000.0


@dataclass(frozen=True, kw_only=True)
class FixedFeedforward:
    """`feedforward.fixed.*`: the designed filter."""

    gain: tuple[float, float] = param(
        (0.0, 0.0),
        'Coupling k per axis (tip, tilt): the filter commands -k a (from fsm-sysid --disturbance)',
        unit='V/(m/s^2)',
    )
    path_hz: float = param(
        0.0, 'Mode of the disturbance path the filter models (0: a pure gain)', unit='Hz', min=0.0
    )
    path_zeta: float = param(0.1, 'Damping ratio of that mode', min=0.0)
    rolloff_hz: float = param(
        1000.0,
        'First-order roll-off (keeps the filter proper, the noise out); 0: none',
        unit='Hz',
        min=0.0,
    )
    lead_samples: float = param(
        3.7,
        'Latency the quadratic predictor leads by (command + accelerometer + roll-off, + half a '
        'sample; fsm_control.feedforward.design_lead)',
        unit='samples',
        min=0.0,
        max=20.0,
    )

    def __post_init__(self) -> None:
        gain = tuple(float(g) for g in self.gain)
        if len(gain) != 2 or not all(math.isfinite(g) for g in gain):
            msg = f'feedforward.fixed.gain must be two finite gains (tip, tilt), got {self.gain!r}'
            raise ConfigError(msg)
        object.__setattr__(self, 'gain', gain)
        for name in ('path_hz', 'rolloff_hz', 'lead_samples'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                msg = f'feedforward.fixed.{name} must be >= 0, got {value}'
                raise ConfigError(msg)
        if self.path_hz > 0 and not (math.isfinite(self.path_zeta) and self.path_zeta > 0):
            msg = f'feedforward.fixed.path_zeta must be > 0, got {self.path_zeta}'
            raise ConfigError(msg)


@dataclass(frozen=True, kw_only=True)
class AdaptiveFeedforward:
    """`feedforward.adaptive.*`: the filtered-x NLMS FIR."""

    taps: int = param(8, 'FIR length on the (led) accelerometer signal', min=1, max=512)
    step: float = param(0.05, 'Normalized step size mu (stable for 0 < mu < 2)', min=0.0, max=2.0)
    step_final: float = param(
        0.005,
        'The step it settles to (gear shifting: fast learning, then a quiet filter that does '
        'not chase the part of the error the accelerometer cannot explain)',
        min=0.0,
        max=2.0,
    )
    step_time_s: float = param(
        1.0, 'Time constant from step to step_final (of adaptation time)', unit='s', min=0.0
    )
    leakage: float = param(0.0, 'Leakage per sample: weights decay toward 0', min=0.0, max=0.01)
    bound: float = param(
        0.1, 'Projection bound of every weight (|w| <= bound)', unit='V/(m/s^2)', min=0.0
    )
    latency_samples: int = param(
        2, 'Loop latency of the secondary-path model (command + measurement)', min=1, max=20
    )
    regularization: float = param(
        1e-6, 'Epsilon of the normalization (keeps a silent accelerometer from driving it)', min=0.0
    )
    lead_samples: float = param(
        2.9,
        'The input is first led by this (quadratic predictor; the known accelerometer and '
        'command latency): the FIR then learns the coupling and the path, not the latency',
        unit='samples',
        min=0.0,
        max=20.0,
    )
    path_hz: float = param(
        0.0,
        'A path mode the input is shaped by before the FIR (from fsm-sysid --disturbance; 0: '
        'none): the FIR then learns gain and phase around it, not a resonance it cannot hold',
        unit='Hz',
        min=0.0,
    )
    path_zeta: float = param(0.1, 'Damping ratio of that mode', min=0.0)
    cross_axis: bool = param(
        False,
        "Each axis's filter takes both accelerometer axes (learns the sensor's cross-axis "
        'coupling and a skewed mounting); false: its own axis only',
    )

    def __post_init__(self) -> None:
        if int(self.taps) != self.taps or not 1 <= self.taps <= 512:
            msg = f'feedforward.adaptive.taps must be an integer in [1, 512], got {self.taps}'
            raise ConfigError(msg)
        if not (math.isfinite(self.step) and 0.0 <= self.step < 2.0):
            msg = f'feedforward.adaptive.step must be in [0, 2), got {self.step}'
            raise ConfigError(msg)
        if not (math.isfinite(self.step_final) and 0.0 <= self.step_final < 2.0):
            msg = f'feedforward.adaptive.step_final must be in [0, 2), got {self.step_final}'
            raise ConfigError(msg)
        if not (math.isfinite(self.step_time_s) and self.step_time_s >= 0.0):
            msg = f'feedforward.adaptive.step_time_s must be >= 0, got {self.step_time_s}'
            raise ConfigError(msg)
        if not (math.isfinite(self.leakage) and 0.0 <= self.leakage <= 0.01):
            msg = f'feedforward.adaptive.leakage must be in [0, 0.01], got {self.leakage}'
            raise ConfigError(msg)
        if not (math.isfinite(self.bound) and self.bound > 0):
            msg = f'feedforward.adaptive.bound must be > 0, got {self.bound}'
            raise ConfigError(msg)
        if int(self.latency_samples) != self.latency_samples or self.latency_samples < 1:
            msg = (
                'feedforward.adaptive.latency_samples must be an integer >= 1, got '
                f'{self.latency_samples}'
            )
            raise ConfigError(msg)
        if not (math.isfinite(self.regularization) and self.regularization >= 0):
            msg = f'feedforward.adaptive.regularization must be >= 0, got {self.regularization}'
            raise ConfigError(msg)
        for name in ('lead_samples', 'path_hz'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                msg = f'feedforward.adaptive.{name} must be >= 0, got {value}'
                raise ConfigError(msg)
        if self.path_hz > 0 and not (math.isfinite(self.path_zeta) and self.path_zeta > 0):
            msg = f'feedforward.adaptive.path_zeta must be > 0, got {self.path_zeta}'
            raise ConfigError(msg)


@dataclass(frozen=True, kw_only=True)
class FeedforwardConfig:
    """`feedforward.*`: which feedforward runs, and how it fades."""

    mode: FeedforwardMode = param(
        'none',
        'Accelerometer feedforward added to the law: none, fixed (designed filter), adaptive (FxNLMS)',
        choices=MODES,
    )
    fade_s: float = param(
        0.05, 'Fade in/out on a switch or an accelerometer drop-out (bumpless)', unit='s', min=0.0
    )
    fixed: FixedFeedforward = FixedFeedforward()
    adaptive: AdaptiveFeedforward = AdaptiveFeedforward()

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            msg = f'feedforward.mode must be one of {", ".join(MODES)}, got {self.mode!r}'
            raise ConfigError(msg)
        if not (math.isfinite(self.fade_s) and 0.0 <= self.fade_s <= 10.0):
            msg = f'feedforward.fade_s must be in [0, 10] s, got {self.fade_s}'
            raise ConfigError(msg)


def design_lead(
    *,
    dt: float,
    accel_latency_samples: int,
    accel_bandwidth_hz: float,
    command_latency_samples: int,
    rolloff_hz: float,
    within_period: bool,
) -> float:
    """The lead [samples] a `fixed` filter needs to meet the disturbance it cancels.

    The reading of sample k is the acceleration of sample k - L_a, further delayed by the
    accelerometer's first-order bandwidth (matched pole p: p / (1 - p) samples at low
    frequency); the command of sample k acts one command latency later; the filter's own
    roll-off delays by 1 / (2 pi f_r dt) samples; a disturbance that varies within the
    period is met at its middle (half a sample).
    """
    lead = float(accel_latency_samples + command_latency_samples)
    if accel_bandwidth_hz > 0:
        p = math.exp(-2.0 * math.pi * accel_bandwidth_hz * dt)
        lead += p / (1.0 - p)
    if rolloff_hz > 0:
        lead += 1.0 / (2.0 * math.pi * rolloff_hz * dt)
    if within_period:
        lead += 0.5
    return lead


def secondary_path(loop: LoopConfig, latency: int) -> DiscreteSS:
    """G_L: the nominal plant (command [V] -> measured angle [rad]) with `latency` samples."""
    from fsm_control.loop_analysis import nominal_plant

    plant = nominal_plant(loop.model, loop.dt, command_latency=1, measurement_latency=latency - 1)
    iu, iy = plant.index('u', output=False), plant.index('y', output=True)
    return DiscreteSS(
        A=plant.A,
        B=plant.B[:, iu : iu + 1],
        C=plant.C[iy : iy + 1],
        D=plant.D[iy : iy + 1, iu : iu + 1],
        dt=plant.dt,
        inputs=('u',),
        outputs=('y',),
    )


class _Fade:
    """A raised-cosine level in [0, 1] that moves toward its target at 1 / fade_s per second."""

    def __init__(self, dt: float, fade_s: float) -> None:
        self.rate = 1.0 if fade_s <= 0 else min(1.0, dt / fade_s)
        self.level = 0.0

    def step(self, on: bool) -> float:
        target = 1.0 if on else 0.0
        if self.level < target:
            self.level = min(target, self.level + self.rate)
        elif self.level > target:
            self.level = max(target, self.level - self.rate)
        return 0.5 * (1.0 - math.cos(math.pi * self.level))


def predictor_coefficients(lead: float) -> tuple[float, float, float]:
    """x_{k+L} ~ c0 x_k + c1 x_{k-1} + c2 x_{k-2}: the quadratic (Lagrange) extrapolation.

    Its error is third order in w dt (0.3 % at 44 Hz, 5 kHz, L = 3.7 samples), where the
    linear one, (1 + L) - L z^-1, errs by 2.6 % in magnitude: a feedforward meant to cancel
    97 % of a disturbance needs the better one.
    """
    return (lead + 1.0) * (lead + 2.0) / 2.0, -lead * (lead + 2.0), lead * (lead + 1.0) / 2.0


class _Predictor:
    """The quadratic extrapolator of `predictor_coefficients` on lanes x axes."""

    def __init__(self, lead: float, shape: tuple[int, ...]) -> None:
        self.c = predictor_coefficients(lead)
        self.x1 = np.zeros(shape)
        self.x2 = np.zeros(shape)

    def step(self, x: FloatArray) -> FloatArray:
        c0, c1, c2 = self.c
        out = np.asarray(c0 * x + c1 * self.x1 + c2 * self.x2, dtype=float)
        self.x2 = self.x1
        self.x1 = x.copy()
        return out


class _Fixed:
    """F(z) = -k H(z) R(z) P(z) per axis (module docstring)."""

    def __init__(self, cfg: FixedFeedforward, loop: LoopConfig, shape: tuple[int, ...]) -> None:
        dt = loop.dt
        self.k = np.broadcast_to(np.asarray(cfg.gain, dtype=float), shape).copy()
        lead = cfg.lead_samples
        self.predictor = _Predictor(lead, shape)
        self.path = _path_filter(cfg.path_hz, cfg.path_zeta, dt, shape)
        self.rolloff = None
        if cfg.rolloff_hz > 0:
            wr = 2.0 * math.pi * cfg.rolloff_hz
            self.rolloff = SosFilter(
                tustin_sos([wr], [1.0, wr], dt, prewarp_hz=cfg.rolloff_hz), shape
            )

    def step(self, x: FloatArray) -> FloatArray:
        shaped = self.predictor.step(x)
        if self.path is not None:
            shaped = self.path.step(shaped)
        if self.rolloff is not None:
            shaped = self.rolloff.step(shaped)
        return np.asarray(-self.k * shaped, dtype=float)


class _History:
    """The last `taps` rows of a signal, newest first, without copying (a doubled ring)."""

    def __init__(self, taps: int, shape: tuple[int, ...]) -> None:
        self.taps = taps
        self._buf = np.zeros((2 * taps, *shape))
        self._i = 0

    def push(self, row: FloatArray) -> None:
        i = self._i - 1 if self._i > 0 else self.taps - 1
        self._buf[i] = row
        self._buf[i + self.taps] = row
        self._i = i

    @property
    def rows(self) -> FloatArray:
        """(taps, *shape): row 0 the newest."""
        return self._buf[self._i : self._i + self.taps]


def _path_filter(
    path_hz: float, zeta: float, dt: float, shape: tuple[int, ...]
) -> SosFilter | None:
    """The path's own mode w^2 / (s^2 + 2 zeta w s + w^2) (Tustin, prewarped), or None."""
    if path_hz <= 0:
        return None
    w = 2.0 * math.pi * path_hz
    return SosFilter(
        tustin_sos([w * w], [1.0, 2.0 * zeta * w, w * w], dt, prewarp_hz=path_hz), shape
    )


class _Adaptive:
    """The filtered-x NLMS FIR (module docstring), lanes of 2 x 2 filters: each axis's
    command from both accelerometer axes (`cross_axis`), or from its own only."""

    def __init__(self, cfg: AdaptiveFeedforward, loop: LoopConfig, shape: tuple[int, ...]) -> None:
        self.cfg = cfg
        self.shape = shape
        self._dt = loop.dt
        g = secondary_path(loop, cfg.latency_samples)
        self._A = np.ascontiguousarray(g.A.T)
        self._b = g.B[:, 0].copy()
        self._c = g.C[0].copy()
        n = g.n_states
        taps = int(cfg.taps)
        axes = shape[-1]
        #: w[t, ..., a, b]: tap t from accelerometer axis b to command axis a.
        self.w = np.zeros((taps, *shape, axes))
        self._mask = None if cfg.cross_axis else np.eye(axes)
        self.predictor = _Predictor(cfg.lead_samples, shape)
        self.shaping = _path_filter(cfg.path_hz, cfg.path_zeta, loop.dt, shape)
        self.x_hist = _History(taps, shape)  # x_k, x_{k-1}, ... (led, shaped)
        self.xf_hist = _History(taps, shape)  # (G_L x)_k, ...
        self.s = np.zeros((*shape, n))  # G_L driven by x
        self.m = np.zeros((*shape, n))  # G_L driven by the applied command
        self.error = np.zeros(shape)
        self.updates = 0

    def step(self, x: FloatArray, y: FloatArray, adapt: bool) -> FloatArray:
        """Update on y_k (if `adapt`), take x_k, return the filter's output for sample k."""
        cfg = self.cfg
        self.xf_hist.push(self.s @ self._c)
        xf = self.xf_hist.rows
        # r_k = y_k - (G_L u)_k: the disturbance at the sensor; e_k: what w would leave of it
        r = y - self.m @ self._c
        self.error = r + np.einsum('t...ab,t...b->...a', self.w, xf)
        if adapt and (cfg.step > 0 or cfg.step_final > 0):
            norm = np.einsum('t...b,t...b->...', xf, xf) + cfg.regularization
            if cfg.leakage:
                self.w *= 1.0 - cfg.leakage
            gain = self.step_size() * self.error / norm[..., None]  # (..., a)
            self.w -= np.einsum('...a,t...b->t...ab', gain, xf)
            if self._mask is not None:
                self.w *= self._mask
            np.clip(self.w, -cfg.bound, cfg.bound, out=self.w)
            self.updates += 1
        led = self.predictor.step(x)
        if self.shaping is not None:
            led = self.shaping.step(led)
        self.x_hist.push(led)
        self.s = self.s @ self._A + led[..., None] * self._b
        return np.asarray(np.einsum('t...ab,t...b->...a', self.w, self.x_hist.rows), dtype=float)

    def step_size(self) -> float:
        """mu now: from `step` to `step_final` with `step_time_s` of adaptation."""
        cfg = self.cfg
        if cfg.step_time_s <= 0:
            return cfg.step_final
        decay = math.exp(-self.updates * self._dt / cfg.step_time_s)
        return cfg.step_final + (cfg.step - cfg.step_final) * decay

    def after_command(self, applied: FloatArray) -> None:
        """The applied command (law + feedforward, saturated) drives the model of what it
        explains of the measurement."""
        self.m = self.m @ self._A + applied[..., None] * self._b


class Feedforward:
    """The feedforward of one controller (lanes x axes), switchable at run time."""

    def __init__(
        self, *, config: FeedforwardConfig, loop: LoopConfig, shape: tuple[int, ...] = (2,)
    ) -> None:
        self.shape = tuple(int(n) for n in shape)
        self.loop = loop
        self.config = config
        self._fixed: _Fixed | None = None
        self._adaptive: _Adaptive | None = None
        self._fade_fixed = _Fade(loop.dt, config.fade_s)
        self._fade_adaptive = _Fade(loop.dt, config.fade_s)
        self.output = np.zeros(self.shape)
        self.dropouts = 0
        self._saturated = False
        self.configure(config, loop)

    @property
    def mode(self) -> str:
        """The configured mode."""
        return self.config.mode

    @property
    def active(self) -> bool:
        """Anything to compute (a mode on, or one still fading out)."""
        return (
            self.config.mode != 'none'
            or self._fade_fixed.level > 0
            or self._fade_adaptive.level > 0
        )

    @property
    def level(self) -> float:
        """How much of the feedforward goes out, 0..1 (the fades)."""
        return max(self._fade_fixed.level, self._fade_adaptive.level)

    @property
    def weights(self) -> FloatArray | None:
        """The adaptive filter's weights (taps, *shape), None before it ever ran."""
        return None if self._adaptive is None else self._adaptive.w

    @property
    def error(self) -> FloatArray:
        """The adaptive filter's last error [rad] (0 without one)."""
        return self._adaptive.error if self._adaptive is not None else np.zeros(self.shape)

    def configure(self, config: FeedforwardConfig, loop: LoopConfig) -> None:
        """Adopt a new config: a new filter fades in, the old one fades out (bumpless)."""
        if config.mode != 'none' and self.shape[-1] != 2:
            msg = f'the feedforward needs two axes (tip <- x, tilt <- y), got shape {self.shape}'
            raise ConfigError(msg)
        rebuild_fixed = (
            self._fixed is None or config.fixed != self.config.fixed or loop != self.loop
        )
        if config.mode == 'fixed' and rebuild_fixed:
            self._fixed = _Fixed(config.fixed, loop, self.shape)
        new_adaptive = (
            self._adaptive is None
            or config.adaptive != self.config.adaptive
            or loop.model != self.loop.model
            or loop.dt != self.loop.dt
        )
        if config.mode == 'adaptive' and new_adaptive:
            old = self._adaptive
            self._adaptive = _Adaptive(config.adaptive, loop, self.shape)
            if old is not None and old.w.shape == self._adaptive.w.shape:
                self._adaptive.w[...] = np.clip(
                    old.w, -config.adaptive.bound, config.adaptive.bound
                )
        if config.fade_s != self.config.fade_s:
            for fade in (self._fade_fixed, self._fade_adaptive):
                fade.rate = 1.0 if config.fade_s <= 0 else min(1.0, loop.dt / config.fade_s)
        self.config = config
        self.loop = loop

    def step(self, accel: ArrayLike | None, measured: ArrayLike) -> FloatArray:
        """u_ff for sample k from the accelerometer x_k [m/s^2] (None: missing) and y_k [rad].

        A missing, non-finite or impossible (beyond `ACCEL_LIMIT`) reading makes the
        feedforward fade out (counted in `dropouts`) and freezes the adaptation.
        """
        x = None if accel is None else np.asarray(accel, dtype=float)
        valid = x is not None and x.shape == self.shape and bool(np.all(np.abs(x) <= ACCEL_LIMIT))
        if not valid and self.config.mode != 'none':
            self.dropouts += 1
        mode = self.config.mode
        out = np.zeros(self.shape)
        g_fixed = self._fade_fixed.step(mode == 'fixed' and valid)
        g_adapt = self._fade_adaptive.step(mode == 'adaptive' and valid)
        xin = x if valid and x is not None else np.zeros(self.shape)
        if self._fixed is not None and (g_fixed > 0 or mode == 'fixed'):
            out += g_fixed * self._fixed.step(xin)
        if self._adaptive is not None and (g_adapt > 0 or mode == 'adaptive'):
            y = np.asarray(measured, dtype=float)
            adapt = mode == 'adaptive' and valid and not self._saturated
            out += g_adapt * self._adaptive.step(xin, y, adapt)
        self.output = out
        return out

    def after_command(self, applied: FloatArray, saturated: bool) -> None:
        """The applied command [V] (saturated), and whether it saturated."""
        self._saturated = saturated
        if self._adaptive is not None:
            self._adaptive.after_command(applied)

    def reset(self, *, keep_weights: bool = True) -> None:
        """Faded out, filter states cleared (the watchdog tripped: nothing adapts while no
        measurement comes). The learned weights are kept unless `keep_weights` is False:
        they describe the path, which a plant restart does not change; the feedforward
        fades back in with them."""
        weights = self._adaptive.w.copy() if keep_weights and self._adaptive is not None else None
        self._fixed = None
        self._adaptive = None
        self._fade_fixed.level = 0.0
        self._fade_adaptive.level = 0.0
        self.output = np.zeros(self.shape)
        self.configure(self.config, self.loop)
        if weights is not None:
            if self._adaptive is None:
                self._adaptive = _Adaptive(self.config.adaptive, self.loop, self.shape)
            if self._adaptive.w.shape == weights.shape:
                self._adaptive.w[...] = weights
