"""Identification of the disturbance path: accelerometer -> input-equivalent disturbance.

From a record of a vibration run (accelerometer readings z, measured angle y, applied
command u; any feedback mode, feedforward off), per axis:

    r = y - G_L u          (what the law's command does not explain: G d + noise)
    D(f) = S_zr / (S_zz G_L(f))

with G_L the nominal plant with the loop's latency (`fsm_control.feedforward.
secondary_path`): D is the path from the reading to the disturbance referred to the
command's input, with the lead the command needs. The `fixed` filter commands -D z, so D is
fitted, where the coherence of z and r is high, by

    D(f) ~ k H(f) exp(j 2 pi f tau)     H = 1 or w_p^2 / (s^2 + 2 zeta w_p s + w_p^2)

(k: the coupling, H: the path's mode, tau: the lead); the mode is kept only when it
explains the response clearly better than a gain. The lead of the filter adds its own
roll-off's delay to tau. The result is the controller's `feedforward.fixed.*` parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, signal

from fsm_analysis.errors import SysIdError
from fsm_control.config import LoopConfig
from fsm_control.feedforward import FixedFeedforward, secondary_path

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
#: A path mode is kept when it leaves less than this share of a gain's weighted misfit.
MODE_GAIN = 0.5


@dataclass(frozen=True, kw_only=True)
class AxisPath:
    """The fit of one axis."""

    gain: float  # V/(m/s^2)
    path_hz: float  # 0: a pure gain
    path_zeta: float
    delay_samples: float  # tau / dt: how far the disturbance leads the reading (+ command)
    coherence: float  # mean coherence z -> r over the fit band
    misfit: float  # weighted relative misfit of the model
    gain_only_misfit: float


@dataclass(frozen=True, kw_only=True)
class DisturbancePathFit:
    """The identified path of both axes, and what it rests on."""

    dt: float
    axes: tuple[AxisPath, AxisPath]
    band_hz: tuple[float, float]
    f_hz: FloatArray
    response: ComplexArray  # D(f), (freqs, 2)
    coherence: ComplexArray | FloatArray  # (freqs, 2)
    samples: int
    source: str
    rolloff_hz: float

    def fixed(self) -> FixedFeedforward:
        """The `feedforward.fixed` config (one path mode for both axes: the stronger fit)."""
        with_mode = [a for a in self.axes if a.path_hz > 0]
        path_hz = float(np.mean([a.path_hz for a in with_mode])) if with_mode else 0.0
        zeta = float(np.mean([a.path_zeta for a in with_mode])) if with_mode else 0.1
        delay = float(np.mean([a.delay_samples for a in self.axes]))
        roll = 1.0 / (2.0 * math.pi * self.rolloff_hz * self.dt) if self.rolloff_hz > 0 else 0.0
        return FixedFeedforward(
            gain=(self.axes[0].gain, self.axes[1].gain),
            path_hz=path_hz,
            path_zeta=zeta,
            rolloff_hz=self.rolloff_hz,
            lead_samples=min(max(delay + roll, 0.0), 20.0),
        )

    def params(self) -> dict[str, Any]:
        """Flat controller parameters (`feedforward.fixed.*`, and the mode)."""
        cfg = self.fixed()
        return {
            'feedforward.mode': 'fixed',
            'feedforward.fixed.gain': [float(g) for g in cfg.gain],
            'feedforward.fixed.path_hz': cfg.path_hz,
            'feedforward.fixed.path_zeta': cfg.path_zeta,
            'feedforward.fixed.rolloff_hz': cfg.rolloff_hz,
            'feedforward.fixed.lead_samples': cfg.lead_samples,
        }

    def summary(self) -> dict[str, Any]:
        """JSON-able summary."""
        return {
            'source': self.source,
            'samples': self.samples,
            'band_hz': list(self.band_hz),
            'axes': [
                {
                    'gain': a.gain,
                    'path_hz': a.path_hz,
                    'path_zeta': a.path_zeta,
                    'delay_samples': a.delay_samples,
                    'coherence': a.coherence,
                    'misfit': a.misfit,
                    'gain_only_misfit': a.gain_only_misfit,
                }
                for a in self.axes
            ],
            'params': self.params(),
        }


def _mode(f: FloatArray, f_p: float, zeta: float) -> ComplexArray:
    s = 2j * math.pi * f
    w = 2.0 * math.pi * f_p
    return np.asarray(w * w / (s * s + 2.0 * zeta * w * s + w * w), dtype=complex)


def _gain_fit(
    f: FloatArray, d: ComplexArray, w: FloatArray, dt: float, shape: ComplexArray | None = None
) -> tuple[float, float, float]:
    """Best (k, tau in samples, misfit) of k shape(f) exp(j w tau) on a grid of tau."""
    base = np.ones_like(d) if shape is None else shape
    best = (0.0, 0.0, math.inf)
    norm = float(np.sum(w * np.abs(d) ** 2)) or 1.0
    for tau in np.arange(0.0, 15.0, 0.02):
        m = base * np.exp(2j * math.pi * f * tau * dt)
        k = float(np.real(np.sum(w * np.conj(m) * d)) / np.sum(w * np.abs(m) ** 2))
        mis = float(np.sum(w * np.abs(d - k * m) ** 2)) / norm
        if mis < best[2]:
            best = (k, float(tau), mis)
    return best


def _fit_axis(
    f: FloatArray, d: ComplexArray, coh: FloatArray, szz: FloatArray, dt: float
) -> AxisPath:
    # Weight: where the reading has power and the estimate is good (coherence).
    w = szz * coh / np.maximum(1.0 - coh, 1e-3)
    k0, tau0, mis0 = _gain_fit(f, d, w, dt)
    best = AxisPath(
        gain=k0,
        path_hz=0.0,
        path_zeta=0.1,
        delay_samples=tau0,
        coherence=float(np.mean(coh)),
        misfit=mis0,
        gain_only_misfit=mis0,
    )
    norm = float(np.sum(w * np.abs(d) ** 2)) or 1.0
    sw = np.sqrt(w / norm)

    def resid(p: FloatArray) -> FloatArray:
        k, lf, lz, tau = p
        m = k * _mode(f, math.exp(lf), math.exp(lz)) * np.exp(2j * math.pi * f * tau * dt)
        r = sw * (d - m)
        return np.concatenate([r.real, r.imag])

    f_lo, f_hi = float(f[0]), float(f[-1])
    for f_p in np.geomspace(max(f_lo, 1.0), f_hi * 2.0, 12):
        for zeta in (0.05, 0.2):
            k, tau, _ = _gain_fit(f, d, w, dt, _mode(f, f_p, zeta))
            try:
                sol = optimize.least_squares(
                    resid,
                    [k, math.log(f_p), math.log(zeta), tau],
                    bounds=(
                        [-np.inf, math.log(0.5), math.log(0.005), -2.0],
                        [np.inf, math.log(0.5 / dt), math.log(2.0), 20.0],
                    ),
                )
            except ValueError:
                continue
            mis = 2.0 * float(sol.cost)
            if mis < best.misfit and mis < MODE_GAIN * mis0:
                kk, lf, lz, tt = sol.x
                best = AxisPath(
                    gain=float(kk),
                    path_hz=float(math.exp(lf)),
                    path_zeta=float(math.exp(lz)),
                    delay_samples=float(tt),
                    coherence=float(np.mean(coh)),
                    misfit=mis,
                    gain_only_misfit=mis0,
                )
    return best


def identify_disturbance_path(
    *,
    accel: FloatArray,
    measured: FloatArray,
    command: FloatArray,
    loop: LoopConfig,
    latency_samples: int = 2,
    skip_s: float = 0.5,
    min_coherence: float = 0.8,
    band_hz: tuple[float, float] | None = None,
    nperseg: int | None = None,
    rolloff_hz: float | None = None,
    source: str = 'arrays',
) -> DisturbancePathFit:
    """Fit the path of both axes from (samples, 2) records of one run (module docstring)."""
    dt = loop.dt
    z = np.asarray(accel, dtype=float)
    y = np.asarray(measured, dtype=float)
    u = np.asarray(command, dtype=float)
    if not (z.shape == y.shape == u.shape and z.ndim == 2 and z.shape[1] >= 2):
        msg = f'accel, measured and command need equal shapes (samples, 2), got {z.shape}, {y.shape}, {u.shape}'
        raise SysIdError(msg)
    if not (np.isfinite(z).all() and np.isfinite(y).all() and np.isfinite(u).all()):
        msg = 'the records hold NaN or Inf samples'
        raise SysIdError(msg)
    skip = round(skip_s / dt)
    seg = nperseg or 2 ** round(math.log2(max(64, 1.0 / dt)))  # ~1 Hz bins
    if len(z) - skip < 4 * seg:
        msg = (
            f'too short: {len(z) - skip} usable samples, need at least {4 * seg} (4 Welch segments)'
        )
        raise SysIdError(msg)
    g = secondary_path(loop, latency_samples)
    fs = 1.0 / dt
    response = []
    coherences = []
    axes = []
    band: tuple[float, float] = (0.0, 0.0)
    f = np.zeros(0)
    for a in range(2):
        model_y = g.simulate(u[:, a : a + 1])[:, 0]
        r = (y[:, a] - model_y)[skip:]
        za = z[skip:, a]
        f, szr = signal.csd(za, r, fs=fs, nperseg=seg, detrend='constant')
        _, szz = signal.welch(za, fs=fs, nperseg=seg, detrend='constant')
        _, coh = signal.coherence(za, r, fs=fs, nperseg=seg, detrend='constant')
        gl = g.freqresp(f)[:, 0, 0]
        with np.errstate(divide='ignore', invalid='ignore'):
            d = szr / (szz * gl)
        response.append(d)
        coherences.append(coh)
        lo, hi = band_hz if band_hz is not None else (1.0, min(500.0, 0.45 * fs))
        sel = (f >= lo) & (f <= hi) & (coh >= min_coherence) & np.isfinite(d)
        if np.count_nonzero(sel) < 4:
            best = (
                float(np.max(coh[(f >= lo) & (f <= hi)])) if np.any((f >= lo) & (f <= hi)) else 0.0
            )
            msg = (
                f'axis {a}: fewer than 4 frequencies with coherence >= {min_coherence:g} in '
                f'{lo:g}-{hi:g} Hz (best {best:.2f}): no vibration in the record, or the '
                'accelerometer does not see the disturbance'
            )
            raise SysIdError(msg)
        fa = f[sel]
        band = (float(fa[0]), float(fa[-1]))
        axes.append(_fit_axis(fa, d[sel], coh[sel], szz[sel], dt))
    roll = FixedFeedforward().rolloff_hz if rolloff_hz is None else float(rolloff_hz)
    return DisturbancePathFit(
        dt=dt,
        axes=(axes[0], axes[1]),
        band_hz=band,
        f_hz=f,
        response=np.stack(response, axis=1),
        coherence=np.stack(coherences, axis=1),
        samples=len(z) - skip,
        source=source,
        rolloff_hz=roll,
    )


def write_params(
    fit: DisturbancePathFit, path: str | Path, *, node: str = '/fsm/controller'
) -> Path:
    """A ROS parameter file for the controller with the identified `fixed` filter."""
    import yaml

    out = Path(path)
    body: Mapping[str, Any] = {node: {'ros__parameters': fit.params()}}
    header = (
        f'# fsm-sysid --disturbance: fixed feedforward identified from {fit.source}\n'
        f'# band {fit.band_hz[0]:.1f}-{fit.band_hz[1]:.1f} Hz, coherence '
        + ', '.join(f'{a.coherence:.3f}' for a in fit.axes)
        + '\n'
    )
    out.write_text(header + yaml.safe_dump(dict(body), sort_keys=False))
    return out


# -- bags -------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class DisturbanceRecord:
    """Accelerometer, measured angle and applied command paired by header stamp, (n, 2)."""

    dt: float
    accel: FloatArray
    measured: FloatArray
    command: FloatArray
    source: str
    notes: tuple[str, ...] = ()


def read_disturbance_bag(path: str | Path, *, namespace: str = 'fsm') -> DisturbanceRecord:
    """`<ns>/accelerometer`, `<ns>/measured` and `<ns>/command` of a recorded vibration run,
    paired by header stamp (repeated stamps once), the longest stretch without a gap."""
    from fsm_analysis.sysid.bag import _best_stretch, _require, _unique
    from fsm_bag import open_bag, read_accel, read_vector3
    from fsm_msgs_py.topics import ACCELEROMETER, COMMAND, MEASURED, resolve

    ns = '/' + namespace.strip('/')
    t_acc = resolve(ACCELEROMETER.name, ns)
    t_meas = resolve(MEASURED.name, ns)
    t_cmd = resolve(COMMAND.name, ns)
    with open_bag(path) as bag:
        _require(bag, t_acc, 'accelerometer readings')
        _require(bag, t_meas, 'measured angle y')
        _require(bag, t_cmd, 'applied command u')
        acc = read_accel(bag, t_acc)
        meas = read_vector3(bag, t_meas)
        cmd = read_vector3(bag, t_cmd)
        source = f'bag {bag.path}'
    sa, ia = _unique(acc.stamp_ns)
    sm, im = _unique(meas.stamp_ns)
    sc_, ic = _unique(cmd.stamp_ns)
    common = np.intersect1d(np.intersect1d(sa, sm, assume_unique=True), sc_, assume_unique=True)
    if len(common) < 2:
        msg = f'{source}: accelerometer, measured and command share no header stamps'
        raise SysIdError(msg)
    pa = ia[np.searchsorted(sa, common)]
    pm = im[np.searchsorted(sm, common)]
    pc = ic[np.searchsorted(sc_, common)]
    steps = np.diff(common)
    dt_ns = int(np.median(steps))
    link = np.abs(steps - dt_ns) <= dt_ns // 4
    start, stop = _best_stretch(np.ones(len(common), dtype=bool), link)
    notes = []
    if start > 0 or stop < len(common):
        notes.append(
            f'used samples {start}..{stop - 1} of {len(common)} (the longest without a gap)'
        )
    sel = slice(start, stop)
    return DisturbanceRecord(
        dt=dt_ns / 1e9,
        accel=np.ascontiguousarray(acc.linear[pa][sel, :2]),
        measured=np.ascontiguousarray(meas.vector[pm][sel, :2]),
        command=np.ascontiguousarray(cmd.vector[pc][sel, :2]),
        source=source,
        notes=tuple(notes),
    )


def write_disturbance_bag(
    trace: Any, path: str | Path, *, namespace: str = 'fsm', lane: int = 0
) -> Path:
    """measured, command and accelerometer of one lane of an engine trace, as the graph
    records them (stamps = sample times from 0)."""
    from fsm_bag import BagWriter, BagWriterOptions, contract_qos
    from fsm_msgs_py.cdr import encode_accel_stamped, encode_vector3_stamped
    from fsm_msgs_py.topics import ACCELEROMETER, COMMAND, MEASURED, resolve
    from fsm_msgs_py.units import ACTUATOR_FRAME, BASE_FRAME, MIRROR_FRAME

    if trace.accel is None:
        msg = 'the trace has no accelerometer readings (simulate with a base motion)'
        raise SysIdError(msg)
    ns = '/' + namespace.strip('/')
    dt_ns = round(trace.dt * 1e9)
    n = trace.n_samples
    stamps = np.arange(n, dtype=np.int64) * dt_ns
    zeros = np.zeros((n, 1))
    msgs = {
        resolve(MEASURED.name, ns): (
            MEASURED,
            encode_vector3_stamped(
                stamps, np.hstack([trace.measured[:, lane], zeros]), MIRROR_FRAME
            ),
        ),
        resolve(COMMAND.name, ns): (
            COMMAND,
            encode_vector3_stamped(
                stamps, np.hstack([trace.command[:, lane], zeros]), ACTUATOR_FRAME
            ),
        ),
        resolve(ACCELEROMETER.name, ns): (
            ACCELEROMETER,
            encode_accel_stamped(stamps, trace.accel[:, lane], frame_id=BASE_FRAME),
        ),
    }
    out = Path(path)
    options = BagWriterOptions(flush_interval_s=None, fsync=False, flush_thread=False)
    with BagWriter(out, options=options) as bag:
        for topic, (spec, _) in msgs.items():
            bag.add_topic(topic, spec.type, qos=contract_qos(spec.qos))
        for k in range(n):
            for topic, (_, data) in msgs.items():
                bag.write(topic, int(stamps[k]), data[k])
    return out
