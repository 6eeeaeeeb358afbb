"""The ROS side of `dvrk_impedance.parameter_spec`: declare a node's specs, and ParameterValue
messages to and from Python values (the one conversion, `parameter_spec.convert`, underneath).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from dvrk_impedance.parameter_spec import Spec, Type, convert

_FIELDS = {
    Type.BOOL: "bool_value",
    Type.INTEGER: "integer_value",
    Type.DOUBLE: "double_value",
    Type.STRING: "string_value",
    Type.BOOL_ARRAY: "bool_array_value",
    Type.INTEGER_ARRAY: "integer_array_value",
    Type.DOUBLE_ARRAY: "double_array_value",
    Type.STRING_ARRAY: "string_array_value",
}
_KNOWN = {int(t) for t in Type}


def descriptor(spec: Spec) -> ParameterDescriptor:
    """Type, description, read_only and, for scalars, the range; the full bounds (per element
    for arrays, which ROS ranges cannot express) in additional_constraints."""
    d = ParameterDescriptor(
        name=spec.name,
        type=int(spec.type),
        description=spec.description + (f" [{spec.unit}]" if spec.unit else ""),
        read_only=spec.read_only,
        additional_constraints=spec.bounds_text(),
    )
    lo, hi = spec.minimum, spec.maximum
    scalar_bounds = isinstance(lo, (int, float)) and isinstance(hi, (int, float))
    if scalar_bounds and spec.type is Type.DOUBLE:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
    elif scalar_bounds and spec.type is Type.INTEGER:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def declare(node, specs: Sequence[Spec], variant: str | None = None) -> dict:
    """Declare every spec on the node with the variant's defaults (overrides from -p and
    --params-file apply); returns name -> value, converted. An empty array is declared with
    its type and set to [] so it exists, is listed and can be set (rclpy would type an empty
    default as a byte array, and an unset parameter has no value to get; a read-only one cannot
    be set, so it stays declared and typed, unset, and reads as []). A value of the wrong
    type raises ValueError naming the parameter."""
    values = {}
    for spec in specs:
        default = spec.default_for(variant)
        d = descriptor(spec)
        try:
            if isinstance(default, list) and not default:
                param = node.declare_parameter(spec.name, Parameter.Type(int(spec.type)), d)
                if param.value is None and spec.read_only:  # cannot be set: [] it stays
                    values[spec.name] = []
                    continue
                if param.value is None:
                    empty = Parameter(spec.name, Parameter.Type(int(spec.type)), [])
                    node.set_parameters([empty])
                    param = node.get_parameter(spec.name)
            else:
                param = node.declare_parameter(spec.name, default, d)
        except InvalidParameterTypeException as exc:
            raise ValueError(
                f"{spec.name}: expected a {spec.type.label} (e.g. {default!r}): {exc}"
            ) from None
        except InvalidParameterValueException as exc:  # outside the descriptor's range
            raise ValueError(_range_reason(spec, str(exc))) from None
        values[spec.name] = convert(spec.name, spec.type, param.value)
    return values


def _range_reason(spec: Spec, message: str) -> str:
    """Our own reason (with the unit and bound) for a value rclpy refused as out of range;
    rclpy's message carries the value as text only."""
    found = re.search(r"Invalid parameter value \((.*?)\) for parameter", message)
    try:
        spec.check(float(found.group(1)) if found else None)
    except (TypeError, ValueError) as reason:
        return str(reason)
    return f"{spec.name}: {message}"


def to_parameter_value(name: str, kind: Type, value) -> ParameterValue:
    """A ParameterValue of type `kind` holding `value` (converted; ValueError naming `name`)."""
    pv = ParameterValue(type=int(kind))
    setattr(pv, _FIELDS[kind], convert(name, kind, value))
    return pv


def from_parameter_value(pv: ParameterValue):
    """The Python value a ParameterValue holds (None when not set)."""
    if pv.type == ParameterType.PARAMETER_NOT_SET or pv.type not in _KNOWN:
        return None
    value = getattr(pv, _FIELDS[Type(pv.type)])
    return list(value) if Type(pv.type).is_array else value
