"""Parameter metadata on config dataclass fields.

Each field of a config dataclass carries its description, unit and range, so the controller
node can declare every gain as a ROS parameter with a proper descriptor without a second list
of names to keep in step.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, kw_only=True)
class ParamInfo:
    """Descriptor data of one parameter."""

    description: str
    unit: str = ''
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False


def param(
    default: Any,
    description: str,
    *,
    unit: str = '',
    min: float | None = None,
    max: float | None = None,
    choices: tuple[str, ...] = (),
    read_only: bool = False,
) -> Any:
    """A dataclass field with parameter metadata."""
    info = ParamInfo(
        description=description, unit=unit, min=min, max=max, choices=choices, read_only=read_only
    )
    return dataclasses.field(default=default, metadata={'param': info})


def param_info(cls: type, name: str) -> ParamInfo:
    """Metadata of field `name` of the dataclass `cls`."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            info = f.metadata.get('param')
            if isinstance(info, ParamInfo):
                return info
            return ParamInfo(description=name)
    msg = f'{cls.__name__} has no field {name!r}'
    raise KeyError(msg)


def iter_params(obj: Any, prefix: str = '') -> Iterator[tuple[str, Any, ParamInfo]]:
    """Flatten a (nested) config dataclass to (dotted name, value, info)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f'{prefix}{f.name}'
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            yield from iter_params(value, prefix=f'{name}.')
        else:
            info = f.metadata.get('param')
            yield name, value, info if isinstance(info, ParamInfo) else ParamInfo(description=name)


def replace_dotted(obj: Any, updates: dict[str, Any]) -> Any:
    """`dataclasses.replace` for dotted names of nested configs (validation runs on rebuild)."""
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    names = {f.name for f in dataclasses.fields(obj)}
    for key, value in updates.items():
        head, _, rest = key.partition('.')
        if head not in names:
            msg = f'{type(obj).__name__} has no parameter {key!r}'
            raise KeyError(msg)
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, sub in nested.items():
        direct[head] = replace_dotted(getattr(obj, head), sub)
    return dataclasses.replace(obj, **direct)
