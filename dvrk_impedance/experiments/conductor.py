"""dvrk-run's own node on a run's ROS domain: follows the simulated clock, fires the
scenario's gain changes and, for a run with `waypoints`, moves the target from one end of a
stroke to the other each time the tip gets there (the original work's loops: the turn-around
is when the tip reaches the end, not when a clock says so)."""

from __future__ import annotations

import time

import numpy as np

from dvrk_impedance.control.core import SPECS
from dvrk_impedance.parameter_spec import convert
from dvrk_impedance.topics import controller_servo_cp


def typed(name: str, value):
    """A controller parameter value of the type its table entry declares (ints for doubles
    would be refused by rclpy); ValueError naming the parameter."""
    return convert(name, SPECS[name].type, value)


class Conductor:
    """This process's node on the run's domain: follows /clock, fires the gain changes (the
    pushes are the simulator's, laid out in its wrench_schedule)."""

    def __init__(self, domain: int, run):
        import rclpy
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self.rclpy, self.run = rclpy, run
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("dvrk_run", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.t = -1.0
        # Best effort, depth 1: a reader that lags must never hold the lockstep back.
        self.node.create_subscription(
            Clock,
            "/clock",
            self._clock,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        self.set_client = self.node.create_client(SetParameters, "/dvrk_controller/set_parameters")
        self._SetParameters = SetParameters
        self.pending = []
        self.refused = []
        self.waypoints = Waypoints(self.node, run) if run.waypoints else None

    def _clock(self, msg):
        self.t = msg.clock.sec + msg.clock.nanosec * 1e-9

    def fire(self, event: dict) -> None:
        if "set" in event:
            from rclpy.parameter import Parameter

            params = [
                Parameter(k, value=typed(k, v)).to_parameter_msg() for k, v in event["set"].items()
            ]
            self.pending.append(
                self.set_client.call_async(self._SetParameters.Request(parameters=params))
            )

    def conduct(self, processes, timeout: float) -> None:
        """Spin until the run's duration of simulated time, firing events as it passes."""
        events = [e for e in self.run.events if "set" in e]  # pushes: the sim's wrench_schedule
        deadline = time.monotonic() + timeout
        while self.t < self.run.duration:
            if time.monotonic() > deadline:
                raise TimeoutError(f"run {self.run.label}: simulated time stuck at {self.t:.3f} s")
            for p in processes:
                if not p.alive():
                    raise RuntimeError(f"{p.name} exited early:\n{p.log.read_text()[-2000:]}")
            while events and self.t >= events[0]["at"]:
                self.fire(events.pop(0))
            if self.waypoints is not None:
                self.waypoints.advance(self.t)
            self.executor.spin_once(timeout_sec=0.02)
        for future in self.pending:
            self.executor.spin_until_future_complete(future, timeout_sec=5.0)
            for result in future.result().results if future.done() else []:
                if not result.successful:
                    self.refused.append(result.reason)

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


class Waypoints:
    """The target at one waypoint (offsets from the tip's first measured position, the first
    orientation kept) until the tip is within `band` of it, then at the next, `loops` times
    through the list; sent as servo_cp, a pose for the controller to hold."""

    def __init__(self, node, run):
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        spec = run.waypoints
        self.offsets = np.array(spec["offsets"], dtype=float)
        self.band, self.left = float(spec["band"]), int(spec.get("loops", 1)) * len(self.offsets)
        self.delay = float(spec.get("delay", 0.0))
        self.start, self.tip, self.goal, self.k = None, None, None, 0
        self.msg = PoseStamped()
        self.msg.header.frame_id = f"{run.arm}_base"
        ns = f"/{run.arm}"
        # Best effort, depth 1: a reader that lags must never hold the lockstep back.
        node.create_subscription(
            PoseStamped,
            f"{ns}/measured_cp",
            self._on_cp,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = node.create_publisher(PoseStamped, controller_servo_cp(run.arm), reliable)
        self.reached: list[float] = []  # simulated times the conductor saw the tip arrive

    def _on_cp(self, msg):
        p = msg.pose.position
        self.tip = np.array([p.x, p.y, p.z])
        if self.start is None:
            self.start = self.tip.copy()
            self.msg.pose.orientation = msg.pose.orientation

    def advance(self, t: float) -> None:
        if self.start is None or self.left == 0 or t < self.delay:
            return
        if self.goal is None and not self.pub.get_subscription_count():
            return  # the controller is not listening yet: the first goal would be lost
        if self.goal is not None and np.linalg.norm(self.tip - self.goal) > self.band:
            return
        if self.goal is not None:
            self.reached.append(t)
            self.left -= 1
            if self.left == 0:
                return
        self.goal = self.start + self.offsets[self.k % len(self.offsets)]
        self.k += 1
        p = self.msg.pose.position
        p.x, p.y, p.z = self.goal.tolist()
        self.pub.publish(self.msg)
