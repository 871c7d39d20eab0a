"""Exact discrete model of the simulated mirror, latencies included.

The true plant (model with parameter errors, series resonances, sensor bandwidth) is built as
a continuous state-space system in rad and discretized exactly for inputs held over a control
period (zero-order hold: the DAC's command) -- a matrix exponential, no integration error.
A model delay `delay_s` = m periods + a fraction is exact too: the fraction splits the input
matrix in two (the modified z-transform). The disturbance may also be given at `substeps`
points per period (held over each sub-step), which is exact by superposition.

Command latency, the integer part of the model delay and the measurement latency are delay
lines in the same state vector, so one matrix product advances everything:

    x_{k+1} = A x_k + B [u_k, d_k],   [y_k, theta_k, v_k] = C x_k

y is the sensor reading (bandwidth and latency applied, before noise), theta the true angle
at the sample instant, v the sensor-side velocity (same latency as y).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, signal

from fsm_plant_sim.config import PlantConfig
from fsm_plant_sim.errors import PlantError

FloatArray = NDArray[np.float64]


def true_transfer(config: PlantConfig) -> tuple[FloatArray, FloatArray]:
    """num/den of the true mirror in rad/V (errors and resonances applied; no delay)."""
    num = np.asarray(config.model.num, float) * config.model.unit_rad
    den = np.asarray(config.model.den, float)
    den = den / den[0]
    num = num / config.model.den[0]
    num = num * (1.0 + config.gain_error)
    den = den.copy()
    if len(den) >= 3:
        den[-2] *= 1.0 + config.damping_error
    den[-1] *= 1.0 + config.stiffness_error
    for res in config.resonances:
        wr = 2.0 * math.pi * res.f_hz
        num = np.asarray(np.polymul(num, [wr * wr]), dtype=float)
        den = np.asarray(np.polymul(den, [1.0, 2.0 * res.zeta * wr, wr * wr]), dtype=float)
    return num, den


def _zoh_integrals(A: FloatArray, B: FloatArray, t: float) -> tuple[FloatArray, FloatArray]:
    """(e^{A t}, int_0^t e^{A s} ds B) by one matrix exponential."""
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A * t
    aug[:n, n:] = B * t
    e = linalg.expm(aug)
    return e[:n, :n], e[:n, n:]


@dataclass(frozen=True, kw_only=True)
class LinearPlant:
    """The exact period model: x+ = A x + B [u, d], z = C x (z = y, theta, v)."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    #: Input matrix of a disturbance given per sub-step: column j is sub-step j.
    B_substep: FloatArray
    dt: float
    inputs: tuple[str, ...] = ('u', 'd')
    outputs: tuple[str, ...] = ('y', 'theta', 'v')

    @property
    def n_states(self) -> int:
        """Number of states (mechanics, sensor, delay lines)."""
        return int(self.A.shape[0])

    def frequency_response(self, f_hz: FloatArray, *, inp: str, out: str) -> NDArray[np.complex128]:
        """H(e^{j w dt}) from one input to one output."""
        z = np.exp(2j * math.pi * np.asarray(f_hz, float) * self.dt)
        b = self.B[:, self.inputs.index(inp)]
        c = self.C[self.outputs.index(out)]
        eye = np.eye(self.n_states)
        x = np.linalg.solve(
            z[:, None, None] * eye[None] - self.A[None],
            np.broadcast_to(b, (len(z), len(b)))[..., None],
        )
        return np.asarray(x[..., 0] @ c, dtype=complex)


def linear_plant(config: PlantConfig, dt: float) -> LinearPlant:
    """The exact period model of `config` at control period `dt` (read-only arrays).

    Cached: a study builds the same plants again and again (each mode of a Monte Carlo run,
    each candidate of a tuner), and a model costs several matrix exponentials (~0.8 ms).
    """
    return _linear_plant(config, float(dt))


@functools.lru_cache(maxsize=16384)
def _linear_plant(config: PlantConfig, dt: float) -> LinearPlant:
    model = _build(config, dt)
    for arr in (model.A, model.B, model.C, model.B_substep):
        arr.flags.writeable = False
    return model


def _build(config: PlantConfig, dt: float) -> LinearPlant:
    if not (math.isfinite(dt) and dt > 0):
        msg = f'dt must be > 0 s, got {dt}'
        raise PlantError(msg)
    num, den = true_transfer(config)
    Am, Bm, Cm, Dm = signal.tf2ss(num, den)
    if np.any(Dm != 0):
        msg = 'plant must be strictly proper'
        raise PlantError(msg)
    # The companion form of a plant with a kHz resonance spans ~12 decades; a diagonal
    # similarity (balancing) brings it to a well-conditioned realization of the same system.
    _, (scale, _) = linalg.matrix_balance(Am, permute=False, separate=True)
    Am = Am * (1.0 / scale)[:, None] * scale[None, :]
    Bm = Bm / scale[:, None]
    Cm = Cm * scale[None, :]
    nm = Am.shape[0]
    c_theta = Cm[0]
    c_vel = (Cm @ Am)[0]
    # Sensor bandwidth: first-order low-pass on theta, one more continuous state.
    sensor_bw = config.sensor.bandwidth_hz
    if sensor_bw is not None:
        ws = 2.0 * math.pi * sensor_bw
        Ac = np.zeros((nm + 1, nm + 1))
        Ac[:nm, :nm] = Am
        Ac[nm, :nm] = ws * c_theta
        Ac[nm, nm] = -ws
        Bc = np.vstack([Bm, [[0.0]]])
        c_sensor = np.zeros(nm + 1)
        c_sensor[nm] = 1.0
        c_theta = np.append(c_theta, 0.0)
        c_vel = np.append(c_vel, 0.0)
    else:
        Ac, Bc, c_sensor = Am, Bm, c_theta.copy()
    nc = Ac.shape[0]
    # Model delay = whole periods + a fraction tau_f of a period.
    delay = config.model.delay_s
    m_whole = math.floor(delay / dt + 1e-12)
    tau_f = delay - m_whole * dt
    if tau_f < 1e-12 * dt:
        tau_f = 0.0
    Ad, G0 = _zoh_integrals(Ac, Bc, dt - tau_f)
    if tau_f > 0.0:
        e_f, int_f = _zoh_integrals(Ac, Bc, tau_f)
        G1 = Ad @ int_f  # input of the previous period acts during the first tau_f
        Ad = Ad @ e_f
        G0 = G0.copy()
    else:
        G1 = np.zeros_like(G0)
    Ad_full, Bd_held = _zoh_integrals(Ac, Bc, dt)  # the disturbance is never delayed
    if tau_f == 0.0:
        Ad = Ad_full
    S = int(config.substeps)
    h = dt / S
    Ah, Bh = _zoh_integrals(Ac, Bc, h)
    B_sub = np.hstack([np.linalg.matrix_power(Ah, S - 1 - j) @ Bh for j in range(S)])
    # State layout: [continuous | previous applied command (fraction) | command line | y line | v line]
    n_cmd = int(config.command_latency_samples) + m_whole
    n_frac = 1 if tau_f > 0.0 else 0
    n_meas = int(config.sensor.latency_samples)
    i_frac = nc
    i_cmd = nc + n_frac
    i_y = i_cmd + n_cmd
    i_v = i_y + n_meas
    N = i_v + n_meas
    A = np.zeros((N, N))
    B = np.zeros((N, 2))
    C = np.zeros((3, N))
    A[:nc, :nc] = Ad
    B[:nc, 1] = Bd_held[:, 0]
    # The command applied during this period: the end of the command line, or u_k itself.
    applied_row = np.zeros(N)
    applied_in = 0.0
    if n_cmd:
        applied_row[i_cmd + n_cmd - 1] = 1.0
        B[i_cmd, 0] = 1.0
        for t in range(1, n_cmd):
            A[i_cmd + t, i_cmd + t - 1] = 1.0
    else:
        applied_in = 1.0
    A[:nc] += np.outer(G0[:, 0], applied_row)
    B[:nc, 0] += G0[:, 0] * applied_in
    if n_frac:
        A[:nc, i_frac] += G1[:, 0]
        A[i_frac] += applied_row
        B[i_frac, 0] += applied_in
    for base, c_row, out in ((i_y, c_sensor, 0), (i_v, c_vel, 2)):
        if n_meas:
            A[base, :nc] = c_row
            for t in range(1, n_meas):
                A[base + t, base + t - 1] = 1.0
            C[out, base + n_meas - 1] = 1.0
        else:
            C[out, :nc] = c_row
    C[1, :nc] = c_theta
    B_substep = np.zeros((N, S))
    B_substep[:nc] = B_sub
    return LinearPlant(A=A, B=B, C=C, B_substep=B_substep, dt=dt)
