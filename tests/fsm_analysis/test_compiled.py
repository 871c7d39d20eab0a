"""The engine's compiled path (numba) against the numpy path: the same run within 1e-12 rad."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fsm_analysis import compiled
from fsm_analysis import montecarlo as mc
from fsm_analysis.engine import base_motion, simulate
from fsm_analysis.errors import ScenarioError
from fsm_analysis.scenario import load_scenario
from fsm_control.base import MEASUREMENT_LIMIT
from fsm_plant_sim import Resonance

pytestmark = pytest.mark.skipif(not compiled.available(), reason='numba is not installed')

SC = load_scenario('paper-vibration')
N = 2500  # three kernel blocks (the last one partial)
TOL = 1e-12  # rad, V: the bound


def _both(controller, plant, *, lanes=4, lane_plants=None, reference=None, scale=0.05):
    d = np.random.default_rng(7).normal(0.0, scale, (N, lanes, 2))
    kw = {
        'controller': controller,
        'plant': plant,
        'n_steps': N,
        'seeds': tuple(range(3, 3 + lanes)),
        'disturbance': d,
        'reference': reference,
        'lane_plants': lane_plants,
    }
    return simulate(**kw, compiled=True), simulate(**kw, compiled=False)


def _assert_same(fast, slow) -> None:
    for name in ('measured', 'theta', 'command', 'estimate'):
        a, b = getattr(fast, name), getattr(slow, name)
        assert np.all(np.isfinite(a)), name
        diff = float(np.max(np.abs(a - b)))
        assert diff <= TOL, f'{name} differs by {diff:.3g}'
    assert np.array_equal(fast.mode_ids, slow.mode_ids)
    # the run did something: errors of the size of the paper's (urad), not zeros
    assert float(np.std(slow.measured)) > 1e-7


@pytest.mark.parametrize(
    ('mode', 'updates'),
    [
        ('pid', {}),
        ('pid', {'pid.antiwindup': 'conditional_integration', 'pid.d_source': 'velocity'}),
        ('pid', {'pid.antiwindup': 'none', 'pid.i_clamp': 0.5, 'pid.output_clamp': 2.0}),
        ('dob', {}),
        ('dob', {'dob.latency_samples': 0, 'dob.q_type': 'butterworth', 'dob.q_order': 3}),
        ('arc', {}),
        ('arc', {'pid.antiwindup': 'none', 'arc.model': 'raw'}),
    ],
    ids=['pid', 'pid-conditional-dvel', 'pid-clamps', 'dob', 'dob-lat0-butter3', 'arc', 'arc-raw'],
)
def test_each_law_equals_the_numpy_path(mode: str, updates: dict) -> None:
    ctl = SC.controller.with_updates({'mode': mode, **updates})
    # a disturbance large enough to saturate the command now and then (anti-windup acts)
    fast, slow = _both(ctl, SC.plant, scale=12.0)
    assert np.any(np.abs(slow.command) >= SC.plant.command_limit * (1 - 1e-12))
    _assert_same(fast, slow)


def test_per_lane_plants_with_colored_noise_quantization_and_latency() -> None:
    base = replace(
        SC.plant,
        sensor=replace(SC.plant.sensor, noise_color_hz=300.0, quantization=2e-7),
    )
    lanes = [
        replace(base, gain_error=0.2, command_latency_samples=2),
        replace(base, damping_error=-0.3, resonances=(Resonance(f_hz=900.0, zeta=0.03),)),
        replace(base, stiffness_error=0.1, sensor=replace(base.sensor, noise_rms=4e-6)),
        base,
    ]
    fast, slow = _both(SC.controller.with_updates({'mode': 'arc'}), base, lane_plants=lanes)
    _assert_same(fast, slow)


def test_rejected_references_hold_the_output_as_the_numpy_law_does() -> None:
    ref = np.zeros((N, 4, 2))
    ref[100:110, 1, 0] = np.nan
    ref[500:520, 2, 1] = 2.0 * MEASUREMENT_LIMIT
    ref[900:, 3] = 1e-4  # a valid step
    fast, slow = _both(SC.controller.with_updates({'mode': 'dob'}), SC.plant, reference=ref)
    _assert_same(fast, slow)
    held = slow.command[100:110, 1, 0]
    assert np.all(held == held[0])


def test_what_the_kernel_does_not_cover_runs_numpy_or_says_why() -> None:
    ff = SC.controller.with_updates({'mode': 'pid', 'feedforward.mode': 'fixed'})
    base = base_motion(SC.vibration, dt=SC.dt, n_steps=200, seeds=(0,))
    with pytest.raises(ScenarioError, match='compiled engine cannot run this: a feedforward'):
        simulate(controller=ff, plant=SC.plant, n_steps=200, seeds=(0,), base=base, compiled=True)
    # by default it simply takes the numpy path
    tr = simulate(controller=ff, plant=SC.plant, n_steps=200, seeds=(0,), base=base)
    assert tr.n_samples == 200
    with pytest.raises(ScenarioError, match='schedule'):
        simulate(
            controller=SC.controller,
            plant=SC.plant,
            n_steps=200,
            seeds=(0,),
            schedule=[(100, 'arc')],
            compiled=True,
        )


def test_a_monte_carlo_chunk_is_the_same_on_both_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    settings = mc.Settings(variants=6, duration_s=0.3, margins=False, chunk=6)
    fast = mc.run_montecarlo(settings)
    monkeypatch.setenv('FSM_ENGINE', 'numpy')
    slow = mc.run_montecarlo(settings)
    for m in settings.modes:
        a, b = fast.mode(m), slow.mode(m)
        assert np.array_equal(a.stable, b.stable)
        np.testing.assert_allclose(a.rms, b.rms, rtol=1e-9)


_CACHE_PROBE = """
import json, fsm_control
from fsm_analysis import _kernel
from fsm_analysis.engine import simulate
from fsm_control import ControllerConfig
from fsm_plant_sim import PlantConfig
simulate(controller=ControllerConfig(), plant=PlantConfig(), n_steps=16, seeds=(0,), compiled=True)
stats = _kernel.run_block.stats
print(json.dumps({'law': fsm_control.__file__, 'hits': sum(stats.cache_hits.values()),
                  'misses': sum(stats.cache_misses.values())}))
"""


@pytest.mark.slow
def test_an_edit_of_the_law_alone_recompiles_the_engine_kernel(tmp_path) -> None:
    """numba checks a cache against the function's own file; the kernel inlines the law from
    another file, and must not load code compiled against an older law (a source tree)."""
    import json
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import fsm_control

    law_pkg = tmp_path / 'fsm_control'
    shutil.copytree(Path(fsm_control.__file__).parent, law_pkg)
    env = {
        **os.environ,
        'PYTHONPATH': os.pathsep.join([str(tmp_path), os.environ.get('PYTHONPATH', '')]),
        'NUMBA_CACHE_DIR': str(tmp_path / 'cache'),
    }

    def probe() -> dict:
        out = subprocess.run(
            [sys.executable, '-c', _CACHE_PROBE], env=env, capture_output=True, text=True,
            timeout=300, check=True,
        ).stdout  # fmt: skip
        result = json.loads(out.strip().splitlines()[-1])
        assert Path(result['law']).parent == law_pkg  # the copy is the law that ran
        return result

    first = probe()
    assert first['misses'] >= 1  # an empty cache: compiled
    again = probe()
    assert again['misses'] == 0  # unchanged: loaded
    assert again['hits'] >= 1
    kernel_py = law_pkg / 'kernel.py'
    kernel_py.write_text(kernel_py.read_text() + '\n# an edit of the law\n')
    edited = probe()
    assert edited['hits'] == 0, edited  # not the old machine code
    assert edited['misses'] >= 1
    assert probe()['hits'] >= 1  # and the new code is cached in turn
