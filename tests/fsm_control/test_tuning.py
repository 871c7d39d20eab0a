"""The design rules of tuning.py reproduce the defaults of the config dataclasses.

Tolerances:
- The defaults are the rules' results rounded to 4 significant digits (<= 5e-4 relative).
- MIGO maximises i over (p, d) with Nelder-Mead at xatol = 0.01 in log p and log d: p and d are
  resolved to ~1 %, and towards the inside of the admissible region the optimum is flat in them
  (the test shows it: 2 % less p or d costs < 1 % of the attainable i), so p and d are
  compared within 2 %. (Outwards it is not flat: the optimum sits on the constraint that the
  derivative's high-frequency peak alone reaches Ms = 1.4; 2 % more d is infeasible.)
- i is the bisected largest integral gain at (p, d): sharp (32 bisections over 1..1e9; 1 %
  more breaks the bound) and only weakly dependent on the small errors of p and d: 0.2 %.
- The add-on knobs (Q cutoff, K) are bisected to the first crossing of Ms = 2 (30 steps): the
  defaults match to their rounding.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fsm_control import LoopAnalysis, LoopConfig, PidConfig, create
from fsm_control.laws.arc import ArcConfig, arc_model
from fsm_control.laws.dob import DobConfig
from fsm_control.loop_analysis import nominal_plant
from fsm_control.tuning import (
    ADDON_MS,
    PID_MS,
    design_arc,
    design_dob,
    migo_pid,
    peak_sensitivity,
)

LOOP = LoopConfig()
PLANT = nominal_plant(LOOP.model, LOOP.dt)


def i_max(p: float, d: float) -> float:
    """Largest i with Ms <= 1.4 at (p, d), by bisection (as MIGO's inner step)."""
    lo, hi = 1.0, 1e9
    for _ in range(32):
        mid = math.sqrt(lo * hi)
        loop = dataclasses.replace(LOOP, pid=dataclasses.replace(LOOP.pid, p=p, i=mid, d=d))
        lo, hi = (mid, hi) if peak_sensitivity('pid', loop, PLANT) <= PID_MS else (lo, mid)
    return lo


@pytest.mark.slow
def test_migo_reproduces_the_pid_defaults() -> None:
    default = PidConfig()
    designed = migo_pid(LOOP, PLANT)
    assert designed.p == pytest.approx(default.p, rel=0.02)
    assert designed.d == pytest.approx(default.d, rel=0.02)
    assert designed.i == pytest.approx(default.i, rel=0.002)
    # The rounding of the defaults is all that separates them from the rule.
    assert designed.p == pytest.approx(default.p, rel=5e-4)
    assert designed.i == pytest.approx(default.i, rel=5e-4)
    assert designed.d == pytest.approx(default.d, rel=5e-4)
    # Filters and anti-windup are kept from the loop.
    assert (designed.d_cutoff_hz, designed.antiwindup) == (default.d_cutoff_hz, default.antiwindup)
    # The loop it designs is at the robustness bound.
    loop = dataclasses.replace(LOOP, pid=designed)
    assert peak_sensitivity('pid', loop, PLANT) <= PID_MS
    ms = LoopAnalysis.of(create('pid', loop=loop, shape=(1,)), PLANT).margins().ms
    assert PID_MS - 1e-3 < ms < PID_MS + 3e-3  # the rule's grid is coarser than margins()'


def test_migo_optimum_is_flat_inside_and_bounded_by_the_derivative() -> None:
    p, i, d = PidConfig().p, PidConfig().i, PidConfig().d
    best = i_max(p, d)
    assert best == pytest.approx(i, rel=2e-3)
    # Towards the inside of the admissible (p, d) region the optimum is flat: 2 % less p or d
    # costs well under 1 % of the attainable integral gain ...
    for dp, dd in ((0.98, 1.0), (1.0, 0.98), (1.02, 1.0)):
        assert i_max(p * dp, d * dd) == pytest.approx(best, rel=0.01), (dp, dd)
    # ... but it lies on a constraint: 2 % more d and no PID at all reaches Ms <= 1.4 (the
    # derivative's high-frequency peak alone exceeds it). A default rounded up in d would be
    # infeasible; the defaults are rounded to 4 digits, which stays within 3e-4 of Ms = 1.4.
    loop = dataclasses.replace(LOOP, pid=dataclasses.replace(LOOP.pid, i=0.0, d=d * 1.02))
    assert peak_sensitivity('pid', loop, PLANT) > PID_MS
    assert peak_sensitivity('pid', LOOP, PLANT) == pytest.approx(PID_MS, abs=3e-4)
    # And i is sharp: 1 % more breaks the bound.
    loop = dataclasses.replace(LOOP, pid=dataclasses.replace(LOOP.pid, i=best * 1.01))
    assert peak_sensitivity('pid', loop, PLANT) > PID_MS


def test_dob_rule_reproduces_the_q_cutoff() -> None:
    design = design_dob(LOOP, PLANT)
    assert design.knob == 'q_cutoff_hz'
    assert design.value == pytest.approx(DobConfig().q_cutoff_hz, rel=5e-4)
    assert design.config.q_order == DobConfig().q_order
    ms = LoopAnalysis.of(create('dob', loop=LOOP, config=design.config, shape=(1,)), PLANT)
    assert ADDON_MS - 2e-3 < ms.margins().ms < ADDON_MS + 3e-3
    # First crossing: every lower cutoff is admissible, a slightly higher one is not.
    for scale in (0.25, 0.5, 0.9):
        cfg = dataclasses.replace(design.config, q_cutoff_hz=design.value * scale)
        assert peak_sensitivity('dob', LOOP, PLANT, cfg) <= ADDON_MS
    cfg = dataclasses.replace(design.config, q_cutoff_hz=design.value * 1.02)
    assert peak_sensitivity('dob', LOOP, PLANT, cfg) > ADDON_MS


def test_arc_rule_reproduces_k_gamma_and_bounds() -> None:
    design = design_arc(LOOP, PLANT)
    default = ArcConfig()
    jn = arc_model(LOOP, default)[0]
    assert design.knob == 'k'
    assert design.config.k == pytest.approx(default.k, rel=5e-4)
    assert design.config.gamma == pytest.approx(design.config.k**2 / (4 * jn), rel=1e-12)
    assert design.config.gamma == pytest.approx(default.gamma, rel=5e-4)
    assert (design.config.d_min, design.config.d_max) == (default.d_min, default.d_max)
    assert default.d_max == -default.d_min == LOOP.command_limit
    ms = LoopAnalysis.of(create('arc', loop=LOOP, config=design.config, shape=(1,)), PLANT)
    assert ADDON_MS - 2e-3 < ms.margins().ms < ADDON_MS + 3e-3
    for scale in (0.1, 0.5, 0.9):
        k = design.value * scale
        cfg = ArcConfig(k=k, gamma=k * k / (4 * jn))
        assert peak_sensitivity('arc', LOOP, PLANT, cfg) <= ADDON_MS
    k = design.value * 1.02
    assert peak_sensitivity('arc', LOOP, PLANT, ArcConfig(k=k, gamma=k * k / (4 * jn))) > ADDON_MS


def test_peak_sensitivity_of_an_unstable_loop_is_infinite() -> None:
    loop = dataclasses.replace(LOOP, pid=dataclasses.replace(LOOP.pid, p=1e5))
    assert peak_sensitivity('pid', loop, PLANT) == math.inf
    assert not LoopAnalysis.of(create('pid', loop=loop, shape=(1,)), PLANT).stable
    assert np.isfinite(peak_sensitivity('pid', LOOP, PLANT))
