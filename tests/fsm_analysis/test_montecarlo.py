"""Monte Carlo robustness: variants, chunking, stability against eigenvalues, backends, CLI."""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fsm_analysis import montecarlo as mc
from fsm_analysis.cli.experiment import main
from fsm_analysis.cluster import InProcess, open_backend, parse_cluster
from fsm_analysis.engine import run_lanes, simulate
from fsm_analysis.errors import ClusterError, ScenarioError
from fsm_analysis.prediction import loop_analysis
from fsm_analysis.scenario import load_scenario

#: Gain errors up to +300 % destabilize DOB and ARC on part of the set (and PID once).
WIDE = mc.Uncertainty(name='wide', gain_error=(-0.5, 3.0), mode_hz=None)
DURATION = 0.4


def test_defaults_are_the_model_error_scenario_as_ranges() -> None:
    loaded = mc.load_uncertainty('model-error')
    assert replace(loaded, mode_hz=None) == replace(mc.Uncertainty(), mode_hz=None)
    sc = load_scenario('model-error')
    unc = mc.Uncertainty()
    assert unc.gain_error == (-sc.plant.gain_error, sc.plant.gain_error)
    assert unc.damping_error == (sc.plant.damping_error, -sc.plant.damping_error)
    assert unc.mode_hz == pytest.approx((810.0, 990.0))


def test_variants_are_reproducible_in_range_and_independent_of_order() -> None:
    unc = mc.Uncertainty()
    forward = [mc.sample_variant(unc, i) for i in range(200)]
    backward = [mc.sample_variant(unc, i) for i in reversed(range(200))][::-1]
    assert forward == backward
    assert mc.sample_variant(unc, 3, sample_seed=1) != forward[3]
    g = np.array([v.gain_error for v in forward])
    assert g.min() >= -0.2
    assert g.max() <= 0.2
    assert g.std() > 0.08
    assert {v.latency_offset for v in forward} == {-1, 0, 1}
    f = np.array([v.mode_hz for v in forward], dtype=float)
    assert f.min() >= 810.0
    assert f.max() <= 990.0
    base = load_scenario('paper-vibration').plant
    p = forward[0].plant(base)
    assert p.gain_error == pytest.approx(forward[0].gain_error)
    assert p.command_latency_samples == base.command_latency_samples + forward[0].latency_offset
    assert p.resonances[-1].f_hz == forward[0].mode_hz
    assert p.coupling[0] == pytest.approx(base.coupling[0] * (1 + forward[0].coupling_error))


def test_a_chunk_lane_equals_a_single_lane_run_of_its_variant() -> None:
    """The chunk's per-lane RMS is the engine's single-plant run of that variant."""
    sc = mc.base_scenario(0.2)
    settings = mc.Settings(variants=3, seeds=(0, 1), duration_s=0.2, chunk=6, margins=False)
    (task,) = [t for t in mc.tasks_of(sc, mc.Uncertainty(), settings) if t.mode == 'arc']
    res = mc.run_chunk(task)
    lane = 3  # variant 1, seed 1
    var = mc.sample_variant(mc.Uncertainty(), 1)
    plant = var.plant(sc.plant)
    from fsm_analysis.engine import vibration_disturbance
    from fsm_vibration import Coupling

    assert sc.vibration is not None
    d = vibration_disturbance(
        sc.vibration, Coupling(gain=plant.coupling), dt=sc.dt, n_steps=sc.n_steps, seeds=[1]
    )
    tr = simulate(
        controller=replace(sc.controller, mode='arc'),
        plant=plant,
        n_steps=sc.n_steps,
        seeds=[1],
        disturbance=d,
    )
    e = tr.error[sc.n_settle :, 0]
    # to rounding: the chunk's lanes each have their own matrices, the single run shares one
    # (fsm_plant_sim.plant), and the chunk sums the squares sample by sample (LaneStats)
    np.testing.assert_allclose(res.rms[lane], np.sqrt(np.mean(e**2, axis=0)), rtol=1e-12)


@pytest.mark.parametrize('gain', [1.0, 40.0], ids=['stable', 'unstable'])
def test_lane_stats_equal_the_statistics_of_the_whole_record(gain: float) -> None:
    """The streaming sink a chunk uses gives the RMS and the stability rule of the trace."""
    sc = mc.base_scenario(0.3)
    ctl = replace(sc.controller, mode='pid')
    # A 40-fold gain error makes a PID loop diverge (into the command limit).
    plants = [sc.plant, replace(sc.plant, gain_error=gain - 1.0)]
    d = np.random.default_rng(3).normal(0.0, 1e-3, (sc.n_steps, 2, 2))
    kw = {'controller': ctl, 'plant': sc.plant, 'n_steps': sc.n_steps, 'seeds': [0, 1]}
    kw['disturbance'] = d
    tr = simulate(**kw, lane_plants=plants)
    stats = mc.LaneStats(
        n_steps=sc.n_steps, n_settle=sc.n_settle, lanes=2, axes=2, limit=sc.plant.command_limit
    )
    run_lanes(**kw, lane_plants=plants, sink=stats)
    err, cmd = tr.error[sc.n_settle :], tr.command[sc.n_settle :]
    want = mc.bounded_lanes(err, cmd, sc.plant.command_limit)
    assert np.array_equal(stats.bounded, want)
    assert bool(want[0])
    assert bool(want[1]) == (gain == 1.0)
    with np.errstate(over='ignore', invalid='ignore'):
        rms = np.sqrt(np.mean(err**2, axis=0))
    np.testing.assert_allclose(stats.rms, rms, rtol=1e-12)


def test_same_variants_and_numbers_whatever_the_chunking() -> None:
    runs = [
        mc.run_montecarlo(
            mc.Settings(variants=5, seeds=(0, 1), duration_s=0.2, chunk=c, modes=('pid',))
        )
        for c in (10, 3, 1)
    ]
    ref = runs[0].mode('pid')
    for r in runs[1:]:
        m = r.mode('pid')
        assert np.array_equal(m.rms, ref.rms)
        assert np.array_equal(m.ms, ref.ms)
        assert r.as_json()['modes'] == runs[0].as_json()['modes']


@pytest.mark.slow
def test_stable_fraction_agrees_with_the_eigenvalues_of_each_loop() -> None:
    n = 16
    settings = mc.Settings(variants=n, seeds=(0,), duration_s=DURATION, chunk=8)
    result = mc.run_montecarlo(settings, uncertainty=WIDE)
    sc = result.scenario
    undecided = 0
    for m in result.modes:
        radius = np.empty(n)
        for v in range(n):
            plant = mc.sample_variant(WIDE, v).plant(sc.plant)
            cl = loop_analysis(sc.with_(plant=plant), m.mode).closed
            radius[v] = np.abs(np.linalg.eigvals(cl.A)).max()
        # A pole this close to the circle grows < 1000x over the run: no finite run can tell.
        decidable = (radius < 1.0) | (radius**sc.n_steps > 1e3)
        undecided += int((~decidable).sum())
        assert np.array_equal(m.stable[decidable], radius[decidable] < 1.0), m.mode
        assert np.array_equal(m.eigen_stable, radius < 1.0)
        assert m.stable_fraction == pytest.approx(float(np.mean(radius < 1.0)), abs=1.5 / n)
        # Ms is finite exactly on the stable loops; the worst case is their largest.
        assert np.array_equal(np.isfinite(m.ms), radius < 1.0)
        assert m.ms_max == pytest.approx(float(np.nanmax(m.ms)))
        assert np.all(np.isnan(m.rms) == ~m.stable)
    assert undecided <= 2
    for mode in ('dob', 'arc'):
        assert 0.0 < result.mode(mode).stable_fraction < 1.0  # the set really is wide


def _worker_settings() -> tuple[int, bool]:
    import dask
    import numba

    return numba.get_num_threads(), bool(dask.config.get('distributed.worker.profile.enabled'))


@pytest.mark.slow
def test_in_process_local_cluster_and_address_give_identical_json() -> None:
    from distributed import LocalCluster

    settings = mc.Settings(variants=4, seeds=(0, 1), duration_s=0.2, chunk=3, modes=('pid', 'arc'))

    def modes(backend: object) -> dict[str, object]:
        res = mc.run_montecarlo(settings, uncertainty=WIDE, backend=backend)  # type: ignore[arg-type]
        return dict(res.as_json()['modes'])

    ref = modes(InProcess())
    environ = dict(os.environ)
    with open_backend(parse_cluster('local:2')) as backend:
        assert backend.name == 'local:2'
        # the workers' settings stay theirs (a Nanny writes them into the parent's environ)
        assert dict(os.environ) == environ
        assert modes(backend) == ref
        # each worker: its share of the cores for the compiled engine, no stack profiler
        seen = backend.client.run(_worker_settings)  # type: ignore[attr-defined]
        share = max(1, (os.cpu_count() or 1) // 2)
        assert list(seen.values()) == [(share, False)] * 2
    assert dict(os.environ) == environ
    with (
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        open_backend(parse_cluster(cluster.scheduler_address)) as backend,
    ):
        assert modes(backend) == ref


def test_uncertainty_file_format_and_its_errors(tmp_path: Path) -> None:
    good = tmp_path / 'batch.yaml'
    good.write_text('gain_error: [-0.1, 0.3]\nmode_hz: null\ncommand_latency_samples: 0\n')
    unc = mc.load_uncertainty(good)
    assert unc.name == 'batch'
    assert unc.gain_error == (-0.1, 0.3)
    assert unc.mode_hz is None
    assert unc.damping_error == mc.Uncertainty().damping_error
    assert {mc.sample_variant(unc, i).latency_offset for i in range(50)} == {0}
    cases = {
        'unknown.yaml': ('gain_err: [0, 1]\n', 'unknown key'),
        'inverted.yaml': ('gain_error: [0.3, -0.1]\n', 'inverted'),
        'below.yaml': ('damping_error: [-1.5, 0.0]\n', 'above -1'),
        'shape.yaml': ('stiffness_error: 0.1\n', 'range'),
        'latency.yaml': ('command_latency_samples: -1\n', 'integer >= 0'),
    }
    for name, (text, match) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(ScenarioError, match=match):
            mc.load_uncertainty(path)
    with pytest.raises(ScenarioError, match='no scenario'):
        mc.load_uncertainty('no-such-scenario')


def test_settings_and_cluster_validation() -> None:
    with pytest.raises(ScenarioError, match='--variants'):
        mc.Settings(variants=0)
    with pytest.raises(ScenarioError, match='unknown mode'):
        mc.Settings(variants=1, modes=('pid', 'lqg'))
    with pytest.raises(ScenarioError, match='--chunk'):
        mc.Settings(variants=1, chunk=0)
    assert parse_cluster('local:3').local_workers == 3
    assert parse_cluster('tcp://10.0.0.5:8786').address == 'tcp://10.0.0.5:8786'
    assert parse_cluster('scheduler.lan:8786').address == 'scheduler.lan:8786'
    for bad in ('local:0', 'local:x', 'local:', 'tcp://nohost', 'a b:1', ''):
        with pytest.raises(ClusterError):
            parse_cluster(bad)


@pytest.mark.parametrize(
    ('argv', 'match'),
    [
        (['--variants', '0'], '--variants must be >= 1'),
        (['--variants', '-3'], '--variants must be >= 1'),
        (['--variants', '2', '--seeds', '-1'], '--seeds must be >= 0'),
        (['--variants', '2', '--modes', 'pid,nope'], "unknown mode 'nope'"),
        (['--variants', '2', '--cluster', 'local:zero'], 'local:N'),
        (['--variants', '2', '--cluster', 'not an address'], 'scheduler address'),
        (['--variants', '2', '--uncertainty', 'missing.yaml'], 'no uncertainty file'),
        (['--variants', '2', '--chunk', '0'], '--chunk'),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(
    argv: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(['montecarlo', '--quiet', *argv]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert err.startswith('fsm-experiment: ')
    assert match in err
    assert 'Traceback' not in err


def test_cli_bad_uncertainty_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / 'u.yaml'
    path.write_text('gain_error: [0.5, 0.1]\nextra: 1\n')
    assert main(['montecarlo', '--variants', '2', '--uncertainty', str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert 'unknown key(s) extra' in err


def test_cli_json_figure_and_progress(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, fig = tmp_path / 'mc.json', tmp_path / 'mc.png'
    argv = ['montecarlo', '--variants', '3', '--seeds', '1', '--duration', '0.2', '--chunk', '2']
    assert main([*argv, '--json', str(out), '--figure', str(fig)]) == 0
    captured = capsys.readouterr()
    assert 'lanes' in captured.err
    assert 'ETA' in captured.err
    assert '9/9 lanes' in captured.err  # 3 variants x 1 seed x 3 modes
    for mode in ('PID', 'DOB', 'ARC'):
        assert f'\n{mode}\n' in captured.out
    doc = json.loads(out.read_text())
    assert set(doc['modes']) == {'pid', 'dob', 'arc'}
    for entry in doc['modes'].values():
        for key in ('stable_fraction', 'rms_p50', 'rms_p95', 'rms_p99', 'rms_max', 'ms_max'):
            assert isinstance(entry[key], float), key
        assert entry['rms_p50'] <= entry['rms_p95'] <= entry['rms_p99'] <= entry['rms_max']
        assert 10.0 < entry['rms_p50'] < 200.0  # urad, the paper's range of errors
        assert entry['ms_max'] > 1.0
    assert doc['variants'] == 3
    assert doc['seeds'] == [0]
    assert doc['duration_s'] == 0.2
    assert doc['uncertainty']['gain_error'] == [-0.2, 0.2]
    assert fig.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert main([*argv, '--quiet', '--no-margins', '--json', str(out)]) == 0
    assert capsys.readouterr().err == ''
    assert json.loads(out.read_text())['modes']['pid']['ms_max'] is None
    assert not math.isnan(json.loads(out.read_text())['modes']['pid']['rms_p50'])
