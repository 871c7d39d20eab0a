"""The replication report: each claim of the paper, the model's figure, and why it differs.

Claims come from the paper (Tables 2 and 3, section 5.2) and the issue's acceptance list.
Where the model does not reach a published figure, a diagnostic searches the same design
family (ARC's K with Gamma = K^2/(4 Jn); DOB's Q cutoff) for the setting that would reach
it, and states the robustness that setting would cost. Nothing is tuned to match.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fsm_analysis import paper
from fsm_analysis.experiment import ExperimentResult
from fsm_analysis.prediction import loop_analysis, predict
from fsm_analysis.scenario import Scenario


@dataclass(frozen=True, kw_only=True)
class Finding:
    """One claim checked against the model."""

    claim: str
    paper: str
    model: str
    reached: bool
    reason: str = ''

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return dataclasses.asdict(self)


def _scenario(result: ExperimentResult, condition: str) -> Scenario | None:
    for sc in result.scenarios:
        if sc.condition == condition:
            return sc
    return None


def _rms(result: ExperimentResult, condition: str, mode: str) -> float:
    return result.case(condition, mode).metrics.rms


def _addon_family(sc: Scenario, mode: str, scale: float) -> Scenario:
    """The scenario with the add-on's knob scaled along its design family."""
    ctl = sc.controller
    if mode == 'arc':
        arc = ctl.section('arc')
        from fsm_control.laws.arc import arc_model

        jn = arc_model(ctl.loop, arc)[0]
        k = arc.k * scale
        new = ctl.with_updates({'arc.k': k, 'arc.gamma': k * k / (4.0 * jn)})
    else:
        dob = ctl.section('dob')
        nyq = 0.5 / ctl.loop.dt
        new = ctl.with_updates({'dob.q_cutoff_hz': min(dob.q_cutoff_hz * scale, 0.95 * nyq)})
    return sc.with_(controller=new)


def _search(
    sc: Scenario, mode: str, want: Any, scales: np.ndarray
) -> tuple[float, float, float] | None:
    """First scale (along the family) whose predicted RMS satisfies `want`; (scale, rms, Ms)."""
    for s in scales:
        cand = _addon_family(sc, mode, float(s))
        an = loop_analysis(cand, mode)
        if not an.stable:
            continue
        rms = predict(cand, mode).rms
        if want(rms):
            return float(s), rms, an.margins().ms
    return None


def findings(result: ExperimentResult, *, diagnose: bool = True) -> list[Finding]:
    """Check every claim; with `diagnose`, explain the ones the model does not reach."""
    out: list[Finding] = []
    have = {(c.condition, c.mode) for c in result.cases}
    vib = _scenario(result, 'vibration')
    sta = _scenario(result, 'static')
    if all(('vibration', m) in have for m in paper.MODES):
        pid, dob, arc = (_rms(result, 'vibration', m) for m in paper.MODES)
        target = paper.TABLES['vibration']['pid']['rms']
        out.append(
            Finding(
                claim='PID vibration RMS within 10 % of the paper (calibrated knob)',
                paper=f'{target:.2f} urad',
                model=f'{pid:.2f} urad',
                reached=abs(pid / target - 1) <= 0.10,
                reason=''
                if abs(pid / target - 1) <= 0.10
                else 'calibration drifted: re-run fsm-experiment calibrate',
            )
        )
        for name, value, claimed in (
            ('PID/ARC', pid / arc, paper.CLAIMED_PID_OVER_ARC),
            ('DOB/ARC', dob / arc, paper.CLAIMED_DOB_OVER_ARC),
        ):
            ok = value >= 0.9 * claimed
            reason = ''
            if not ok:
                reason = (
                    f'Under the stated rule both add-ons stop where the whole loop reaches Ms = 2 '
                    f'(2 samples of latency at {1 / result.cases[0].dt:.0f} Hz); the model predicts '
                    f'{name} = {value:.2f}.'
                )
                if diagnose and vib is not None and name == 'PID/ARC':
                    hit = _search(
                        vib,
                        'arc',
                        lambda r, t=claimed: pid / (r * 1e6) >= 0.9 * t,
                        np.geomspace(1.05, 60.0, 24),
                    )
                    if hit:
                        reason += (
                            f' Reaching {0.9 * claimed:.2f} along the same ARC family needs K x{hit[0]:.1f}, '
                            f'where the loop has Ms = {hit[2]:.1f} (gain margin '
                            f'{20 * math.log10(hit[2] / (hit[2] - 1)):.1f} dB at best): far outside the '
                            'robustness a flight controller is designed for.'
                        )
                    else:
                        reason += ' No stable K of the same ARC family (up to 60x) reaches it.'
                if name == 'DOB/ARC':
                    reason += (
                        " The paper's DOB was also degraded by what this nominal-model scenario "
                        'does not contain: its static error is 20x PID (a lightly damped mode '
                        'near 200 Hz or model error, section 3.2); see the model-error scenario.'
                    )
            out.append(
                Finding(
                    claim=f'{name} vibration RMS ratio >= 90 % of the paper',
                    # the abstract's figure; Table 3's own RMS give 4.83 and 2.53
                    paper=f'{claimed:.2f} (abstract)',
                    model=f'{value:.2f}',
                    reached=ok,
                    reason=reason,
                )
            )
        peak = result.case('vibration', 'pid').spectrum.peak_frequency(f_min=2.0, f_max=500.0)
        out.append(
            Finding(
                claim='PID vibration error spectrum peaks near 20 Hz',
                paper=f'{paper.PID_VIBRATION_PEAK_HZ:.0f} Hz',
                model=f'{peak:.1f} Hz',
                reached=abs(peak - paper.PID_VIBRATION_PEAK_HZ) <= 5.0,
            )
        )
    if all(('static', m) in have for m in paper.MODES):
        pid, dob, arc = (_rms(result, 'static', m) for m in paper.MODES)
        out.append(
            Finding(
                claim='Static: ARC within 2x of PID',
                paper=f'{paper.TABLES["static"]["arc"]["rms"] / paper.TABLES["static"]["pid"]["rms"]:.2f}x',
                model=f'{arc / pid:.2f}x',
                reached=arc / pid <= 2.0,
            )
        )
        out.append(
            Finding(
                claim='Static: DOB above PID (noise amplification)',
                paper=f'{paper.TABLES["static"]["dob"]["rms"] / paper.TABLES["static"]["pid"]["rms"]:.1f}x',
                model=f'{dob / pid:.2f}x',
                reached=dob > pid,
            )
        )
        if sta is not None:
            f = np.linspace(20.0, 0.5 / sta.dt, 4000)
            s_dob = np.abs(loop_analysis(sta, 'dob').noise_to_error(f))
            s_pid = np.abs(loop_analysis(sta, 'pid').noise_to_error(f))
            f_peak = float(f[int(np.argmax(s_dob / s_pid))])
            out.append(
                Finding(
                    claim='DOB noise amplification peaks near 200 Hz',
                    paper=f'{paper.DOB_NOISE_PEAK_HZ:.0f} Hz (5.2x)',
                    model=f'{f_peak:.0f} Hz ({float(np.max(s_dob / s_pid)):.2f}x, exact loop)',
                    reached=abs(f_peak - paper.DOB_NOISE_PEAK_HZ) <= 50.0,
                )
            )
            target = paper.TABLES['static']['dob']['rms']
            if dob < 0.9 * target:
                reason = (
                    f'With the exact nominal model and Ms <= 2 the DOB raises the static error only '
                    f'{dob / pid:.2f}x. '
                )
                if diagnose:
                    hit = _search(
                        sta, 'dob', lambda r: r * 1e6 >= 0.9 * target, np.geomspace(1.05, 16.0, 24)
                    )
                    if hit:
                        reason += (
                            f'{0.9 * target:.1f} urad needs the Q cutoff x{hit[0]:.1f} '
                            f'({hit[0] * sta.controller.section("dob").q_cutoff_hz:.0f} Hz), where the loop '
                            f"has Ms = {hit[2]:.1f}: the paper's DOB loop must have been close to instability."
                        )
                    else:
                        reason += 'No stable Q cutoff of the same family reaches it.'
                out.append(
                    Finding(
                        claim='Static DOB RMS as published',
                        paper=f'{target:.2f} urad',
                        model=f'{dob:.2f} urad',
                        reached=False,
                        reason=reason,
                    )
                )
            pid_case = result.case('static', 'pid').metrics
            g_mean = pid_case.mean / pid_case.rms
            p_mean = paper.TABLES['static']['pid']['mean'] / paper.TABLES['static']['pid']['rms']
            out.append(
                Finding(
                    claim='Static MEAN/RMS shape of the error',
                    paper=f'{p_mean:.2f}',
                    model=f'{g_mean:.2f}',
                    reached=abs(g_mean - p_mean) <= 0.1,
                    reason=''
                    if abs(g_mean - p_mean) <= 0.1
                    else (
                        "The model's sensor noise is white Gaussian (MEAN/RMS = sqrt(2/pi) = 0.80); the "
                        "paper's static records have MEAN/RMS = 0.59 and MAX/RMS = 4.8, i.e. heavier tails "
                        '(drift, quantization or bursts). Only the RMS is calibrated, so MEAN and MAX of the '
                        'static table are predictions of a Gaussian sensor.'
                    ),
                )
            )
    return out
