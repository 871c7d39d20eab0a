"""How the predicted comparison depends on the design rules (not a fit: a map of them).

For each latency (samples of measurement + computation) and add-on robustness bound, the
gains are re-derived by the same rules as the paper scenario (MIGO PID at Ms <= 1.4, add-ons
to the first crossing of the bound), the noise and coupling are re-calibrated to the two PID
figures, and the DOB and ARC errors are predicted in the frequency domain.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from fsm_analysis import paper
from fsm_analysis.prediction import calibrate, plant_ss, predict
from fsm_analysis.scenario import Scenario, load_scenario
from fsm_control import tuning


@dataclass(frozen=True, kw_only=True)
class SensitivityRow:
    """Predicted RMS [urad] for one rule setting."""

    latency_samples: int
    addon_ms: float
    q_cutoff_hz: float
    arc_k: float
    vibration: dict[str, float]
    static: dict[str, float]

    @property
    def pid_over_arc(self) -> float:
        """Vibration RMS ratio PID/ARC."""
        return self.vibration['pid'] / self.vibration['arc']

    @property
    def dob_over_arc(self) -> float:
        """Vibration RMS ratio DOB/ARC."""
        return self.vibration['dob'] / self.vibration['arc']


def _with_latency(sc: Scenario, latency: int) -> Scenario:
    meas = 1 if latency >= 1 else 0
    plant = dataclasses.replace(
        sc.plant,
        sensor=dataclasses.replace(sc.plant.sensor, latency_samples=meas),
        command_latency_samples=latency - meas,
    )
    return sc.with_(plant=plant)


def row(base: Scenario, *, latency: int, addon_ms: float) -> SensitivityRow:
    """Design, calibrate and predict one setting."""
    sc = _with_latency(base, latency)
    loop = sc.controller.loop
    plant = plant_ss(sc.plant, sc.dt)
    pid = tuning.migo_pid(loop, plant)
    loop = dataclasses.replace(loop, pid=pid)
    dob = tuning.design_dob(loop, plant, ms=addon_ms, latency_samples=latency)
    arc = tuning.design_arc(loop, plant, ms=addon_ms)
    ctl = dataclasses.replace(
        sc.controller,
        loop=loop,
        sections={**sc.controller.sections, 'dob': dob.config, 'arc': arc.config},
    )
    sc = sc.with_(controller=ctl)
    cal = calibrate(
        sc,
        static_rms=paper.TABLES['static']['pid']['rms'] * 1e-6,
        vibration_rms=paper.TABLES['vibration']['pid']['rms'] * 1e-6,
    )
    p = dataclasses.replace(
        sc.plant,
        coupling=(cal.coupling, cal.coupling),
        sensor=dataclasses.replace(sc.plant.sensor, noise_rms=cal.noise_rms),
    )
    vib = sc.with_(plant=p)
    sta = vib.with_(condition='static', vibration=None)
    return SensitivityRow(
        latency_samples=latency,
        addon_ms=addon_ms,
        q_cutoff_hz=dob.value,
        arc_k=arc.value,
        vibration={m: predict(vib, m).rms * 1e6 for m in paper.MODES},
        static={m: predict(sta, m).rms * 1e6 for m in paper.MODES},
    )


def study(
    *,
    latencies: Sequence[int] = (1, 2, 3),
    addon_ms: Sequence[float] = (1.6, 2.0, 2.5),
    progress: Callable[[str], None] | None = None,
) -> list[SensitivityRow]:
    """Every combination, on the paper-vibration scenario."""
    base = load_scenario('paper-vibration')
    rows = []
    for lat in latencies:
        for ms in addon_ms:
            r = row(base, latency=lat, addon_ms=ms)
            rows.append(r)
            if progress:
                progress(
                    f'latency {lat}, Ms {ms:g}: PID/ARC {r.pid_over_arc:.2f}, DOB/ARC {r.dob_over_arc:.2f}'
                )
    return rows
