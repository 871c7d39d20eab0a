"""Registry of control modes: adding a law is adding a file to `fsm_control/laws/`."""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any, TypeVar

from fsm_control.base import ControlLaw
from fsm_control.config import LoopConfig
from fsm_control.errors import ConfigError, UnknownModeError

_LAWS: dict[str, type[ControlLaw]] = {}
_loaded = False
L = TypeVar('L', bound=type[ControlLaw])


def register(cls: L) -> L:
    """Class decorator: make a law available under its `mode`."""
    mode = cls.mode
    if not mode.isidentifier():
        msg = f'mode name must be an identifier, got {mode!r}'
        raise ConfigError(msg)
    for other in _LAWS.values():
        if other is not cls and (other.mode == mode or other.mode_id == cls.mode_id):
            msg = f'{cls.__name__} clashes with {other.__name__} (mode {mode!r}, id {cls.mode_id})'
            raise ConfigError(msg)
    _LAWS[mode] = cls
    return cls


def _load() -> None:
    global _loaded
    if _loaded:
        return
    import fsm_control.laws as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        importlib.import_module(f'{pkg.__name__}.{info.name}')
    _loaded = True


def modes() -> tuple[str, ...]:
    """Registered modes, in mode-id order."""
    _load()
    return tuple(sorted(_LAWS, key=lambda m: _LAWS[m].mode_id))


def law_class(mode: str) -> type[ControlLaw]:
    """The law registered as `mode`."""
    _load()
    try:
        return _LAWS[mode]
    except KeyError:
        msg = f'unknown mode {mode!r}; available modes: {", ".join(modes())}'
        raise UnknownModeError(msg) from None


def mode_for_id(mode_id: int) -> str:
    """Inverse of `mode_id`."""
    for mode in modes():
        if _LAWS[mode].mode_id == mode_id:
            return mode
    msg = f'no mode has id {mode_id}'
    raise UnknownModeError(msg)


def create(
    mode: str, *, loop: LoopConfig, config: Any = None, shape: tuple[int, ...] = (2,)
) -> ControlLaw:
    """Instantiate the law of `mode`."""
    return law_class(mode)(loop=loop, config=config, shape=shape)
