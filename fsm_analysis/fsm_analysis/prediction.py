"""Frequency-domain predictions of the error, and the two calibrations of the protocol.

The engine's loop is linear wherever nothing saturates, so its error spectrum follows from
the input spectra through the exact discrete closed loop (`fsm_control.LoopAnalysis` on the
plant simulator's exact period model):

    S_e(f) = |H_de(f)|^2 S_d(f) + |H_ne(f)|^2 S_n(f)

with S_d the input-equivalent disturbance (coupling^2 * mount^2 * table profile) and S_n the
sensor noise. The replication protocol calibrates two knobs with it, each from a PID figure
of the paper: the noise level (PID static RMS) and the coupling (PID vibration RMS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from fsm_analysis.errors import ScenarioError
from fsm_analysis.scenario import Scenario
from fsm_control import DiscreteSS, LoopAnalysis, create
from fsm_plant_sim import PlantConfig, linear_plant
from fsm_vibration import VibrationConfig
from fsm_vibration.profiles import G0

FloatArray = NDArray[np.float64]


def plant_ss(plant: PlantConfig, dt: float) -> DiscreteSS:
    """The plant simulator's exact period model as a `DiscreteSS` (inputs u, d)."""
    lp = linear_plant(plant, dt)
    return DiscreteSS(
        A=lp.A, B=lp.B, C=lp.C, D=np.zeros((3, 2)), dt=dt, inputs=lp.inputs, outputs=lp.outputs
    )


def loop_analysis(scenario: Scenario, mode: str) -> LoopAnalysis:
    """Linearized loop of `mode` (its section from the scenario) on the scenario's true plant."""
    ctl = scenario.controller
    law = create(mode, loop=ctl.loop, config=ctl.section(mode), shape=(1,))
    return LoopAnalysis.of(law, plant_ss(scenario.plant, scenario.dt))


def frequency_grid(dt: float) -> FloatArray:
    """Dense where the mount resonance and the loop live, coarser above."""
    # 0.05 Hz steps resolve the mount resonance (half-power width 2 zeta f_n ~ 2 Hz) with
    # ~40 points; the trapezoid error is then far below the statistical scatter of a run.
    nyq = 0.5 / dt
    edge = min(300.0, nyq)
    lo = np.linspace(0.0, edge, int(edge / 0.05) + 1)
    hi = np.linspace(edge, nyq, max(2, int(nyq - edge) + 1))[1:]
    return np.concatenate([lo, hi])


def mirror_accel_psd(vibration: VibrationConfig, f_hz: FloatArray) -> FloatArray:
    """One-sided PSD of the mirror-base acceleration [(m/s^2)^2/Hz] (tones excluded)."""
    profile = vibration.resolved_profile()
    if vibration.rms_g is not None:
        profile = profile.scaled_to(vibration.rms_g)
    psd = np.asarray(profile.psd(f_hz), dtype=float) * G0**2
    if vibration.mount is not None:
        psd = psd * np.abs(vibration.mount.transmissibility(f_hz)) ** 2
    return np.asarray(psd, dtype=float)


def noise_variance_gain(
    an: LoopAnalysis, *, measured: bool = True, method: str | None = None
) -> float:
    """||n -> e||_2^2 of the closed loop (exact, discrete Lyapunov equation).

    `method` ('direct' or 'bilinear') overrides the default choice: 'bilinear' is O(n^3)
    and agrees within ~1e-7 away from poles at z = -1 (what an optimiser's inner loop needs).
    """
    cl = an.closed
    j = cl.index('n', output=False)
    i = cl.index('e_meas' if measured else 'e_true', output=True)
    # Law states (volts) and plant states (rad) differ by many decades: balance first (a
    # diagonal similarity leaves the H2 norm unchanged and conditions the equation).
    a, (scale, _) = linalg.matrix_balance(cl.A, permute=False, separate=True)
    b = cl.B[:, [j]] / scale[:, None]
    c = cl.C[[i]] * scale[None, :]
    d = float(cl.D[i, j])
    # 'direct' (Kronecker) is exact for these small loops and, unlike 'bilinear', has no
    # trouble with poles at z = -1.
    if method is None:
        method = 'direct' if cl.n_states <= 60 else 'bilinear'
    p = linalg.solve_discrete_lyapunov(a, b @ b.T, method=method)
    return float((c @ p @ c.T)[0, 0] + d * d)


@dataclass(frozen=True, kw_only=True)
class Prediction:
    """Predicted RMS error [rad] of one mode on one scenario."""

    mode: str
    noise_rms: float
    disturbance_rms: float

    @property
    def rms(self) -> float:
        """Total (noise and disturbance are independent)."""
        return math.hypot(self.noise_rms, self.disturbance_rms)


def _noise_variance(scenario: Scenario, an: LoopAnalysis, *, measured: bool) -> float:
    sensor = scenario.plant.sensor
    if sensor.noise_color_hz is None:
        return sensor.noise_rms**2 * noise_variance_gain(an, measured=measured)
    f = frequency_grid(scenario.dt)
    a = math.exp(-2.0 * math.pi * sensor.noise_color_hz * scenario.dt)
    z = np.exp(2j * math.pi * f * scenario.dt)
    # AR(1) with unit variance: PSD = 2 dt (1 - a^2) / |1 - a z^-1|^2 (one-sided)
    sn = 2.0 * scenario.dt * (1 - a * a) / np.abs(1 - a / z) ** 2 * sensor.noise_rms**2
    h = an.noise_to_error(f, measured=measured)
    return float(np.trapezoid(np.abs(h) ** 2 * sn, f))


def predict(scenario: Scenario, mode: str, *, measured: bool = True) -> Prediction:
    """RMS error of `mode` on `scenario` from the closed-loop frequency responses."""
    an = loop_analysis(scenario, mode)
    if not an.stable:
        msg = f'{scenario.name}: the {mode} loop is unstable on this plant'
        raise ScenarioError(msg)
    noise_var = _noise_variance(scenario, an, measured=measured)
    dist_var = 0.0
    if scenario.condition == 'vibration' and scenario.vibration is not None:
        f = frequency_grid(scenario.dt)
        h = an.disturbance_to_error(f, measured=measured)
        sa = mirror_accel_psd(scenario.vibration, f)
        k = np.asarray(scenario.plant.coupling)
        # axes share the physics; the mean square over axes uses each axis' coupling
        dist_var = float(np.mean(k**2)) * float(np.trapezoid(np.abs(h) ** 2 * sa, f))
        for tone in scenario.vibration.tones:
            amp = tone.amplitude_g * G0
            if scenario.vibration.mount is not None:
                amp *= abs(complex(scenario.vibration.mount.transmissibility(tone.frequency_hz)))
            gain = abs(
                complex(
                    an.disturbance_to_error(np.array([tone.frequency_hz]), measured=measured)[0]
                )
            )
            dist_var += float(np.mean(k**2)) * 0.5 * (amp * gain) ** 2
    return Prediction(
        mode=mode, noise_rms=math.sqrt(noise_var), disturbance_rms=math.sqrt(dist_var)
    )


@dataclass(frozen=True, kw_only=True)
class Calibration:
    """The two calibrated knobs and the figures they were fixed by."""

    noise_rms: float
    coupling: float
    static_target_rms: float
    vibration_target_rms: float


def calibrate(
    vibration_scenario: Scenario, *, static_rms: float, vibration_rms: float, mode: str = 'pid'
) -> Calibration:
    """Noise level from `static_rms` [rad], then coupling from `vibration_rms` [rad] (PID)."""
    sc = vibration_scenario
    if sc.vibration is None:
        msg = 'calibration needs a vibration scenario'
        raise ScenarioError(msg)
    unit_noise = replace(sc.plant, sensor=replace(sc.plant.sensor, noise_rms=1.0))
    an = loop_analysis(sc.with_(plant=unit_noise), mode)
    sigma = static_rms / math.sqrt(_noise_variance(sc.with_(plant=unit_noise), an, measured=True))
    unit = replace(sc.plant, coupling=(1.0, 1.0), sensor=replace(sc.plant.sensor, noise_rms=sigma))
    pred = predict(sc.with_(plant=unit), mode)
    remaining = vibration_rms**2 - pred.noise_rms**2
    if remaining <= 0:
        msg = 'the noise alone exceeds the vibration target'
        raise ScenarioError(msg)
    return Calibration(
        noise_rms=sigma,
        coupling=math.sqrt(remaining) / pred.disturbance_rms,
        static_target_rms=static_rms,
        vibration_target_rms=vibration_rms,
    )
