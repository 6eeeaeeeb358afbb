"""dvrk-gains NODE name:=value ...: set parameters on a running node through the standard
SetParameters service (there is no `ros2 param` here) and print what the node answered.

Values are YAML: `stiffness:=[400, 400, 400, 20, 20, 20]`, `mode:=impedance`,
`damping_ratio:=1`. Each value is converted to the type the node declared for it (an integer
written for a double parameter is sent as a double). With no assignment, prints the values.
All assignments go in one atomic request: the node accepts all of them or none.
"""

from __future__ import annotations

import argparse
import sys

import yaml
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

_FIELDS = {
    ParameterType.PARAMETER_BOOL: "bool_value",
    ParameterType.PARAMETER_INTEGER: "integer_value",
    ParameterType.PARAMETER_DOUBLE: "double_value",
    ParameterType.PARAMETER_STRING: "string_value",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
    ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
}


def parse_assignment(text: str) -> tuple[str, object]:
    """'name:=value' -> (name, YAML-decoded value)."""
    name, sep, raw = text.partition(":=")
    if not sep or not name:
        raise ValueError(f"expected name:=value, got {text!r}")
    try:
        return name, yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ValueError(f"{name}: cannot read value {raw!r}: {exc}") from None


def to_parameter_value(name: str, value, declared: int) -> ParameterValue:
    """A ParameterValue of the declared type, or ValueError naming the parameter."""
    pv = ParameterValue(type=declared)
    try:
        if declared == ParameterType.PARAMETER_DOUBLE:
            if isinstance(value, bool):
                raise TypeError
            pv.double_value = float(value)
        elif declared == ParameterType.PARAMETER_INTEGER:
            if isinstance(value, bool) or float(value) != int(value):
                raise TypeError
            pv.integer_value = int(value)
        elif declared == ParameterType.PARAMETER_BOOL:
            if not isinstance(value, bool):
                raise TypeError
            pv.bool_value = value
        elif declared == ParameterType.PARAMETER_STRING:
            pv.string_value = str(value)
        elif declared == ParameterType.PARAMETER_DOUBLE_ARRAY:
            values = [] if value is None else list(value)
            if any(isinstance(v, bool) for v in values):
                raise TypeError
            pv.double_array_value = [float(v) for v in values]
        elif declared == ParameterType.PARAMETER_INTEGER_ARRAY:
            pv.integer_array_value = [int(v) for v in ([] if value is None else value)]
        elif declared == ParameterType.PARAMETER_STRING_ARRAY:
            pv.string_array_value = [str(v) for v in ([] if value is None else value)]
        elif declared == ParameterType.PARAMETER_BOOL_ARRAY:
            pv.bool_array_value = [bool(v) for v in ([] if value is None else value)]
        else:
            raise ValueError(f"{name}: the node has no such parameter")
    except (TypeError, ValueError) as exc:
        if "no such parameter" in str(exc):
            raise
        kind = _FIELDS[declared].replace("_value", "").replace("_", " ")
        raise ValueError(f"{name}: expected a {kind}, got {value!r}") from None
    return pv


def from_parameter_value(pv: ParameterValue):
    field = _FIELDS.get(pv.type)
    if field is None:
        return None
    value = getattr(pv, field)
    return list(value) if field.endswith("array_value") else value


def main(argv=None) -> int:
    import rclpy
    from rcl_interfaces.srv import (
        GetParameters,
        GetParameterTypes,
        ListParameters,
        SetParametersAtomically,
    )

    parser = argparse.ArgumentParser(
        prog="dvrk-gains", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("node", help="node name, e.g. dvrk_controller or /MTMR/dvrk_controller")
    parser.add_argument("assignments", nargs="*", metavar="name:=value")
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the node")
    args = parser.parse_args(argv)
    try:
        assignments = [parse_assignment(a) for a in args.assignments]
    except ValueError as exc:
        print(f"dvrk-gains: {exc}", file=sys.stderr)
        return 2
    node_name = args.node if args.node.startswith("/") else f"/{args.node}"

    rclpy.init()
    node = rclpy.create_node("dvrk_gains")

    def call(srv_type, suffix, request):
        client = node.create_client(srv_type, f"{node_name}/{suffix}")
        if not client.wait_for_service(timeout_sec=args.timeout):
            raise TimeoutError(
                f"no node {node_name} answers {node_name}/{suffix} within {args.timeout} s"
            )
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
        if not future.done():
            raise TimeoutError(f"{node_name}/{suffix} did not answer within {args.timeout} s")
        return future.result()

    try:
        if not assignments:
            names = call(ListParameters, "list_parameters", ListParameters.Request()).result.names
            values = call(
                GetParameters, "get_parameters", GetParameters.Request(names=names)
            ).values
            for name, pv in zip(names, values, strict=True):
                print(f"{name}: {from_parameter_value(pv)}")
            return 0
        names = [n for n, _ in assignments]
        types = call(
            GetParameterTypes, "get_parameter_types", GetParameterTypes.Request(names=names)
        ).types
        params = [
            Parameter(name=n, value=to_parameter_value(n, v, t))
            for (n, v), t in zip(assignments, types, strict=True)
        ]
        result = call(
            SetParametersAtomically,
            "set_parameters_atomically",
            SetParametersAtomically.Request(parameters=params),
        ).result
        if not result.successful:
            print(
                f"dvrk-gains: {node_name} rejected {', '.join(names)}: {result.reason}",
                file=sys.stderr,
            )
            return 1
        for n, v in assignments:
            print(f"{node_name}: {n} = {v}")
        return 0
    except (TimeoutError, ValueError) as exc:
        print(f"dvrk-gains: {exc}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
