"""Parameters of a node, declared from the contract's specs (`fsm_msgs_py.paramspec`).

Nodes declare every parameter from its spec (description, unit, range, read-only), validate
updates in one callback that returns the core's reason on rejection, and read plain Python
values back (arrays as lists, +-1e300 as +-inf).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from fsm_msgs_py.paramspec import ParamSpec, check_value
from fsm_runtime.realtime import SPECS as REALTIME_SPECS

__all__ = ['Validator', 'declare', 'descriptor', 'from_ros', 'on_set_parameters', 'widen']

#: Parameters fsm_runtime declares on every node: no node's validator sees them.
_RUNTIME_OWNED = frozenset(s.name for s in REALTIME_SPECS)


def _ros_value(value: Any, items: str = 'float') -> Any:
    """Python value -> a value rclpy accepts with a stable type (tuples become lists)."""
    if isinstance(value, tuple):  # numeric arrays (string arrays are lists and pass as-is)
        return [int(v) for v in value] if items == 'int' else [float(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return 1e300 if value > 0 else -1e300
    return value


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ParameterDescriptor with description, unit, range and choices.

    The range goes into `additional_constraints` as text rather than into
    `floating_point_range`: rclpy enforces a numeric range before the node's callback, with
    its own generic message, and the contract is that a rejection carries the core's reason
    (e.g. why `dob.q_order` must be at least the plant's relative degree).
    """
    text = spec.description + (f' [{spec.unit}]' if spec.unit else '')
    d = ParameterDescriptor(description=text, read_only=spec.read_only)
    value = _ros_value(spec.default, spec.items)
    constraints = []
    if spec.min is not None:
        constraints.append(f'>= {spec.min:g}')
    if spec.max is not None:
        constraints.append(f'<= {spec.max:g}')
    if spec.choices:
        constraints.append('one of: ' + ', '.join(spec.choices))
    d.additional_constraints = '; '.join(constraints)
    if isinstance(value, list) and not value:
        d.type = _ARRAY[spec.items]
        d.dynamic_typing = False
    return d


_ARRAY = {
    'float': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'int': ParameterType.PARAMETER_INTEGER_ARRAY,
}


#: An integer where a double is declared: what users write (`pid.p: 100`), taken as that
#: double. rclpy itself refuses it (InvalidParameterTypeException at start-up, "Wrong
#: parameter type" on set); strings and the other types are still refused.
def _floats(values: Iterable[int]) -> list[float]:
    return [float(v) for v in values]


_WIDEN: dict[Parameter.Type, tuple[Parameter.Type, Callable[[Any], Any]]] = {
    Parameter.Type.INTEGER: (Parameter.Type.DOUBLE, float),
    Parameter.Type.INTEGER_ARRAY: (Parameter.Type.DOUBLE_ARRAY, _floats),
}
_WIDENED_TO = {
    ParameterType.PARAMETER_DOUBLE: Parameter.Type.DOUBLE,
    ParameterType.PARAMETER_DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY,
}
_TYPE_NAMES = {
    Parameter.Type.BOOL: 'bool',
    Parameter.Type.INTEGER: 'integer',
    Parameter.Type.DOUBLE: 'double',
    Parameter.Type.STRING: 'string',
    Parameter.Type.BYTE_ARRAY: 'byte array',
    Parameter.Type.BOOL_ARRAY: 'bool array',
    Parameter.Type.INTEGER_ARRAY: 'integer array',
    Parameter.Type.DOUBLE_ARRAY: 'double array',
    Parameter.Type.STRING_ARRAY: 'string array',
}


def widen(param: Parameter, declared: Parameter.Type) -> Parameter:
    """`param` as the declared double (array) type when it is an integer (array) value."""
    to = _WIDEN.get(param.type_)
    if to is None or to[0] != declared:
        return param
    return Parameter(param.name, to[0], to[1](param.value))


def _widen_on_set(node: Node) -> None:
    """Once per node: integers set on double parameters become doubles before rclpy checks."""
    if getattr(node, '_fsm_widens', False):
        return
    node._fsm_widens = True  # type: ignore[attr-defined]  # rclpy concatenates several

    def pre_set(params: list[Parameter]) -> list[Parameter]:
        out = []
        for p in params:
            declared = _WIDENED_TO.get(_declared_type(node, p.name))
            out.append(widen(p, declared) if declared is not None else p)
        return out

    node.add_pre_set_parameters_callback(pre_set)


def _declared_type(node: Node, name: str) -> int:
    try:
        return int(node.describe_parameter(name).type)
    except Exception:  # not declared: rclpy answers that itself
        return ParameterType.PARAMETER_NOT_SET


def declare(
    node: Node, specs: Iterable[ParamSpec], *, checked: Iterable[ParamSpec] = ()
) -> dict[str, Any]:
    """Declare every parameter; returns name -> value (overrides from --params-file applied).

    A value of a `checked` spec (the node's own parameters, as in `on_set_parameters`)
    outside its range or choices ends the node (SystemExit with the reason); the others are
    for the node's core config to validate, with its own reasons. An integer given for a
    double (or an integer array for a double array) is taken as that double, at start-up and
    on set; any other type mismatch ends the node with one line naming the parameter.
    """
    _widen_on_set(node)
    # rclpy keeps the --params-file values here and applies them inside declare_parameter
    overrides: dict[str, Parameter] = getattr(node, '_parameter_overrides', {})
    check = {s.name for s in checked}
    values: dict[str, Any] = {}
    for spec in specs:
        value = _ros_value(spec.default, spec.items)
        if isinstance(value, list) and not value:
            kind = (
                Parameter.Type.INTEGER_ARRAY if spec.items == 'int' else Parameter.Type.DOUBLE_ARRAY
            )
        else:
            kind = Parameter.Type.from_parameter_value(value)
        given = overrides.get(spec.name)
        if given is not None:
            given = overrides[spec.name] = widen(given, kind)
            if given.type_ != kind:
                msg = (
                    f'invalid parameter {spec.name}: expected {_TYPE_NAMES.get(kind, kind.name)}, '
                    f'got {_TYPE_NAMES.get(given.type_, given.type_.name)} {given.value!r}'
                )
                raise SystemExit(msg)
        if isinstance(value, list) and not value:
            param = node.declare_parameter(spec.name, kind, descriptor(spec))
        else:
            param = node.declare_parameter(spec.name, value, descriptor(spec))
        got = from_ros(param.value)
        # An empty array parameter reads back as None (no value yet): keep it an empty list.
        values[spec.name] = [] if got is None and isinstance(value, list) else got
        reason = check_value(spec, values[spec.name]) if spec.name in check else None
        if reason:
            msg = f'invalid parameter: {reason}'
            raise SystemExit(msg)
    return values


def from_ros(value: Any) -> Any:
    """rclpy parameter value -> plain Python (arrays become lists, 1e300 becomes inf)."""
    if value is None:
        return None
    if hasattr(value, 'tolist'):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [from_ros(v) for v in value]
    if isinstance(value, float) and abs(value) >= 1e300:
        return math.inf if value > 0 else -math.inf
    return value


Validator = Callable[[Mapping[str, Any]], str | None]


def on_set_parameters(node: Node, validate: Validator, specs: Iterable[ParamSpec] = ()) -> None:
    """Register `validate(updates) -> reason | None`; a reason rejects the whole set.

    `specs` (the node's own parameters, which no core config checks) are range-checked
    first, so `validate` only sees values within them.
    """
    checked = {s.name: s for s in specs}

    def callback(params: Sequence[Parameter]) -> SetParametersResult:
        # the runtime's own parameters (rt.*) are checked where they are declared (spin.run)
        updates = {p.name: from_ros(p.value) for p in params if p.name not in _RUNTIME_OWNED}
        if not updates:
            return SetParametersResult(successful=True)
        try:
            reason = next(
                (
                    r
                    for name, value in updates.items()
                    if name in checked and (r := check_value(checked[name], value))
                ),
                None,
            ) or validate(updates)
        except Exception as exc:
            reason = f'{type(exc).__name__}: {exc}'
        if reason:
            node.get_logger().warning(f'rejected {", ".join(updates)}: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)
