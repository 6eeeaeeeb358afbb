"""dvrk-run's own node on a run's ROS domain: follows the simulated clock and fires the
scenario's gain changes. (A run's `waypoints` are the controller's parameters: it turns the
target in its own period, from the tip of the state it answers.)"""

from __future__ import annotations

import time

from dvrk_impedance.control.core import SPECS
from dvrk_impedance.parameter_spec import convert


def typed(name: str, value):
    """A controller parameter value of the type its table entry declares (ints for doubles
    would be refused by rclpy); ValueError naming the parameter."""
    return convert(name, SPECS[name].type, value)


# [s, simulated] run past the run's end before the nodes are stopped: the controller sends a
# state's setpoint_cp after its servo_jf, on which the simulator steps on, so a stop at the end
# itself could take the last states' setpoint_cp down with the controller (once, in a suite
# run). What the bag holds past the end is not judged (checks.trace_run).
TAIL = 0.01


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
        """Spin until the run's duration (and TAIL) of simulated time, firing events as it
        passes."""
        events = [e for e in self.run.events if "set" in e]  # pushes: the sim's wrench_schedule
        deadline = time.monotonic() + timeout
        while self.t < self.run.duration + TAIL:
            if time.monotonic() > deadline:
                raise TimeoutError(f"run {self.run.label}: simulated time stuck at {self.t:.3f} s")
            for p in processes:
                if not p.alive():
                    raise RuntimeError(f"{p.name} exited early:\n{p.log.read_text()[-2000:]}")
            while events and self.t >= events[0]["at"]:
                self.fire(events.pop(0))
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
