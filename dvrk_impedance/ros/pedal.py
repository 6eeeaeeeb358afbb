"""dvrk-pedal: the dVRK console's foot pedals in simulation.

    dvrk-pedal clutch press          # /footpedals/clutch, buttons [1]
    dvrk-pedal operatorpresent tap   # pressed, then released 0.2 s later
    dvrk-pedal --serve               # hold every pedal's topic up, released (dvrk-teleop-sim)

The dVRK's scripts wait on /footpedals/NAME (sensor_msgs/Joy, buttons[0]: 1 pressed, 0
released), as the console publishes them. `clutch` and `operatorpresent` also reach our
dvrk-teleop as it listens to them (std_msgs/Bool on /console/clutch and
/console/operator_present), so one pedal serves both. A one-shot press waits (up to
--wait s) for a subscriber of its pedal, so a press is not sent to nobody; `--serve` keeps
the publishers up for a script's connection check and publishes nothing until stopped.
"""

from __future__ import annotations

import argparse
import sys
import time

from dvrk_impedance.errors import EXIT_BAD_INPUT, EXIT_FAILED

# The dVRK console's pedals (its footpedals topics); the Bool topic our teleop reads, if any.
PEDALS = {
    "clutch": "/console/clutch",
    "coag": None,
    "bicoag": None,
    "camera": None,
    "cam_minus": None,
    "cam_plus": None,
    "operatorpresent": "/console/operator_present",
}
ACTIONS = ("press", "release", "tap")
TAP = 0.2  # [s] a tap's press before its release


def joy_topic(name: str) -> str:
    return f"/footpedals/{name}"


class Pedals:
    """Publishers of some pedals on `node`: press(name, pressed) sends the Joy and the Bool."""

    def __init__(self, node, names):
        from sensor_msgs.msg import Joy
        from std_msgs.msg import Bool

        self.node, self._Joy, self._Bool = node, Joy, Bool
        self.joy = {n: node.create_publisher(Joy, joy_topic(n), 10) for n in names}
        self.console = {n: node.create_publisher(Bool, PEDALS[n], 10) for n in names if PEDALS[n]}

    def subscribers(self, name: str) -> int:
        pubs = [self.joy[name], *([self.console[name]] if name in self.console else [])]
        return sum(p.get_subscription_count() for p in pubs)

    def press(self, name: str, pressed: bool) -> None:
        msg = self._Joy(buttons=[1 if pressed else 0])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.joy[name].publish(msg)
        if name in self.console:
            self.console[name].publish(self._Bool(data=pressed))


def _spin_for(node, seconds: float, until=None) -> bool:
    """Spin `node` for up to `seconds` [s, wall]; True as soon as until() holds."""
    import rclpy

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if until is not None and until():
            return True
        rclpy.spin_once(node, timeout_sec=0.02)
    return until is None or until()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dvrk-pedal", description=__doc__.split("\n\n")[0])
    parser.add_argument("name", nargs="?", help=f"the pedal: {', '.join(PEDALS)}")
    parser.add_argument("action", nargs="?", default="tap", help="press, release or tap (tap)")
    parser.add_argument("--serve", action="store_true", help="hold every pedal's topic up")
    parser.add_argument(
        "--wait", type=float, default=10.0, help="[s] wait this long for a subscriber (10)"
    )
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if not args.serve and args.name not in PEDALS:
        print(
            f"dvrk-pedal: pedal {args.name!r} unknown (expected one of {', '.join(PEDALS)})",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    if not args.serve and args.action not in ACTIONS:
        print(
            f"dvrk-pedal: action {args.action!r} unknown (expected one of {', '.join(ACTIONS)})",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    if not 0.0 <= args.wait <= 60.0:
        print(f"dvrk-pedal: --wait {args.wait} outside [0, 60] s", file=sys.stderr)
        return EXIT_BAD_INPUT
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO if args.serve else None)
    node = rclpy.create_node("dvrk_pedals" if args.serve else f"dvrk_pedal_{args.name}")
    try:
        if args.serve:
            return _serve(node)
        pedals = Pedals(node, [args.name])
        if not _spin_for(node, args.wait, lambda: pedals.subscribers(args.name) > 0):
            print(f"dvrk-pedal: nobody listens to {joy_topic(args.name)}", file=sys.stderr)
            return EXIT_FAILED
        if args.action in ("press", "tap"):
            pedals.press(args.name, True)
        if args.action == "tap":
            _spin_for(node, TAP)
        if args.action in ("release", "tap"):
            pedals.press(args.name, False)
        _spin_for(node, 0.2)  # the messages leave before the node goes
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _serve(node) -> int:
    import signal

    stop = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    Pedals(node, list(PEDALS))
    node.get_logger().info(f"pedals up: {', '.join(joy_topic(n) for n in PEDALS)}")
    while not stop:
        _spin_for(node, 0.2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
