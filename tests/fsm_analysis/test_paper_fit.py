"""paper-fit: recovery of known values, margins against python-control, JSON, seeds, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import control
import numpy as np
import pytest

from fsm_analysis import paper
from fsm_analysis import paper_fit as pf
from fsm_analysis.cli.experiment import main
from fsm_analysis.prediction import loop_analysis
from fsm_analysis.scenario import Scenario, load_scenario


@pytest.fixture(scope='module')
def base() -> Scenario:
    return load_scenario('paper-vibration')


@pytest.fixture(scope='module')
def short_fit(base: Scenario) -> pf.FitResult:
    """A quick fit to the paper's cells (one start, a few evaluations)."""
    return pf.fit(base, pf.cells_of(), starts=1, seed=0, max_nfev=4)


def _python_control_loop(an: object, dt: float) -> control.StateSpace:
    """L = -K_y P_yu built from the LoopAnalysis state spaces, in python-control."""
    K, P = an.law, an.plant  # type: ignore[attr-defined]
    assert 'v' not in K.inputs  # the paper scenario estimates the velocity from y
    iy_k = K.index('y', output=False)
    iu, iy = P.index('u', output=False), P.index('y', output=True)
    k = control.ss(K.A, K.B[:, [iy_k]], K.C, K.D[:, [iy_k]], dt)
    p = control.ss(P.A, P.B[:, [iu]], P.C[[iy]], P.D[[iy]][:, [iu]], dt)
    return -control.series(p, k)


@pytest.mark.slow
def test_recovers_cells_generated_from_known_values(base: Scenario) -> None:
    """Cells made by the predictor from known values are fitted back to ~0 from another start."""
    truth = pf.design_values(base) | {
        'pid.p': 80.0,
        'pid.i': 6.0e4,
        'dob.q_cutoff_hz': 120.0,
        'arc.k': 0.5,
        'arc.gamma': 40.0,
        'noise_rms': 2.0e-6,
        'coupling': 3.0e-3,
        'dob.q_order': 2.0,
    }
    cells = pf.exact_cells(pf.fit_scenario(base, truth))
    x_truth = np.log([truth[n] for n in pf.NAMES])
    offset = np.random.default_rng(7).uniform(-0.3, 0.3, len(pf.NAMES))
    got = pf.fit(
        base,
        cells,
        starts=1,
        seed=0,
        tie_break=0.0,
        max_nfev=40,
        points=[(x_truth + offset, 2)],
    )
    assert got.worst_residual_pct < 0.1
    # 9 values for 6 cells: not every value is identifiable, but the cells are met exactly
    # and the start was off by up to 35 % in every value
    moved = np.abs(np.log([got.values[n] for n in pf.NAMES]) - (x_truth + offset))
    assert moved.max() > 1e-3


def _grid_margins(h: np.ndarray) -> tuple[float, list[float], list[float]]:
    """Ms, gain margins [dB] and phase margins [deg] of L sampled on a dense grid."""
    ms = float(1.0 / np.min(np.abs(1.0 + h)))
    gms, pms = [], []
    for i in np.nonzero(np.sign(h.imag[:-1]) * np.sign(h.imag[1:]) < 0)[0]:
        w = h.imag[i] / (h.imag[i] - h.imag[i + 1])  # linear interpolation to Im L = 0
        re = (1 - w) * h.real[i] + w * h.real[i + 1]
        if re < 0:
            gms.append(20 * math.log10(-1.0 / re))
    mag = np.abs(h)
    for i in np.nonzero(np.sign(mag[:-1] - 1) * np.sign(mag[1:] - 1) < 0)[0]:
        w = (mag[i] - 1) / (mag[i] - mag[i + 1])
        val = -((1 - w) * h[i] + w * h[i + 1])
        pms.append(math.degrees(math.atan2(val.imag, val.real)))
    return ms, gms, pms


@pytest.mark.slow
def test_margins_equal_an_independent_computation(base: Scenario, short_fit: pf.FitResult) -> None:
    """The fitted loops' margins against python-control's response of the same discrete loop.

    (python-control's `stability_margins` goes through a transfer function, which these
    18-state loops with states in rad and V do not survive; its state-space frequency
    response does, to 1e-12, so the margins are read from it on a dense grid.)
    """
    sc = pf.fit_scenario(base, short_fit.values)
    f = np.geomspace(0.5, 0.5 / sc.dt * (1 - 1e-9), 20_000)
    for mode in paper.MODES:
        an = loop_analysis(sc, mode)
        got = short_fit.margins[mode]
        L = _python_control_loop(an, sc.dt)
        h = np.asarray(control.frequency_response(L, 2 * np.pi * f).complex).ravel()
        ms, gms, pms = _grid_margins(h)
        assert got.ms == pytest.approx(ms, rel=2e-3)
        # the closest-to-0-dB gain margin and the smallest |phase margin|
        assert got.gm_db == pytest.approx(min(gms, key=abs), abs=0.02)
        assert got.pm_deg == pytest.approx(min(pms, key=abs), abs=0.05)
        # the bound the conclusion uses: static (noise) RMS <= Ms sigma
        sigma = short_fit.values['noise_rms'] / pf.URAD
        assert short_fit.fit['static'][mode] <= got.ms * sigma * (1 + 1e-9)


def test_an_unstable_loop_is_a_large_residual_not_an_error(base: Scenario) -> None:
    pr = pf._Problem(base, pf.cells_of(), q_order=2, ms_max=2.0)
    v = pf.design_values(base) | {'arc.k': 15.0}
    x = np.log([v[n] for n in pf.NAMES])
    r = pr.residuals(x)
    assert np.all(np.isfinite(r))
    arc = paper.MODES.index('arc')
    assert r[arc] >= pf.UNSTABLE_RESIDUAL
    assert r[3 + arc] >= pf.UNSTABLE_RESIDUAL
    assert r[6 + arc] == pf.MARGIN_WEIGHT
    # the design point itself: PID reproduces the two calibrated cells, every loop has Ms <= 2
    r0 = pr.residuals(np.log([pf.design_values(base)[n] for n in pf.NAMES]))
    assert abs(r0[0]) < 1e-4
    assert abs(r0[3]) < 1e-3
    assert np.all(r0[6:] < 1e-2)


@pytest.mark.slow
def test_same_seed_same_fit(base: Scenario) -> None:
    a = pf.fit(base, pf.cells_of(), starts=2, seed=3, max_nfev=3)
    b = pf.fit(base, pf.cells_of(), starts=2, seed=3, max_nfev=3)
    assert a.values == b.values
    assert a.start_costs == b.start_costs
    # start j is the same whatever the number of starts, and the seed changes it
    three = pf.start_points(base, starts=3, seed=3)
    two = pf.start_points(base, starts=2, seed=3)
    assert all(np.array_equal(x, y) for (x, _), (y, _) in zip(two, three, strict=False))
    other = pf.start_points(base, starts=2, seed=4)
    assert np.array_equal(other[0][0], two[0][0])  # the design point
    assert not np.array_equal(other[1][0], two[1][0])


@pytest.mark.slow
def test_cli_json_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'fit.json'
    argv = ['paper-fit', '--starts', '1', '--max-nfev', '2', '--verify-seeds', '1']
    rc = main([*argv, '--duration', '1.5', '--seed', '1', '--json', str(out), '--quiet'])
    assert rc == 0
    doc = json.loads(out.read_text())
    for key in ('robust', 'values', 'conclusion', 'seed', 'latency_samples'):
        assert key in doc
    for fit in (doc, doc['robust']):
        assert set(fit['cells']) == {'static', 'vibration'}
        for cond in paper.CONDITIONS:
            assert set(fit['cells'][cond]) == set(paper.MODES)
            for mode in paper.MODES:
                cell = fit['cells'][cond][mode]
                assert cell['paper'] == paper.TABLES[cond][mode]['rms']
                assert cell['fit'] > 0
                assert cell['engine'] > 0
                assert cell['residual_pct'] == pytest.approx(
                    100 * (cell['fit'] / cell['paper'] - 1)
                )
        assert set(fit['margins']) == set(paper.MODES)
        for mode in paper.MODES:
            assert {'ms', 'gm_db', 'pm_deg'} <= set(fit['margins'][mode])
            assert fit['margins'][mode]['ms'] >= 1.0
        assert set(fit['values']) == {*pf.NAMES, 'dob.q_order'}
    assert doc['robust']['ms_max'] == 2.0
    assert doc['ms_max'] is None
    text = capsys.readouterr().out
    assert 'static DOB' in text
    assert 'consistent' in text


@pytest.mark.parametrize(
    'args',
    [
        ['--starts', '-1'],
        ['--starts', '0'],
        ['--starts', 'many'],
        ['--seed', '-2'],
        ['--ms-max', '0'],
        ['--ms-max', '1'],
        ['--ms-max', 'nan'],
        ['--max-nfev', '0'],
        ['--verify-seeds', '-1'],
        ['--duration', '-3'],
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(['paper-fit', *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert err.startswith('fsm-experiment')


def test_fit_rejects_bad_arguments(base: Scenario) -> None:
    with pytest.raises(pf.ScenarioError, match='starts'):
        pf.fit(base, pf.cells_of(), starts=0, seed=0)
    with pytest.raises(pf.ScenarioError, match='Ms bound'):
        pf.fit(base, pf.cells_of(), starts=1, seed=0, ms_max=0.5)
    assert not math.isnan(pf.fit_grid(base.dt)[-1])
