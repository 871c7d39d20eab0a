"""Configuration: validation with messages that name the parameter, dotted-name updates, and
rejected updates that leave everything as it was."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from fsm_control import (
    ConfigError,
    ControllerConfig,
    FeedbackConfig,
    LoopConfig,
    ModeSwitcher,
    NominalModel,
    PidConfig,
    UnknownModeError,
    VelocityConfig,
    modes,
)
from fsm_control.laws.arc import ArcConfig
from fsm_control.laws.dob import DobConfig
from fsm_msgs_py.paramspec import field_spec


def raises(message: str) -> pytest.RaisesContext[ConfigError]:
    return pytest.raises(ConfigError, match=f'^{re.escape(message)}$')


@pytest.mark.parametrize(
    ('build', 'message'),
    [
        (
            lambda: DobConfig(q_order=1),
            'dob.q_order must be >= 2 (relative degree of the plant), got 1',
        ),
        (lambda: DobConfig(q_order=9), 'dob.q_order must be <= 8, got 9'),
        (lambda: DobConfig(q_cutoff_hz=0.0), 'dob.q_cutoff_hz must be > 0, got 0.0'),
        (
            lambda: DobConfig(q_type='cheby'),
            "dob.q_type must be 'binomial' or 'butterworth', got 'cheby'",
        ),
        (
            lambda: DobConfig(latency_samples=-1),
            'dob.latency_samples must be an integer >= 0, got -1',
        ),
        (lambda: PidConfig(p=-1.0), 'pid.p must be >= 0, got -1'),
        (lambda: PidConfig(i=-5.0), 'pid.i must be >= 0, got -5'),
        (lambda: PidConfig(d=math.inf), 'pid.d must be finite, got inf'),
        (lambda: PidConfig(p='abc'), "pid.p must be a number, got 'abc'"),
        (lambda: PidConfig(d_cutoff_hz=0.0), 'pid.d_cutoff_hz must be > 0, got 0'),
        (lambda: PidConfig(i_clamp=-1.0), 'pid.i_clamp must be >= 0, got -1.0'),
        (lambda: PidConfig(output_clamp=0.0), 'pid.output_clamp must be > 0, got 0.0'),
        (
            lambda: PidConfig(antiwindup='clamp'),
            'pid.antiwindup must be one of none, back_calculation, conditional_integration, '
            "got 'clamp'",
        ),
        (
            lambda: FeedbackConfig(alpha=-0.1),
            'feedback.alpha must be >= 0 (velocity feedback only adds damping), got -0.1',
        ),
        (lambda: VelocityConfig(cutoff_hz=-3.0), 'velocity.cutoff_hz must be > 0, got -3'),
        (
            lambda: VelocityConfig(source='gyro'),
            "velocity.source must be 'difference' or 'measured', got 'gyro'",
        ),
        (lambda: ArcConfig(d_min=5.0, d_max=4.0), 'arc.d_min must be < arc.d_max, got 5 >= 4'),
        (lambda: ArcConfig(d_min=4.0, d_max=4.0), 'arc.d_min must be < arc.d_max, got 4 >= 4'),
        (lambda: ArcConfig(k=0.0), 'arc.k must be > 0 (eq. 13 needs K > 0), got 0'),
        (lambda: ArcConfig(gamma=-1.0), 'arc.gamma must be > 0 (eq. 16 needs Gamma > 0), got -1'),
        (lambda: ArcConfig(k=math.nan), 'arc.k must be finite, got nan'),
        (lambda: ArcConfig(model='other'), "arc.model must be 'compensated' or 'raw', got 'other'"),
        (
            lambda: LoopConfig(velocity=VelocityConfig(cutoff_hz=3000.0)),
            'velocity.cutoff_hz must be below the Nyquist frequency 2500 Hz, got 3000',
        ),
        (
            lambda: LoopConfig(pid=PidConfig(d_cutoff_hz=2500.0)),
            'pid.d_cutoff_hz must be below the Nyquist frequency 2500 Hz, got 2500',
        ),
        (lambda: LoopConfig(command_limit=0.0), 'command_limit must be > 0, got 0'),
        (lambda: LoopConfig(dt=-1.0), 'dt must be > 0, got -1'),
        (
            lambda: NominalModel(den=(2.0, 32.5, 77000.0)),
            'model.den must be monic (leading 1), got 2.0',
        ),
        (lambda: NominalModel(num=('x',)), "model.num must be a sequence of numbers, got ('x',)"),
        (
            lambda: NominalModel(den=(1.0, -32.5, 77000.0)),
            'model must be stable with positive gain: need k, b1, b0 > 0, got k=455000.0, '
            'b1=-32.5, b0=77000.0',
        ),
    ],
)
def test_invalid_values_are_rejected_with_the_parameter_named(build, message) -> None:
    with raises(message):
        build()


def test_unknown_mode() -> None:
    with pytest.raises(UnknownModeError, match=r"^unknown mode 'lqr'; available modes: ") as err:
        ControllerConfig(mode='lqr')
    for mode in modes():
        assert mode in str(err.value)
    assert isinstance(err.value, ConfigError)  # and a ValueError, for generic handlers
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize(
    ('updates', 'message'),
    [
        ({'dob.q_order': 1}, 'dob.q_order must be >= 2 (relative degree of the plant), got 1'),
        ({'pid.p': -2.0}, 'pid.p must be >= 0, got -2'),
        ({'pid.p': 'fast'}, "pid.p must be a number, got 'fast'"),
        ({'arc.d_min': 3.0, 'arc.d_max': 2.0}, 'arc.d_min must be < arc.d_max, got 3 >= 2'),
        (
            {'arc.d_min': 12.0, 'arc.d_max': 15.0},
            '[arc.d_min, arc.d_max] = [12, 15] V lies outside the command range +-10 V',
        ),
        (
            {'dob.q_cutoff_hz': 3000.0},
            'dob.q_cutoff_hz must be below the Nyquist frequency 2500 Hz, got 3000',
        ),
        # A slower rate moves the Nyquist frequency under the filters: checked for every mode.
        ({'dt': 1e-3}, 'velocity.cutoff_hz must be below the Nyquist frequency 500 Hz, got 1000'),
        (
            {'dt': 4e-3, 'velocity.cutoff_hz': 50.0, 'pid.d_cutoff_hz': 50.0},
            'dob.q_cutoff_hz must be below the Nyquist frequency 125 Hz, got 146.8',
        ),
        ({'mode': 'lqr'}, None),
        ({'pid.gain': 1.0}, "PidConfig has no parameter 'gain'"),
        ({'dob.cutoff': 1.0}, "DobConfig has no parameter 'cutoff'"),
        ({'gain': 1.0}, "unknown controller parameter 'gain'"),
        ({'pid': 5}, "'pid' is a group of parameters: set pid.<name>"),
        ({'model.den': (1.0, 2.0)}, None),
    ],
)
def test_rejected_update_leaves_the_config_unchanged(updates, message) -> None:
    config = ControllerConfig(mode='dob').with_updates({'pid.p': 90.0})
    ctl = ModeSwitcher(config=config)
    for _ in range(10):
        ctl.step([1e-5, -1e-5])
    law_before = ctl.law
    snapshot = dataclasses.asdict(config.loop), dict(config.sections), config.mode
    if message is None:
        with pytest.raises(ConfigError):
            ctl.configure(config.with_updates(updates))
    else:
        with raises(message):
            ctl.configure(config.with_updates(updates))
    assert (dataclasses.asdict(config.loop), dict(config.sections), config.mode) == snapshot
    assert ctl.config is config
    assert ctl.law is law_before
    assert ctl.switches == 0


def test_updates_by_dotted_name() -> None:
    config = ControllerConfig()
    new = config.with_updates(
        {
            'mode': 'arc',
            'pid.p': 120.0,
            'velocity.cutoff_hz': 1500.0,
            'model.den': (1.0, 30.0, 80000.0),
            'arc.k': 0.5,
            'dob.q_order': np.int64(3),  # numpy scalars are numbers too
        }
    )
    assert new.mode == 'arc'
    assert new.loop.pid.p == 120.0
    assert new.loop.pid.i == config.loop.pid.i
    assert new.loop.velocity.cutoff_hz == 1500.0
    assert new.loop.model.den == (1.0, 30.0, 80000.0)
    assert new.section('arc').k == 0.5
    assert new.section('dob').q_order == 3
    assert config.loop.pid.p == PidConfig().p  # the original is untouched (frozen)
    assert config.section('arc').k == ArcConfig().k


def test_every_parameter_has_a_descriptor() -> None:
    config = ControllerConfig()
    names = [spec.name for spec in config.params()]
    assert len(names) == len(set(names))
    assert names[0] == 'mode'
    for name in (
        'dt',
        'command_limit',
        'pid.p',
        'pid.i',
        'pid.d',
        'feedback.alpha',
        'velocity.cutoff_hz',
        'dob.q_cutoff_hz',
        'arc.k',
        'arc.gamma',
        'model.den',
    ):
        assert name in names
    for spec in config.params():
        assert spec.description, spec.name
        if spec.choices and spec.name != 'mode':
            assert spec.default in spec.choices, spec.name
    assert field_spec(PidConfig, 'p').unit == 'V/rad'
    assert field_spec(LoopConfig, 'dt').read_only
    # Every value in the tree can be set back through with_updates (round trip).
    flat = {spec.name: spec.default for spec in config.params()}
    again = config.with_updates(flat)
    assert again == config


def test_section_types_are_checked() -> None:
    with pytest.raises(ConfigError, match="section 'dob' must be a DobConfig, got ArcConfig"):
        ControllerConfig(sections={'dob': ArcConfig()})
