"""Loop analysis of any mode: the linearized discrete loop of a law and a plant.

The plant is a `DiscreteSS` with inputs (u, d) -- command and input-equivalent disturbance,
both in volts -- and outputs (y, theta[, v]): the angle the sensor reports (after measurement
latency, before noise), the true angle at the sample instant, and the sensor-side velocity.
`nominal_plant` builds it from the nominal model; the plant simulator builds the true one.
The law is linearized exactly (`lti.linearize`). The loop is broken at the plant input, so

    L = -(C_y P_yu + C_v P_vu),  S = 1/(1+L),  T = L/(1+L),

and the closed loop (inputs r, d, n; outputs e_meas = r - y - n, e_true = r - theta, u)
gives every transfer the reports need: noise to error is -S (measured) or z^m T (true angle,
m the measurement latency in samples: the same magnitude as T), disturbance to error -P_yd S.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from fsm_control.base import ControlLaw
from fsm_control.errors import ControlError
from fsm_control.lti import DiscreteSS, Margins, linearize, margins
from fsm_control.nominal import NominalModel

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def zoh(A: FloatArray, B: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretization (matrix exponential of the augmented matrix)."""
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    e = linalg.expm(aug * dt)
    return e[:n, :n], e[:n, n:]


def add_latency(
    core: DiscreteSS, *, input_delay: int, output_delay: int, delayed_inputs: tuple[int, ...] = (0,)
) -> DiscreteSS:
    """Delay some inputs by `input_delay` samples and every output by `output_delay` samples.

    Outputs named 'theta' stay undelayed: the true angle is not seen through the sensor.
    """
    A, B, C, D = core.A, core.B, core.C, core.D
    n, m = B.shape
    p = C.shape[0]
    nd_in = input_delay * len(delayed_inputs)
    undelayed_out = [i for i, name in enumerate(core.outputs) if name == 'theta']
    delayed_out = [i for i in range(p) if i not in undelayed_out]
    nd_out = output_delay * len(delayed_out)
    N = n + nd_in + nd_out
    An = np.zeros((N, N))
    Bn = np.zeros((N, m))
    Cn = np.zeros((p, N))
    Dn = np.zeros((p, m))
    An[:n, :n] = A
    # input delay lines: chain per delayed input, the plant sees the last element
    for j, inp in enumerate(delayed_inputs):
        if input_delay == 0:
            continue
        base = n + j * input_delay
        Bn[base, inp] = 1.0
        for t in range(1, input_delay):
            An[base + t, base + t - 1] = 1.0
        An[:n, base + input_delay - 1] += B[:, inp]
    for inp in range(m):
        if inp not in delayed_inputs or input_delay == 0:
            Bn[:n, inp] += B[:, inp]
    # plant output before output delay, as a function of the new state and inputs
    Cp = np.zeros((p, N))
    Cp[:, :n] = C
    Dp = np.zeros((p, m))
    for inp in range(m):
        if inp in delayed_inputs and input_delay > 0:
            Cp[:, n + delayed_inputs.index(inp) * input_delay + input_delay - 1] += D[:, inp]
        else:
            Dp[:, inp] += D[:, inp]
    for i in undelayed_out:
        Cn[i], Dn[i] = Cp[i], Dp[i]
    for j, out in enumerate(delayed_out):
        if output_delay == 0:
            Cn[out], Dn[out] = Cp[out], Dp[out]
            continue
        base = n + nd_in + j * output_delay
        An[base] = Cp[out]
        Bn[base] = Dp[out]
        for t in range(1, output_delay):
            An[base + t, base + t - 1] = 1.0
        Cn[out, base + output_delay - 1] = 1.0
    return DiscreteSS(A=An, B=Bn, C=Cn, D=Dn, dt=core.dt, inputs=core.inputs, outputs=core.outputs)


def nominal_plant(
    model: NominalModel, dt: float, *, measurement_latency: int = 1, command_latency: int = 1
) -> DiscreteSS:
    """ZOH-discretized nominal mirror with latencies: inputs (u, d), outputs (y, theta, v)."""
    k, b1, b0 = model.gain_rad, model.den[1], model.den[2]
    A = np.array([[0.0, 1.0], [-b0, -b1]])
    B = np.array([[0.0, 0.0], [k, k]])  # u and d both enter as input voltage
    Ad, Bd = zoh(A, B, dt)
    C = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    core = DiscreteSS(
        A=Ad, B=Bd, C=C, D=np.zeros((3, 2)), dt=dt, inputs=('u', 'd'), outputs=('y', 'theta', 'v')
    )
    return add_latency(core, input_delay=command_latency, output_delay=measurement_latency)


@dataclass(frozen=True)
class LoopAnalysis:
    """Linearized discrete loop of a law on a plant."""

    law: DiscreteSS
    plant: DiscreteSS

    @classmethod
    def of(cls, law: ControlLaw, plant: DiscreteSS) -> LoopAnalysis:
        """Linearize `law` and pair it with `plant`."""
        if abs(law.dt - plant.dt) > 1e-12 * law.dt:
            msg = f'law dt {law.dt} differs from plant dt {plant.dt}'
            raise ControlError(msg)
        return cls(linearize(law), plant)

    @cached_property
    def closed(self) -> DiscreteSS:
        """Closed loop: inputs (r, d, n), outputs (e_meas, e_true, u)."""
        P, K = self.plant, self.law
        iu, idist = P.index('u', output=False), P.index('d', output=False)
        iy, ith = P.index('y', output=True), P.index('theta', output=True)
        if np.any(P.D[:, iu] != 0.0):
            msg = 'plant has direct feedthrough from u: the loop would be algebraic'
            raise ControlError(msg)
        uses_v = 'v' in K.inputs
        n_p, n_k = P.n_states, K.n_states
        # law input w = Sel @ plant_output + E @ [r, d, n]
        law_in = len(K.inputs)
        sel = np.zeros((law_in, P.C.shape[0]))
        sel[K.index('y', output=False), iy] = 1.0
        if uses_v:
            sel[K.index('v', output=False), P.index('v', output=True)] = 1.0
        ext = np.zeros((law_in, 3))
        ext[K.index('r', output=False), 0] = 1.0
        ext[K.index('y', output=False), 2] = 1.0  # noise adds to the measurement
        Cw = sel @ P.C  # law input from plant state
        Dw = sel @ P.D[:, [idist]] @ np.array([[0.0, 1.0, 0.0]]) + ext  # from (r, d, n)
        # u = Ck xk + Dk (Cw xp + Dw ext)
        Cu = np.hstack([K.D @ Cw, K.C])
        Du = K.D @ Dw
        Bu = P.B[:, [iu]]
        Bd = P.B[:, [idist]] @ np.array([[0.0, 1.0, 0.0]])
        A = np.zeros((n_p + n_k, n_p + n_k))
        A[:n_p, :n_p] = P.A
        A[:n_p] += Bu @ Cu
        A[n_p:, :n_p] = K.B @ Cw
        A[n_p:, n_p:] = K.A
        B = np.vstack([Bu @ Du + Bd, K.B @ Dw])
        # outputs
        Cy = np.hstack([P.C[[iy]], np.zeros((1, n_k))])
        Cth = np.hstack([P.C[[ith]], np.zeros((1, n_k))])
        Dy = P.D[[iy]][:, [idist]] @ np.array([[0.0, 1.0, 0.0]])
        Dth = P.D[[ith]][:, [idist]] @ np.array([[0.0, 1.0, 0.0]])
        C = np.vstack([-Cy, -Cth, Cu])
        D = np.vstack([np.array([[1.0, 0.0, -1.0]]) - Dy, np.array([[1.0, 0.0, 0.0]]) - Dth, Du])
        return DiscreteSS(
            A=A, B=B, C=C, D=D, dt=P.dt, inputs=('r', 'd', 'n'), outputs=('e_meas', 'e_true', 'u')
        )

    @property
    def stable(self) -> bool:
        """Closed-loop poles inside the unit circle."""
        return self.closed.is_stable()

    def loop_gain(self, f_hz: ArrayLike) -> ComplexArray:
        """L(f), loop broken at the plant input."""
        P, K = self.plant, self.law
        hp = P.freqresp(f_hz)
        hk = K.freqresp(f_hz)
        iu = P.index('u', output=False)
        L = hk[:, 0, K.index('y', output=False)] * hp[:, P.index('y', output=True), iu]
        if 'v' in K.inputs:
            L = L + hk[:, 0, K.index('v', output=False)] * hp[:, P.index('v', output=True), iu]
        return np.asarray(-L, dtype=complex)

    def sensitivity(self, f_hz: ArrayLike) -> ComplexArray:
        """S = 1/(1+L)."""
        return np.asarray(1.0 / (1.0 + self.loop_gain(f_hz)), dtype=complex)

    def complementary(self, f_hz: ArrayLike) -> ComplexArray:
        """T = L/(1+L)."""
        L = self.loop_gain(f_hz)
        return np.asarray(L / (1.0 + L), dtype=complex)

    def transfer(self, f_hz: ArrayLike, *, inp: str, out: str) -> ComplexArray:
        """Closed-loop frequency response from input (r, d, n) to output (e_meas, e_true, u)."""
        h = self.closed.freqresp(f_hz)
        c = self.closed
        return np.asarray(h[:, c.index(out, output=True), c.index(inp, output=False)])

    def noise_to_error(self, f_hz: ArrayLike, *, measured: bool = True) -> ComplexArray:
        """Sensor noise -> error (measured error: -S; true error: T)."""
        return self.transfer(f_hz, inp='n', out='e_meas' if measured else 'e_true')

    def disturbance_to_error(self, f_hz: ArrayLike, *, measured: bool = True) -> ComplexArray:
        """Input-equivalent disturbance [V] -> error [rad]."""
        return self.transfer(f_hz, inp='d', out='e_meas' if measured else 'e_true')

    def margins(self) -> Margins:
        """Gain / phase margins and peak sensitivity."""
        return margins(self.loop_gain, self.plant.dt)

    def error_rms(
        self,
        f_hz: FloatArray,
        *,
        disturbance_psd: FloatArray | None = None,
        noise_psd: FloatArray | float | None = None,
        measured: bool = True,
    ) -> float:
        """RMS error predicted from one-sided input PSDs (V^2/Hz and rad^2/Hz) on grid f_hz."""
        total = np.zeros_like(f_hz)
        if disturbance_psd is not None:
            total = (
                total
                + np.abs(self.disturbance_to_error(f_hz, measured=measured)) ** 2 * disturbance_psd
            )
        if noise_psd is not None:
            total = total + np.abs(self.noise_to_error(f_hz, measured=measured)) ** 2 * noise_psd
        return math.sqrt(float(np.trapezoid(total, f_hz)))
