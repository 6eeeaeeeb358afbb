"""What the CRTK adapter publishes: one state per period (measured_*, setpoint_*, local/*,
jacobians, gripper), operating_state and goal_reached. Messages are filled in place."""

from __future__ import annotations

import threading

import numpy as np

from dvrk_impedance.bags.cdr import Template
from dvrk_impedance.ros import conversions as cv

# What a recording holds of ours (setpoint_cp is recorded as it arrives: in effort mode, the
# controller's); the rest is published only to subscribers.
RECORDED = ("measured_js", "measured_cp", "measured_cv", "spatial/measured_cf", "goal_reached")
GRIPPER_RANGE = (0.0, np.radians(60.0))  # [rad] the MTM gripper's travel
TEMPLATED = (
    "measured_js",
    "measured_cp",
    "local/measured_cp",
    "measured_cv",
    "spatial/measured_cf",
    "body/measured_cf",
)


def _body(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(6,) [linear; angular] from base axes to the tip's axes (R: tip orientation)."""
    return np.concatenate((R.T @ x[:3], R.T @ x[3:]))


class StatePublisher:
    """The publishers of the CRTK adapter and `publish_state`."""

    def __init__(self, sim):
        from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64MultiArray

        self.sim = sim
        # A command (executor thread) and a move's end (physics thread) both report the state:
        # read and sent as one (filling one message), or a stale read could be sent last and
        # stay the latched state.
        self._state_lock = threading.Lock()
        self._state_ns = 0  # [ns] simulated time of the state sent last
        node, ns, qos = sim.node, sim.ns, sim.qos
        self._Bool = Bool
        topics = {
            "measured_js": JointState,
            "setpoint_js": JointState,
            "measured_cp": PoseStamped,
            "setpoint_cp": PoseStamped,
            "local/measured_cp": PoseStamped,
            "local/setpoint_cp": PoseStamped,
            "measured_cv": TwistStamped,
            "body/measured_cf": WrenchStamped,
            "spatial/measured_cf": WrenchStamped,
            "body/jacobian": Float64MultiArray,
            "spatial/jacobian": Float64MultiArray,
            "goal_reached": Bool,
        }
        self.gripper_range = GRIPPER_RANGE
        self.gripper = 0.0
        self.has_gripper = sim.world.robot.name.lower().startswith("mtm") or sim.arm.startswith(
            "MTM"
        )
        if self.has_gripper:
            topics["gripper/measured_js"] = JointState
        # A PSM's jaw: also alone on jaw/measured_js and jaw/setpoint_js, as the dVRK's.
        self.jaw = None if sim.core.jaw is None else sim.core.jaw.k
        if self.jaw is not None:
            topics["jaw/measured_js"] = topics["jaw/setpoint_js"] = JointState
        self.pubs = {t: node.create_publisher(m, f"{ns}/{t}", qos) for t, m in topics.items()}
        self.msgs = {t: m() for t, m in topics.items() if m is not Bool}
        for msg in self.msgs.values():
            if hasattr(msg, "header"):
                msg.header.frame_id = sim.frame_id
        for topic in ("measured_js", "setpoint_js"):
            self.msgs[topic].name = list(sim.world.joint_names)
        n = len(sim.world.joint_names)
        self.msgs["measured_js"].position = self.msgs["measured_js"].velocity = [0.0] * n
        self.msgs["measured_js"].effort = [0.0] * n
        # The period's measurements as CDR templates (fixed layouts): per state only the stamp
        # and the doubles are written, published and recorded as bytes (no message built).
        self.templates = {
            t: Template(self.msgs.pop(t), _type_name(topics[t])) for t in TEMPLATED if t in topics
        }
        if self.has_gripper:
            self.msgs["gripper/measured_js"].name = ["gripper"]
        if self.jaw is not None:
            self.msgs["jaw/measured_js"].name = self.msgs["jaw/setpoint_js"].name = ["jaw"]
        self.pub_js = self.pubs["measured_js"]
        self._generation, self._topics = -1, set()
        for topic, pub in self.pubs.items():
            if topic not in ("measured_js", "goal_reached"):
                sim.audience.watch(pub)
            if topic in RECORDED:
                sim.recorded(f"{ns}/{topic}", _type_name(topics[topic]), pub)

    # --- one state ----------------------------------------------------------------------

    def _sample(self, want) -> dict:
        """One consistent sample of what somebody listens to (under the sim's lock)."""
        sim, w, core = self.sim, self.sim.world, self.sim.core
        s = {}
        with sim.lock:
            s["js"] = w.measured_js()  # copies (index arrays)
            if want("measured_cp", "local/measured_cp", "body/measured_cf", "body/jacobian"):
                s["cp"] = w.measured_cp()
            if want("measured_cv"):
                s["cv"] = w.measured_cv()
            if want("body/measured_cf", "spatial/measured_cf"):
                s["cf"] = w.measured_cf()
            want_setpoint = want("setpoint_js", "setpoint_cp", "local/setpoint_cp")
            setpoint = core.setpoint_js() if want_setpoint else None
            if setpoint is not None and want("setpoint_js"):
                s["setpoint_js"] = setpoint
            if setpoint is not None and want("setpoint_cp", "local/setpoint_cp"):
                s["setpoint_cp"] = core.robot.forward_kinematics(setpoint[0])
            if want("body/jacobian", "spatial/jacobian"):
                s["J"] = core.robot.jacobian(s["js"][0])
            if self.jaw is not None and want("jaw/setpoint_js"):
                s["jaw_setpoint"] = core.jaw_setpoint_js()
        return s

    def _listened(self) -> set[str]:
        audience = self.sim.audience
        ids = audience.listened()
        if audience.generation != self._generation:
            self._generation = audience.generation
            self._topics = {t for t, pub in self.pubs.items() if id(pub) in ids}
        return self._topics

    def publish_state(self, t_ns: int) -> None:
        sim, msgs = self.sim, self.msgs
        listened = self._listened()

        def want(*topics):
            return any(t in listened for t in topics)

        if listened:
            s = self._sample(want)
        else:  # the lockstep hot path: measured_js only
            with sim.lock:
                s = {"js": sim.world.measured_js()}
        stamp = sim.stamp_ns(t_ns)
        for topic in listened:
            msg = msgs.get(topic)
            if msg is not None and hasattr(msg, "header"):
                cv.set_stamp(msg.header, stamp)
        if "cp" in s:
            pose = cv.pose_values(s["cp"])
            for topic in ("measured_cp", "local/measured_cp"):
                if topic in listened:
                    self._publish_values(topic, stamp, pose)
        if "setpoint_cp" in s:
            for topic in ("setpoint_cp", "local/setpoint_cp"):
                if topic in listened:
                    cv.fill_pose(msgs[topic].pose, s["setpoint_cp"])
                    self._publish(topic)
        if "cv" in s and "measured_cv" in listened:
            self._publish_values("measured_cv", stamp, s["cv"])
        if "cf" in s:
            self._wrenches(listened, s, stamp)
        if "J" in s:
            self._jacobians(listened, s)
        if "setpoint_js" in s:
            cv.fill_joint_state(msgs["setpoint_js"], *s["setpoint_js"])
            self._publish("setpoint_js")
        if self.has_gripper and "gripper/measured_js" in listened:
            cv.fill_joint_state(msgs["gripper/measured_js"], [self.gripper], [0.0], [0.0])
            self._publish("gripper/measured_js")
        if self.jaw is not None and "jaw/measured_js" in listened:
            k = self.jaw
            cv.fill_joint_state(msgs["jaw/measured_js"], *(x[k : k + 1] for x in s["js"]))
            self._publish("jaw/measured_js")
        if s.get("jaw_setpoint") is not None:
            cv.fill_joint_state(msgs["jaw/setpoint_js"], *s["jaw_setpoint"])
            self._publish("jaw/setpoint_js")
        self._publish_values("measured_js", stamp, *s["js"])

    def _wrenches(self, listened, s, stamp: int) -> None:
        if "spatial/measured_cf" in listened:
            self._publish_values("spatial/measured_cf", stamp, s["cf"])
        if "body/measured_cf" in listened:
            self._publish_values("body/measured_cf", stamp, _body(s["cp"][:3, :3], s["cf"]))

    def _jacobians(self, listened, s) -> None:
        J = s["J"]
        if "spatial/jacobian" in listened:
            cv.fill_matrix(self.msgs["spatial/jacobian"], J)
            self._publish("spatial/jacobian")
        if "body/jacobian" in listened:
            R = s["cp"][:3, :3]
            cv.fill_matrix(self.msgs["body/jacobian"], np.vstack((R.T @ J[:3], R.T @ J[3:])))
            self._publish("body/jacobian")

    def _publish(self, topic: str) -> None:
        self.sim.send(self.pubs[topic], self.msgs[topic])

    def _publish_values(self, topic: str, stamp: int, *runs) -> None:
        """A templated topic: its bytes at `stamp` [ns] with these float64 runs."""
        self.sim.send(self.pubs[topic], self.templates[topic].fill(stamp, *runs))

    # --- events -------------------------------------------------------------------------

    def publish_goal_reached(self, reached: bool) -> None:
        msg = self._Bool(data=bool(reached))
        self.pubs["goal_reached"].publish(msg)
        self.sim.record(self.pubs["goal_reached"], msg)

    def publish_operating_state(self, t_ns: int | None = None) -> None:
        """The arm's state, stamped with t_ns [ns], the simulated time of its change (now
        if None)."""
        pub = getattr(self, "pub_state", None)
        if pub is None:
            return
        core, msg = self.sim.core, self.msg_state
        with self._state_lock:
            with self.sim.lock:
                msg.state = core.state.value
                msg.is_homed, msg.is_busy = bool(core.is_homed), bool(core.is_busy)
                now = self.sim.world.time_ns
            # Never before the state sent last (read later, it is the newer: the latched
            # stream stays in time order), unless a reset took the clock back since.
            t_ns = now if t_ns is None else t_ns
            if self._state_ns <= now:
                t_ns = max(t_ns, self._state_ns)
            self._state_ns = t_ns
            # On the states' clock (simulated time in lockstep): a controller tells the states
            # sampled before a change from those after it.
            cv.set_stamp(msg.header, self.sim.stamp_ns(t_ns))
            pub.publish(msg)
            self.sim.record(pub, msg, t_ns)


def _type_name(msg_class) -> str:
    module = msg_class.__module__.split(".")[0]
    return f"{module}/msg/{msg_class.__name__}"
