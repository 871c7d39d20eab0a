"""The controller's complete configuration and bumpless switching between modes.

`ControllerConfig` is what the controller node exposes as parameters: the shared loop
(`dt`, `command_limit`, `model.*`, `velocity.*`, `feedback.*`, `pid.*`), the active `mode`
and one section per registered law (`dob.*`, `arc.*`, ...). `ModeSwitcher` runs the active
law and replaces it -- on a mode switch or any parameter change -- by a new law that takes
over the old one's state (`ControlLaw.handover` / `accept`), effective from the next sample.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fsm_control.base import ControlLaw, Handover, NoConfig
from fsm_control.config import LoopConfig
from fsm_control.errors import ConfigError, ControlError
from fsm_control.feedforward import Feedforward, FeedforwardConfig
from fsm_control.registry import law_class, modes
from fsm_msgs_py.paramspec import ParamSpec, flatten, replace_dotted


def default_sections() -> Mapping[str, Any]:
    """Default config of every registered law that has parameters."""
    sections = {}
    for mode in modes():
        cls = law_class(mode).config_type
        if cls is not NoConfig:
            sections[mode] = cls()
    return sections


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Active mode, shared loop and every law's section."""

    mode: str = 'pid'
    loop: LoopConfig = LoopConfig()
    sections: Mapping[str, Any] = field(default_factory=default_sections)
    #: The accelerometer feedforward added to whichever law runs (`fsm_control.feedforward`).
    feedforward: FeedforwardConfig = FeedforwardConfig()

    def __post_init__(self) -> None:
        cls = law_class(self.mode)  # raises UnknownModeError with the list of modes
        merged = dict(default_sections())
        merged.update(self.sections)
        for name, section in merged.items():
            expected = law_class(name).config_type
            if not isinstance(section, expected):
                msg = (
                    f'section {name!r} must be a {expected.__name__}, got {type(section).__name__}'
                )
                raise ConfigError(msg)
        object.__setattr__(self, 'sections', merged)
        # Combinations of the shared loop and each law (e.g. a Q cutoff above Nyquist) are
        # checked for every mode, not only the active one, so a later switch cannot fail.
        for name, section in merged.items():
            law_class(name).check(self.loop, section)
        cls.check(self.loop, self.section(self.mode))

    def section(self, mode: str) -> Any:
        """The config of `mode`'s own section (NoConfig if it has none)."""
        return self.sections.get(mode, NoConfig())

    def params(self) -> Iterator[ParamSpec]:
        """Every parameter, named by dotted path, with this config's value as its default."""
        yield ParamSpec(
            name='mode',
            default=self.mode,
            description='Active control law, switched bumplessly',
            choices=modes(),
        )
        yield from flatten(self.loop)
        for name, section in self.sections.items():
            yield from flatten(section, prefix=f'{name}.')
        yield from flatten(self.feedforward, prefix='feedforward.')

    def with_updates(self, updates: Mapping[str, Any]) -> ControllerConfig:
        """A new, validated config with dotted-name updates; raises ConfigError (reason)."""
        mode = self.mode
        loop_updates: dict[str, Any] = {}
        section_updates: dict[str, dict[str, Any]] = {}
        ff_updates: dict[str, Any] = {}
        loop_names = {f.name for f in dataclasses.fields(LoopConfig)}
        for key, value in updates.items():
            if key == 'mode':
                mode = str(value)
                continue
            head, _, rest = key.partition('.')
            if head == 'feedforward' and rest:
                ff_updates[rest] = tuple(value) if isinstance(value, list) else value
                continue
            if head in loop_names:
                current = getattr(self.loop, head)
                grouped = not rest and dataclasses.is_dataclass(current)
                if grouped and not isinstance(value, type(current)):
                    msg = f'{key!r} is a group of parameters: set {key}.<name>'
                    raise ConfigError(msg)
                loop_updates[key] = value
            elif head in self.sections and rest:
                section_updates.setdefault(head, {})[rest] = value
            else:
                msg = f'unknown controller parameter {key!r}'
                raise ConfigError(msg)
        try:
            loop = replace_dotted(self.loop, loop_updates) if loop_updates else self.loop
            sections = dict(self.sections)
            for head, sub in section_updates.items():
                sections[head] = replace_dotted(sections[head], sub)
            ff = replace_dotted(self.feedforward, ff_updates) if ff_updates else self.feedforward
        except ConfigError:
            raise
        except (TypeError, KeyError, ValueError, AttributeError) as exc:
            raise ConfigError(str(exc).strip('"')) from exc
        return ControllerConfig(mode=mode, loop=loop, sections=sections, feedforward=ff)


class ModeSwitcher:
    """Runs the active law; `configure` swaps it bumplessly, effective from the next step."""

    def __init__(
        self, *, config: ControllerConfig, shape: tuple[int, ...] = (2,), compiled: bool = False
    ) -> None:
        self.shape = shape
        self.config = config
        #: Laws that have a compiled step take it (`ControlLaw.use_compiled`), now and after
        #: every switch; the others run numpy.
        self.compiled = compiled
        self.law: ControlLaw = self._new_law(config)
        self.feedforward = Feedforward(config=config.feedforward, loop=config.loop, shape=shape)
        self.switches = 0

    @property
    def mode(self) -> str:
        """Active mode."""
        return self.config.mode

    def step(
        self,
        measured: ArrayLike,
        reference: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
        accel: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """One control period with the active law and feedforward.

        `accel` is the accelerometer reading [m/s^2] of this sample (None: none); it is used
        only while `feedforward.mode` is not none.
        """
        ff = self.feedforward
        if not ff.active:
            return self.law.step(measured, reference, velocity)
        u_ff = ff.step(accel, measured)
        u = self.law.step(measured, reference, velocity, feedforward=u_ff)
        ff.after_command(self.law.command, self.law.saturated)
        return u

    def use_compiled(self) -> None:
        """Take the compiled step from the next sample on (this law and every later one),
        on the same states: nothing else changes (`ControlLaw.use_compiled`)."""
        self.compiled = True
        if self.law.compiled and not self.law.uses_compiled:
            self.law.use_compiled()

    def _new_law(self, config: ControllerConfig) -> ControlLaw:
        law = law_class(config.mode)(
            loop=config.loop, config=config.section(config.mode), shape=self.shape
        )
        if self.compiled and law.compiled:
            law.use_compiled()
        return law

    def configure(self, config: ControllerConfig) -> None:
        """Adopt a new config (mode and/or parameters) without a bump in the command."""
        new = self._new_law(config)
        new.accept(self.law.handover())
        new.stats = self.law.stats
        if config.mode != self.config.mode:
            self.switches += 1
        self.law = new
        self.feedforward.configure(config.feedforward, config.loop)
        self.config = config

    def switch(self, mode: str) -> None:
        """Switch the control law (bumpless)."""
        self.configure(self.config.with_updates({'mode': mode}))

    def reset(self) -> None:
        """Reset the active law and the feedforward."""
        self.law.reset()
        self.feedforward.reset()

    def start_from(self, measured: ArrayLike, reference: ArrayLike, output: ArrayLike) -> None:
        """Start afresh at `measured` as if `output` had been commanded so far (bumpless).

        What a managed controller does on activation: the actuator holds `output` (0 V, or
        the command it held while inactive), and the first command continues from it instead
        of jumping to what a fresh law would command (kp * e at once). The law starts at
        rest at the measurement (no velocity or derivative kick), its add-on at rest, and the
        integrator takes the difference, as at a mode switch (`ControlLaw.accept`).
        """
        shape = self.shape
        y = np.array(np.broadcast_to(np.asarray(measured, dtype=float), shape))
        r = np.array(np.broadcast_to(np.asarray(reference, dtype=float), shape))
        u = np.array(np.broadcast_to(np.asarray(output, dtype=float), shape))
        if not (np.isfinite(y).all() and np.isfinite(r).all() and np.isfinite(u).all()):
            msg = 'start_from needs a finite measurement, reference and output'
            raise ControlError(msg)
        self.reset()

        def zeros() -> NDArray[np.float64]:
            return np.zeros(shape)

        self.law.accept(
            Handover(
                mode=self.law.mode,
                started=True,
                y_prev=y,
                r_prev=r,
                e_prev=r - y,
                v=zeros(),
                integ=zeros(),
                dstate=zeros(),
                u=u,
                u_unsat=u.copy(),
                c=zeros(),
                mu=u.copy(),
                sat=zeros(),
                disturbance=zeros(),
            )
        )


def load_compiled() -> float:
    """Import numba and load the compiled step into this process (compiled into numba's
    cache on the first use on a machine); seconds taken. Safe on a background thread: it
    touches only a law of its own, so a node can run numpy meanwhile and `use_compiled` at
    a sample boundary once this returns."""
    t0 = time.perf_counter()
    ModeSwitcher(config=ControllerConfig(mode='pid'), shape=(2,), compiled=True).step(np.zeros(2))
    return time.perf_counter() - t0
