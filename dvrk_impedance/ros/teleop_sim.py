"""dvrk-teleop-sim: the two-arm set-up in one command. Two `dvrk-sim` processes in realtime
mode (/MTMR and /PSM1, each stamping with the ROS clock, as two real arms would), the
`dvrk-teleop` between them, the console's foot pedals (`dvrk-pedal --serve`: the dVRK's
/footpedals/* topics up for its scripts), optionally `dvrk-record` on both namespaces; with
--home both arms are enabled and homed. Ctrl-C stops everything (SIGINT to each, in reverse
order).

    dvrk-teleop-sim --home --psm-scene config/scenes/psm_box.yaml --record bags/teleop.mcap
    # then: operator present, and the MTM moves the PSM
    dvrk-pedal operatorpresent press     # also std_msgs/Bool on /console/operator_present
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from dvrk_impedance.errors import EXIT_BAD_INPUT, EXIT_FAILED
from dvrk_impedance.ros.common import simulation_environment


def commands(args) -> list[tuple[str, list[str]]]:
    """(name, command line) of each process, in start order."""
    from dvrk_impedance.executables import executable

    def sim(robot: str, arm: str, scene: str) -> list[str]:
        line = [*executable("dvrk-sim"), "--ros-args", "-p", f"robot:={robot}"]
        line += [
            "-p",
            f"arm:={arm}",
            "-p",
            "mode:=realtime",
            "-p",
            f"state_rate:={args.state_rate}",
        ]
        return line + (["-p", f"scene:={scene}"] if scene else [])

    teleop = [*executable("dvrk-teleop"), "--ros-args"]
    for item in args.param:
        teleop += ["-p", item]
    procs = [
        ("pedals", [*executable("dvrk-pedal"), "--serve"]),
        ("mtm", sim("mtm", args.mtm, args.mtm_scene)),
        ("psm", sim("psm", args.psm, args.psm_scene)),
        ("teleop", teleop + ["-p", f"mtm:={args.mtm}", "-p", f"psm:={args.psm}"]),
    ]
    if args.record:
        record = [*executable("dvrk-record"), "--namespace", f"/{args.mtm}"]
        record += ["--namespace", f"/{args.psm}", "--namespace", "/console"]
        record += ["--namespace", f"/{args.mtm}_{args.psm}", "-o", args.record, "--overwrite"]
        procs.insert(0, ("record", record))
    return procs


def home(arms: list[str], timeout: float = 30.0) -> str:
    """Enable and home each arm; '' when all are homed, else what is missing."""
    import rclpy
    from crtk_msgs.msg import OperatingState, StringStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latched = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    from rclpy.signals import SignalHandlerOptions

    # rclpy keeps its hands off the signals: Ctrl-C stays ours, for the ordered stop in main.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("dvrk_teleop_sim_home")
    states: dict[str, OperatingState] = {}
    try:
        pubs = {a: node.create_publisher(StringStamped, f"/{a}/state_command", 10) for a in arms}
        for a in arms:
            node.create_subscription(
                OperatingState,
                f"/{a}/operating_state",
                lambda m, a=a: states.__setitem__(a, m),
                latched,
            )
        deadline, sent = time.monotonic() + timeout, 0.0
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            if all(a in states and states[a].is_homed and not states[a].is_busy for a in arms):
                return ""
            if time.monotonic() - sent > 5.0:  # (re)send: a fresh subscription may miss one
                for a in arms:
                    if a in states and not states[a].is_homed and not states[a].is_busy:
                        pubs[a].publish(StringStamped(string="home"))
                sent = time.monotonic()
        return ", ".join(
            f"{a} {states[a].state if a in states else 'silent'}"
            for a in arms
            if not (a in states and states[a].is_homed)
        )
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def stop_all(procs: list, timeout: float = 15.0) -> None:
    """SIGINT each process, last started first, then wait for all within one timeout; SIGKILL
    what is left (a hung one must not keep the others running)."""
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            time.sleep(0.2)  # the teleop lets go before the arms stop
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dvrk-teleop-sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--mtm", default="MTMR", help="MTM namespace (MTMR)")
    parser.add_argument("--psm", default="PSM1", help="PSM namespace (PSM1)")
    parser.add_argument("--mtm-scene", default="", help="scene YAML for the MTM's simulator")
    parser.add_argument("--psm-scene", default="", help="scene YAML for the PSM's simulator")
    parser.add_argument("--record", default="", help="record both arms into this MCAP bag")
    parser.add_argument(
        "--state-rate",
        type=float,
        default=200.0,
        help="the simulators' state rate [Hz] (200; the real arms publish at 100 Hz)",
    )
    parser.add_argument("--home", action="store_true", help="enable and home both arms")
    parser.add_argument(
        "-p", "--param", action="append", default=[], help="teleop parameter NAME:=VALUE"
    )
    args = parser.parse_args(argv)
    os.environ.update(simulation_environment())  # this process's own participant too
    for scene in (args.mtm_scene, args.psm_scene):
        if scene and not os.path.isfile(scene):
            print(f"dvrk-teleop-sim: scene file {scene} not found", file=sys.stderr)
            return EXIT_BAD_INPUT
    procs = []
    stop = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    try:
        for name, line in commands(args):
            procs.append((name, subprocess.Popen(line, start_new_session=True)))
        if args.home:
            missing = home([args.mtm, args.psm])
            if missing:
                print(f"dvrk-teleop-sim: not homed: {missing}", file=sys.stderr)
                return EXIT_FAILED
            print(f"dvrk-teleop-sim: {args.mtm} and {args.psm} enabled and homed", flush=True)
        while not stop and all(p.poll() is None for _, p in procs):
            time.sleep(0.2)
    finally:
        stop_all([p for _, p in procs])
    died = [f"{n} ({p.returncode})" for n, p in procs if p.returncode not in (0, -2)]
    if died:
        print(f"dvrk-teleop-sim: exited with errors: {', '.join(died)}", file=sys.stderr)
        return EXIT_FAILED
    return 0


if __name__ == "__main__":
    sys.exit(main())
