"""Mode `excite` (system identification): seeded, band-limited, limited, guarded, bumpless."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fsm_analysis.engine import simulate
from fsm_control import (
    ConfigError,
    ControllerConfig,
    LoopAnalysis,
    LoopConfig,
    ModeSwitcher,
    create,
    law_class,
    modes,
    nominal_plant,
)
from fsm_control.laws.excitation import (
    ExcitationLaw,
    ExciteConfig,
    excitation_signal,
    excitation_table,
)
from fsm_control.nominal import DEFAULT_MODEL
from fsm_plant_sim import PlantConfig
from fsm_plant_sim.config import SensorConfig

DT = LoopConfig().dt


def _law(config: ExciteConfig, *, loop: LoopConfig | None = None, shape=(2,)) -> ExcitationLaw:
    law = create('excite', loop=loop or LoopConfig(), config=config, shape=shape)
    assert isinstance(law, ExcitationLaw)
    return law


def _open_loop(config: ExciteConfig, n: int, *, loop: LoopConfig | None = None) -> np.ndarray:
    """Commands of n steps from rest with the mirror held at 0 (open loop ignores y)."""
    law = _law(config, loop=loop)
    y = np.zeros(2)
    return np.array([law.step(y) for _ in range(n)])


def test_registered_with_its_own_section() -> None:
    assert 'excite' in modes()
    assert law_class('excite') is ExcitationLaw
    names = {spec.name for spec in ControllerConfig().params()}
    # Every field of the section is a controller parameter (the node declares them all).
    for f in dataclasses.fields(ExciteConfig):
        assert f'excite.{f.name}' in names
    cfg = ControllerConfig().with_updates(
        {'mode': 'excite', 'excite.signal': 'chirp', 'excite.closed_loop': True}
    )
    assert cfg.section('excite').signal == 'chirp'


def test_deterministic_per_seed_and_equal_to_the_documented_signal() -> None:
    cfg = ExciteConfig(period_s=0.2, ramp_s=0.02)
    a = _open_loop(cfg, 3000)
    b = _open_loop(cfg, 3000)
    assert np.array_equal(a, b)
    c = _open_loop(dataclasses.replace(cfg, seed=1), 3000)
    assert not np.allclose(a, c)
    # The open-loop command from rest is the excitation itself (fade-in included), periodic.
    ref = excitation_signal(cfg, DT, 3000)
    assert np.allclose(a, ref, rtol=0, atol=1e-12)
    p = cfg.period_samples(DT)
    assert np.allclose(a[p + 200 : 2 * p], a[2 * p + 200 : 3 * p], atol=1e-12)
    # Tip and tilt are independent sequences, nearly uncorrelated.
    x, y = a[200:, 0], a[200:, 1]
    assert abs(float(np.corrcoef(x, y)[0, 1])) < 0.1


@pytest.mark.parametrize(
    ('signal', 'limit'),
    [('white', 1e-20), ('chirp', 1e-2)],
)
def test_band_limited(signal: str, limit: float) -> None:
    """Power outside the band over one whole period: none (white) or < 1 % (chirp)."""
    f_lo, f_hi = 20.0, 400.0
    cfg = ExciteConfig(signal=signal, f_lo=f_lo, f_hi=f_hi, period_s=0.5, ramp_s=0.0)  # type: ignore[arg-type]
    p = cfg.period_samples(DT)
    u = _open_loop(cfg, 2 * p)[p:]  # the second period
    spec = np.abs(np.fft.rfft(u, axis=0)) ** 2
    f = np.fft.rfftfreq(p, DT)
    lo, hi = (f_lo, f_hi) if signal == 'white' else (0.8 * f_lo, 1.25 * f_hi)
    outside = (f < lo) | (f > hi)
    frac = spec[outside].sum(axis=0) / spec.sum(axis=0)
    assert np.all(frac < limit), frac
    # Peak = amplitude (the table is scaled to it; the sampled sweep comes within 1e-6).
    assert np.max(np.abs(u)) <= cfg.amplitude
    assert np.max(np.abs(u)) == pytest.approx(cfg.amplitude, rel=1e-6)


def test_auto_band_and_validation() -> None:
    assert ExciteConfig().band(DT) == (1.0, 1000.0)  # f_hi = 0: 0.2 x the 5 kHz rate
    slow = LoopConfig(
        dt=1e-3,
        velocity=dataclasses.replace(LoopConfig().velocity, cutoff_hz=200.0),
        pid=dataclasses.replace(LoopConfig().pid, d_cutoff_hz=200.0),
    )
    ControllerConfig(loop=slow)  # defaults of excite.* valid at 1 kHz too (f_hi = 200 Hz)
    with pytest.raises(ConfigError, match='Nyquist'):
        ControllerConfig().with_updates({'excite.f_hi': 3000.0})
    with pytest.raises(ConfigError, match='f_hi must be above'):
        ExciteConfig(f_lo=100.0, f_hi=50.0)
    with pytest.raises(ConfigError, match='signal'):
        ExciteConfig(signal='square')  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match='at least 64'):
        ControllerConfig().with_updates({'excite.period_s': 0.001, 'excite.ramp_s': 0.0})
    with pytest.raises(ConfigError, match='amplitude'):
        ExciteConfig(amplitude=0.0)


@pytest.mark.parametrize('closed_loop', [False, True])
def test_respects_the_command_limit(closed_loop: bool) -> None:
    loop = dataclasses.replace(LoopConfig(), command_limit=2.0)
    cfg = ExciteConfig(amplitude=5.0, period_s=0.2, ramp_s=0.0, closed_loop=closed_loop)
    law = _law(cfg, loop=loop)
    rng = np.random.default_rng(0)
    u = np.array([law.step(rng.normal(0, 1e-4, 2)) for _ in range(2000)])
    assert np.max(np.abs(u)) <= 2.0
    assert np.max(np.abs(u)) == pytest.approx(2.0)
    assert law.stats.saturated_samples > 0


def test_guard_holds_a_rejected_element_and_its_sequence() -> None:
    cfg = ExciteConfig(period_s=0.2, ramp_s=0.0)
    law = _law(cfg)
    ref = excitation_signal(cfg, DT, 200)
    out = [law.step(np.zeros(2)) for _ in range(50)]
    held = law.step(np.array([np.nan, 0.0]))
    assert held[0] == out[-1][0]  # tip: last good output held
    assert held[1] == pytest.approx(ref[50, 1], abs=1e-12)  # tilt: carries on
    nxt = law.step(np.zeros(2))
    assert nxt[0] == pytest.approx(ref[50, 0], abs=1e-12)  # tip resumes where it stopped
    assert nxt[1] == pytest.approx(ref[51, 1], abs=1e-12)
    assert law.stats.rejected_inputs == 1
    law.reset()
    assert np.allclose(law.step(np.zeros(2)), ref[0], atol=1e-12)


def test_axis_selection() -> None:
    u = _open_loop(ExciteConfig(axes='tip', period_s=0.2), 500)
    assert np.any(u[:, 0] != 0)
    assert np.all(u[:, 1] == 0)


def test_linearization_is_the_pid_loop_without_the_excitation() -> None:
    """The excitation is an exogenous input: the linear model of excite is the loop's."""
    loop = LoopConfig()
    plant = nominal_plant(DEFAULT_MODEL, loop.dt)
    pid = LoopAnalysis.of(create('pid', loop=loop, shape=(1,)), plant).margins()
    closed = create('excite', loop=loop, config=ExciteConfig(closed_loop=True), shape=(1,))
    m = LoopAnalysis.of(closed, plant).margins()
    assert m.gain_margin_db == pytest.approx(pid.gain_margin_db, rel=1e-9)
    assert m.phase_margin_deg == pytest.approx(pid.phase_margin_deg, rel=1e-9)
    opened = LoopAnalysis.of(create('excite', loop=loop, shape=(1,)), plant)
    assert np.allclose(opened.loop_gain(np.array([1.0, 50.0, 500.0])), 0.0)


@pytest.mark.parametrize('closed_loop', [False, True])
def test_bumpless_through_the_mode_switcher(closed_loop: bool) -> None:
    """pid -> excite -> pid at an operating point of 1 mrad, on the plant simulator."""
    base = ControllerConfig()
    ctl = dataclasses.replace(
        base, sections={**base.sections, 'excite': ExciteConfig(closed_loop=closed_loop)}
    )
    plant = PlantConfig(sensor=SensorConfig(noise_rms=0.0))
    n, k_in, k_out = 5000, 1500, 3500
    ref = np.full((n, 1, 2), 1e-3)
    run = simulate(
        controller=ctl,
        plant=plant,
        n_steps=n,
        seeds=(0,),
        reference=ref,
        schedule=[(k_in, 'excite'), (k_out, 'pid')],
    )
    # the numpy path, as the scheduled run takes (the compiled one equals it to 1e-12 only)
    only_pid = simulate(
        controller=ctl, plant=plant, n_steps=n, seeds=(0,), reference=ref, compiled=False
    )
    u = run.command[:, 0, :]
    assert np.all(run.mode_ids[k_in:k_out] == ExcitationLaw.mode_id)
    assert np.array_equal(u[:k_in], only_pid.command[:k_in, 0, :])
    # In: the fade-in starts at 0, so the first excite command is the PID's (closed loop) or
    # the command held at the switch (open loop: u = u0 + e, u0 = the last command).
    first = u[k_in - 1] if not closed_loop else only_pid.command[k_in, 0, :]
    assert np.allclose(u[k_in], first, rtol=1e-9, atol=1e-12)
    # During: the excitation is on (and the open loop holds the operating point u0).
    du = np.diff(u, axis=0)
    exc_step = np.sqrt(np.mean(du[k_in + 500 : k_out - 1] ** 2))
    assert exc_step > 0.05
    if not closed_loop:
        u0 = only_pid.command[k_in - 1, 0, :]
        assert np.allclose(u[k_in:k_out].mean(axis=0), u0, atol=0.02)
    # Out: no jump beyond an ordinary sample-to-sample change, and the PID takes over.
    assert np.all(np.abs(u[k_out] - u[k_out - 1]) < 0.5 * exc_step)
    err = run.error[k_out + 1000 :, 0, :]
    assert np.max(np.abs(err)) < 1e-5


def test_a_gain_change_keeps_the_excitation_running() -> None:
    """Hand-over between excite laws with other loop gains continues the sequence."""
    cfg = ControllerConfig(mode='excite')
    sw = ModeSwitcher(config=cfg, shape=(2,))
    for _ in range(100):
        sw.step(np.zeros(2))
    sw.configure(cfg.with_updates({'pid.p': 90.0}))
    law = sw.law
    assert isinstance(law, ExcitationLaw)
    assert np.all(law.sample_count == 100)
    sw.configure(cfg.with_updates({'excite.seed': 3}))  # another sequence: starts over
    assert np.all(sw.law.sample_count == 0)  # type: ignore[attr-defined]


def test_table_is_cached_and_read_only() -> None:
    cfg = ExciteConfig(period_s=0.2)
    t = excitation_table(cfg, DT, 2)
    assert t is excitation_table(cfg, DT, 2)
    assert not t.flags.writeable
    assert t.shape == (round(0.2 / DT), 2)
    assert math.isclose(float(np.max(np.abs(t))), cfg.amplitude)
