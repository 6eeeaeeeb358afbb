"""The simulator's own topics (not the arm's): /clock (simulated time), /sim/<object>/measured_cp
for each scene object, /<arm>/sim/applied_wrench (pushes at the tip, within max_applied_force
and max_applied_torque), /<arm>/sim/reset (Trigger) and /<arm>/sim/rate. Rejected sim
controls are reported on /<arm>/warning: they are test and scenario inputs, not arm commands."""

from __future__ import annotations

import numpy as np

from dvrk_impedance.bags.cdr import Template
from dvrk_impedance.ros import conversions as cv
from sim_bridge.parameters import check_push
from sim_bridge.world import CommandError


class SimControl:
    """Publishers, subscriptions and the reset service of the simulator itself."""

    def __init__(self, sim):
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64
        from std_srvs.srv import Trigger

        self.sim = sim
        node, ns, qos = sim.node, sim.ns, sim.qos
        self.pub_clock = node.create_publisher(Clock, "/clock", qos)
        self.pub_rate = node.create_publisher(Float64, f"{ns}/sim/rate", qos)
        self.pub_objects = {
            name: node.create_publisher(PoseStamped, f"/sim/{name}/measured_cp", qos)
            for name in sim.world.objects
        }
        self.sub_wrench = node.create_subscription(
            WrenchStamped, f"{ns}/sim/applied_wrench", self._on_wrench, qos
        )
        self.srv_reset = node.create_service(Trigger, f"{ns}/sim/reset", self._on_reset)
        sim.audience.watch(self.pub_clock)
        for pub in self.pub_objects.values():
            sim.audience.watch(pub)
        sim.recorded(f"{ns}/sim/applied_wrench", "geometry_msgs/msg/WrenchStamped")
        for name, pub in self.pub_objects.items():
            sim.recorded(f"/sim/{name}/measured_cp", "geometry_msgs/msg/PoseStamped", pub)
        self.clock = Template(Clock(), "rosgraph_msgs/msg/Clock")  # the time is its stamp
        self.msg_objects = {name: PoseStamped() for name in sim.world.objects}
        for msg in self.msg_objects.values():
            msg.header.frame_id = sim.frame_id
        self._WrenchStamped, self._Float64 = WrenchStamped, Float64

    def publish_state(self, t_ns: int) -> None:
        sim = self.sim
        if sim.audience.listening(self.pub_clock):
            self.pub_clock.publish(self.clock.fill(t_ns))
        objects = [n for n, pub in self.pub_objects.items() if sim.audience.listening(pub)]
        if not objects:
            return
        with sim.lock:
            poses = sim.world.object_poses()
        stamp = sim.stamp_ns(t_ns)
        for name in objects:
            msg, pub = self.msg_objects[name], self.pub_objects[name]
            cv.set_stamp(msg.header, stamp)
            cv.fill_pose(msg.pose, poses[name])
            sim.send(pub, msg)

    def publish_rate(self, rate: float) -> None:
        """Control steps per wall second."""
        self.pub_rate.publish(self._Float64(data=rate))

    def _on_wrench(self, msg) -> None:
        sim = self.sim
        sim.record(self.sub_wrench.topic_name, msg)
        if msg.header.frame_id not in ("", sim.frame_id):
            sim.warn(
                f"applied_wrench rejected: frame '{msg.header.frame_id}' is not the base frame "
                f"'{sim.frame_id}'",
                "wrench:frame",
            )
            return
        at = cv.stamp_ns(msg.header.stamp)
        try:
            with sim.lock:
                wrench = sim.world.check_wrench(cv.wrench_vector(msg.wrench))
                check_push(wrench, *sim.push_limits, "wrench")
                if at > sim.world.time_ns:  # stamped ahead: applied at that simulated time
                    sim.scheduled.append((at, wrench))
                    sim.scheduled.sort(key=lambda item: item[0])
                else:
                    sim.world.set_applied_wrench(wrench)
        except CommandError as exc:
            sim.warn(f"applied_wrench rejected: {exc}; the last one stays", f"wrench:{exc.kind}")

    def record_push(self, at: int, wrench: np.ndarray) -> None:
        """A push of the schedule parameter, into the record as if it had been sent."""
        if self.sim.recording is None:
            return
        msg = self._WrenchStamped()
        cv.set_stamp(msg.header, at)
        msg.header.frame_id = self.sim.frame_id
        cv.fill_wrench(msg.wrench, wrench)
        self.sim.record(self.sub_wrench.topic_name, msg)

    def _on_reset(self, _request, response):
        sim = self.sim
        with sim.lock:
            sim.reset_locked()
        response.success = True
        response.message = "reset to the initial state at t = 0"
        sim.log.info(response.message)
        sim.deliver()
        return response
