"""The registry of modes, and the promise that a new law is a new file (here: a new class).

The tiny law below adds c = -g y (a proportional term of its own, parameter `tiny.g`): it only
implements `_compensate`, and switching, hand-over, configuration, linearization and loop
analysis work for it through the base class.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from fsm_control import (
    ConfigError,
    ControlLaw,
    ControllerConfig,
    LoopAnalysis,
    LoopConfig,
    ModeSwitcher,
    UnknownModeError,
    create,
    law_class,
    linearize,
    modes,
    registry,
)
from fsm_control.base import FloatArray
from fsm_control.loop_analysis import nominal_plant
from fsm_control.registry import mode_for_id, register
from fsm_msgs_py.paramspec import param


def test_the_paper_modes_are_registered_in_id_order() -> None:
    found = modes()
    assert found[:3] == ('pid', 'dob', 'arc')
    ids = [law_class(m).mode_id for m in found]
    assert ids == sorted(ids)
    assert len(set(ids)) == len(ids)
    for mode in found:
        cls = law_class(mode)
        assert cls.mode == mode
        assert mode_for_id(cls.mode_id) == mode
        assert cls.summary
        assert isinstance(create(mode, loop=LoopConfig(), shape=(3,)), cls)
    assert [law_class(m).mode_id for m in ('pid', 'dob', 'arc')] == [0, 1, 2]


def test_unknown_modes_and_ids() -> None:
    with pytest.raises(UnknownModeError, match="unknown mode 'nope'; available modes: pid, dob"):
        law_class('nope')
    with pytest.raises(UnknownModeError, match='no mode has id 999'):
        mode_for_id(999)


def test_clashes_are_refused() -> None:
    class SamePid(ControlLaw):
        mode = 'pid'
        mode_id = 950

        def _compensate(self, y: FloatArray, mu: FloatArray, v: FloatArray) -> FloatArray:
            return np.zeros(self.shape)

    class SameId(SamePid):
        mode = 'other_mode'
        mode_id = 0

    class BadName(SamePid):
        mode = 'not a name'
        mode_id = 951

    law_class('pid')  # the registry is loaded
    with pytest.raises(ConfigError, match="SamePid clashes with PidLaw \\(mode 'pid'"):
        register(SamePid)
    with pytest.raises(ConfigError, match='SameId clashes with PidLaw'):
        register(SameId)
    with pytest.raises(ConfigError, match="mode name must be an identifier, got 'not a name'"):
        register(BadName)
    assert law_class('pid').__name__ == 'PidLaw'


@dataclass(frozen=True, kw_only=True)
class TinyConfig:
    g: float = param(50.0, 'Extra proportional gain on the measurement', unit='V/rad', min=0.0)

    def __post_init__(self) -> None:
        if not self.g >= 0:
            msg = f'tiny.g must be >= 0, got {self.g}'
            raise ConfigError(msg)


class TinyLaw(ControlLaw):
    mode = 'tiny'
    mode_id = 900
    config_type = TinyConfig
    summary = 'PID plus an extra proportional term (test law)'
    config: TinyConfig

    def _compensate(self, y: FloatArray, mu: FloatArray, v: FloatArray) -> FloatArray:
        return -self.config.g * y


@pytest.fixture
def tiny() -> Iterator[type[TinyLaw]]:
    law_class('pid')  # load the file-based laws first
    register(TinyLaw)
    try:
        yield TinyLaw
    finally:
        registry._LAWS.pop(TinyLaw.mode, None)  # leave the registry as the other tests see it


def test_a_law_registered_at_runtime_works_everywhere(tiny, mirror_cls, sim) -> None:
    assert 'tiny' in modes()
    assert modes()[-1] == 'tiny'  # highest id
    config = ControllerConfig(mode='pid')
    assert config.section('tiny') == TinyConfig()
    assert any(spec.name == 'tiny.g' for spec in config.params())
    with pytest.raises(ConfigError, match=r'tiny\.g must be >= 0, got -1'):
        config.with_updates({'tiny.g': -1.0})
    # Switch pid -> tiny -> arc under a constant disturbance: the command never jumps.
    ctl = ModeSwitcher(config=config.with_updates({'tiny.g': 80.0}))
    d = np.array([0.8, -1.1])
    n = 9000
    schedule = {3000: 'tiny', 6000: 'arc'}

    def before(k: int) -> None:
        if k in schedule:
            ctl.switch(schedule[k])

    run = sim(
        ctl.step,
        mirror_cls(LoopConfig().model, LoopConfig().dt),
        n,
        d=np.broadcast_to(d, (n, 2)),
        before_step=before,
    )
    assert ctl.mode == 'arc'
    assert ctl.switches == 2
    for k in schedule:
        np.testing.assert_allclose(run.u[k - 5 : k + 200], np.broadcast_to(-d, (205, 2)), atol=1e-8)
    # Its linear model and loop analysis come from the base class too.
    law = create('tiny', loop=LoopConfig(), shape=(1,))
    pid = create('pid', loop=LoopConfig(), shape=(1,))
    d_tiny, d_pid = linearize(law).D, linearize(pid).D
    assert d_tiny[0, 0] == pytest.approx(d_pid[0, 0] - TinyConfig().g)  # c = -g y
    an = LoopAnalysis.of(law, nominal_plant(LoopConfig().model, LoopConfig().dt))
    assert an.stable
    assert an.margins().ms > 1.0
