"""The one parameter-spec type of the suite, without rclpy.

A `ParamSpec` is one ROS parameter: name, default, description, unit, range, choices and
whether it may change at run time. Every node declares its parameters from specs
(`fsm_runtime.declare`), the parameter reference is generated from them
(`fsm_bringup.paramdoc`), and the launcher checks a user's parameter file against them. A
core package keeps its specs beside the mapping from flat names to its config (its
`parameters` module); config dataclasses carry a spec per field (`param`), so a gain is
declared once, where it is defined.

Ranges are enforced by `check_value`, not by rclpy (see `fsm_runtime.declare.descriptor`):
a rejection carries the reason in the suite's words.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Literal

__all__ = [
    'ParamSpec',
    'SpecRow',
    'check_value',
    'field_spec',
    'flatten',
    'param',
    'replace_dotted',
    'table_specs',
]

#: One row of a package's table of flat parameters: description, unit, min, max.
SpecRow = tuple[str, str, float | None, float | None]


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One ROS parameter: `min`/`max` bound numbers, `choices` strings; NaN fails a range.

    An array parameter (a tuple or list default) holds doubles unless `items` is 'int'.
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    items: Literal['float', 'int'] = 'float'

    def renamed(self, name: str, default: Any = dataclasses.MISSING) -> ParamSpec:
        """The same spec under another name (and default)."""
        if default is dataclasses.MISSING:
            return dataclasses.replace(self, name=name)
        return dataclasses.replace(self, name=name, default=default)


def check_value(spec: ParamSpec, value: Any) -> str | None:
    """Why `value` breaks the spec's range or choices (None if it does not).

    Non-numbers and bools skip the range (their type is rclpy's to check); NaN fails it.
    """
    if spec.choices and value not in spec.choices:
        return f'{spec.name} must be one of {", ".join(spec.choices)}, got {value!r}'
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if spec.min is not None and not value >= spec.min:
        return f'{spec.name} must be >= {spec.min:g}, got {value:g}'
    if spec.max is not None and not value <= spec.max:
        return f'{spec.name} must be <= {spec.max:g}, got {value:g}'
    return None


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
    """A dataclass field that is also a parameter (named after the field when flattened)."""
    spec = ParamSpec(
        name='',
        default=default,
        description=description,
        unit=unit,
        min=min,
        max=max,
        choices=choices,
        read_only=read_only,
    )
    return dataclasses.field(default=default, metadata={'param': spec})


def field_spec(cls: type, name: str) -> ParamSpec:
    """The spec of field `name` of the dataclass `cls` (its name, its declared default)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            spec = f.metadata.get('param')
            if isinstance(spec, ParamSpec):
                return spec.renamed(name)
            return ParamSpec(name=name, default=f.default, description=name)
    msg = f'{cls.__name__} has no field {name!r}'
    raise KeyError(msg)


def flatten(obj: Any, prefix: str = '') -> Iterator[ParamSpec]:
    """A (nested) config dataclass as specs named by dotted path, defaults = its values."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f'{prefix}{f.name}'
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            yield from flatten(value, prefix=f'{name}.')
            continue
        spec = f.metadata.get('param')
        if not isinstance(spec, ParamSpec):
            spec = ParamSpec(name='', default=value, description=name)
        yield spec.renamed(name, value)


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


def table_specs(
    table: Mapping[str, SpecRow], defaults: Mapping[str, Any], *, runtime: Collection[str] = ()
) -> tuple[ParamSpec, ...]:
    """Specs of a table of flat parameters, defaults by name; read-only unless in `runtime`."""
    return tuple(
        ParamSpec(
            name=name,
            default=defaults[name],
            description=desc,
            unit=unit,
            min=low,
            max=high,
            read_only=name not in runtime,
        )
        for name, (desc, unit, low, high) in table.items()
    )
