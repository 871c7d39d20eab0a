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
designed on it: alpha for a target damping ratio (`fsm_control.nominal.alpha_for_damping`).

No rclpy here. One module per step: `frf` (1), `fit` (2, 3) on the exact discrete model of
`discrete`, `feedback` (eq. 2 and the margins), `pipeline` (`identify`), `simulate` (a sweep on
the simulator), `export` (parameter file, JSON); `bag` reads and writes sweep bags, `figures`
draws them. Records and results are in `data`.
"""

from __future__ import annotations

from fsm_analysis.sysid.data import (
    DEFAULT_LATENCY_SAMPLES,
    MODEL_UNIT_RAD,
    FeedbackDesign,
    FrequencyResponse,
    IdentifiedModel,
    ModelFit,
    SweepRecord,
    SysIdOptions,
    SysIdResult,
)
from fsm_analysis.sysid.discrete import (
    discrete_response,
    discrete_transfer,
    simulate_output,
    step_response,
)
from fsm_analysis.sysid.export import model_params, params_yaml, relative_errors, result_dict
from fsm_analysis.sysid.feedback import compensated_response, design_feedback, loop_margins
from fsm_analysis.sysid.fit import fit_frequency_response, levy_sk, refine_time_domain, time_error
from fsm_analysis.sysid.frf import estimate_frf, excited_band
from fsm_analysis.sysid.pipeline import identify
from fsm_analysis.sysid.simulate import (
    SimulatedSweep,
    record_from_trace,
    simulate_sweep,
    truth_model,
)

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
