"""The dVRK arm's topic set (CRTK names) under /<arm>: a thin translation between messages and
the simulator's core. Measurements are stamped as `sim.stamp_ns` says; every topic nobody
listens to is skipped (`sim.listening`); measured_js is always published, and last, so the rest
of a state precedes it (in lockstep it is the state a controller answers).
"""

from __future__ import annotations

from dvrk_impedance.ros import conversions as cv


class CrtkAdapter:
    """Publishers, subscriptions and services of the dVRK arm interface for one Simulator."""

    def __init__(self, sim):
        from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
        from sensor_msgs.msg import JointState

        self.sim = sim
        node, ns, qos = sim.node, sim.ns, sim.qos
        self.pub_js = node.create_publisher(JointState, f"{ns}/measured_js", qos)
        self.pub_cp = node.create_publisher(PoseStamped, f"{ns}/measured_cp", qos)
        self.pub_cv = node.create_publisher(TwistStamped, f"{ns}/measured_cv", qos)
        self.pub_cf = node.create_publisher(WrenchStamped, f"{ns}/spatial/measured_cf", qos)
        self.sub_jf = node.create_subscription(JointState, f"{ns}/servo_jf", self._on_servo_jf, qos)
        for topic, msg_type, pub in (
            (f"{ns}/measured_js", "sensor_msgs/msg/JointState", self.pub_js),
            (f"{ns}/measured_cp", "geometry_msgs/msg/PoseStamped", self.pub_cp),
            (f"{ns}/measured_cv", "geometry_msgs/msg/TwistStamped", self.pub_cv),
            (f"{ns}/spatial/measured_cf", "geometry_msgs/msg/WrenchStamped", self.pub_cf),
            (f"{ns}/servo_jf", "sensor_msgs/msg/JointState", None),
        ):
            sim.recorded(topic, msg_type, pub)
        for pub in (self.pub_cp, self.pub_cv, self.pub_cf):
            sim.watch(pub)
        # Messages are filled in place every period: no per-period allocation of the shells.
        self.msg_js = JointState()
        self.msg_js.name = list(sim.world.joint_names)
        self.msg_cp, self.msg_cv, self.msg_cf = PoseStamped(), TwistStamped(), WrenchStamped()
        for msg in (self.msg_js, self.msg_cp, self.msg_cv, self.msg_cf):
            msg.header.frame_id = sim.frame_id

    def peers_ready(self) -> bool:
        """A servo_jf publisher and a measured_js subscriber are matched (lockstep's start)."""
        return bool(self.sub_jf.get_publisher_count() and self.pub_js.get_subscription_count())

    # --- commands -----------------------------------------------------------------------

    def _on_servo_jf(self, msg) -> None:
        self.sim.record(self.sub_jf.topic_name, msg)
        self.sim.servo_jf(msg.name, msg.effort, cv.stamp_ns(msg.header.stamp))

    # --- state --------------------------------------------------------------------------

    def publish_state(self, t_ns: int) -> None:
        sim, w = self.sim, self.sim.world
        want_cp, want_cv = sim.listening(self.pub_cp), sim.listening(self.pub_cv)
        want_cf = sim.listening(self.pub_cf)
        with sim.lock:  # one consistent sample; only what somebody listens to
            q, v, effort = w.measured_js()  # copies (index arrays)
            T = w.measured_cp() if want_cp else None
            twist = w.measured_cv() if want_cv else None
            wrench = w.measured_cf() if want_cf else None
        stamp = sim.stamp_ns(t_ns)
        if want_cp:
            cv.set_stamp(self.msg_cp.header, stamp)
            cv.fill_pose(self.msg_cp.pose, T)
            self._publish(self.pub_cp, self.msg_cp)
        if want_cv:
            cv.set_stamp(self.msg_cv.header, stamp)
            cv.fill_twist(self.msg_cv.twist, twist)
            self._publish(self.pub_cv, self.msg_cv)
        if want_cf:
            cv.set_stamp(self.msg_cf.header, stamp)
            cv.fill_wrench(self.msg_cf.wrench, wrench)
            self._publish(self.pub_cf, self.msg_cf)
        js = self.msg_js
        cv.set_stamp(js.header, stamp)
        cv.fill_joint_state(js, q, v, effort)
        self._publish(self.pub_js, js)

    def _publish(self, pub, msg) -> None:
        pub.publish(msg)
        self.sim.record(pub, msg)
