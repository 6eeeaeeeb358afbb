"""dvrk-gains NODE [name:=value ... | name ...]: set parameters on a running node through the
standard SetParameters service (there is no `ros2 param` here) and print what it answered.

Values are YAML: `stiffness:=[400, 400, 400, 20, 20, 20]`, `mode:=impedance`,
`damping_ratio:=1`, `damping:=[]`. Each value is converted to the type the node declared for
it (its parameter descriptor, which the node fills from its parameter table), so an integer
written for a double is sent as a double. Names alone print those parameters' values; nothing
after NODE prints every parameter. All assignments go in one atomic request: the node accepts
all of them or none, and says why it refused. ROS arguments go after --ros-args.
"""

from __future__ import annotations

import argparse
import sys

import yaml


def _numbers(value):
    """YAML 1.1 reads 1e300 (no dot) as text: read such text as the number it is."""
    if isinstance(value, list):
        return [_numbers(v) for v in value]
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def parse_assignment(text: str) -> tuple[str, object]:
    """'name:=value' -> (name, YAML-decoded value)."""
    name, sep, raw = text.partition(":=")
    if not sep or not name:
        raise ValueError(f"expected name:=value, got {text!r}")
    try:
        return name, _numbers(yaml.safe_load(raw))
    except yaml.YAMLError as exc:
        raise ValueError(f"{name}: cannot read value {raw!r}: {exc}") from None


class Remote:
    """The parameter services of one node, called from our own node."""

    def __init__(self, node, target: str, timeout: float):
        self.node, self.target, self.timeout = node, target, timeout

    def call(self, srv_type, suffix, request):
        import rclpy

        name = f"{self.target}/{suffix}"
        client = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise TimeoutError(f"no node {self.target} answers {name} within {self.timeout} s")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=self.timeout)
        if not future.done():
            raise TimeoutError(f"{name} did not answer within {self.timeout} s")
        return future.result()

    def names(self) -> list[str]:
        from rcl_interfaces.srv import ListParameters

        return list(
            self.call(ListParameters, "list_parameters", ListParameters.Request()).result.names
        )

    def check_known(self, names) -> None:
        known = self.names()
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(
                f"{self.target} has no parameter {', '.join(unknown)} (it has: {', '.join(known)})"
            )

    def values(self, names):
        from rcl_interfaces.srv import GetParameters

        from dvrk_impedance.ros.declare import from_parameter_value

        values = self.call(GetParameters, "get_parameters", GetParameters.Request(names=names))
        if len(values.values) != len(names):
            raise ValueError(
                f"{self.target} returned {len(values.values)} values for {len(names)} names"
            )
        return [from_parameter_value(pv) for pv in values.values]

    def types(self, names):
        from rcl_interfaces.srv import DescribeParameters

        from dvrk_impedance.parameter_spec import Type

        request = DescribeParameters.Request(names=names)
        descriptors = self.call(DescribeParameters, "describe_parameters", request).descriptors
        known = {int(t) for t in Type}
        types = []
        for name, d in zip(names, descriptors, strict=True):
            if d.type not in known:
                raise ValueError(f"{self.target}: parameter {name} has no declared type")
            types.append(Type(d.type))
        return types

    def set_atomically(self, assignments):
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParametersAtomically

        from dvrk_impedance.ros.declare import to_parameter_value

        names = [n for n, _ in assignments]
        types = self.types(names)
        params = [
            Parameter(name=n, value=to_parameter_value(n, t, v))
            for (n, v), t in zip(assignments, types, strict=True)
        ]
        request = SetParametersAtomically.Request(parameters=params)
        return self.call(SetParametersAtomically, "set_parameters_atomically", request).result


def main(argv=None) -> int:
    import rclpy

    argv = sys.argv[1:] if argv is None else list(argv)
    # ROS arguments only after --ros-args: rclpy would read name:=value as a remap rule.
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    own, ros = argv[:split], argv[split:]
    parser = argparse.ArgumentParser(
        prog="dvrk-gains", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("node", help="node name, e.g. dvrk_controller or /MTMR/dvrk_controller")
    parser.add_argument(
        "assignments", nargs="*", metavar="name:=value | name", help="set, or print one value"
    )
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the node")
    args = parser.parse_args(own)
    shown = [a for a in args.assignments if ":=" not in a]
    try:
        assignments = [parse_assignment(a) for a in args.assignments if ":=" in a]
        if shown and assignments:
            raise ValueError("give names to print or name:=value to set, not both")
    except ValueError as exc:
        print(f"dvrk-gains: {exc}", file=sys.stderr)
        return 2
    target = args.node if args.node.startswith("/") else f"/{args.node}"

    rclpy.init(args=["dvrk-gains", *ros])
    node = rclpy.create_node("dvrk_gains")
    remote = Remote(node, target, args.timeout)
    try:
        if not assignments:
            if shown:
                remote.check_known(shown)
            names = shown or remote.names()
            for name, value in zip(names, remote.values(names), strict=True):
                print(f"{name}: {value}")
            return 0
        remote.check_known([n for n, _ in assignments])
        result = remote.set_atomically(assignments)
        if not result.successful:
            names = ", ".join(n for n, _ in assignments)
            print(f"dvrk-gains: {target} rejected {names}: {result.reason}", file=sys.stderr)
            return 1
        for n, v in assignments:
            print(f"{target}: {n} = {v}")
        return 0
    except (TimeoutError, ValueError) as exc:
        print(f"dvrk-gains: {exc}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
