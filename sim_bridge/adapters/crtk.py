"""The dVRK arm's topic set (CRTK names) under /<arm>: a thin translation between messages and
the simulator's core (`sim_bridge.arm.Arm` under `sim.lock`). Topic table: README.

Measurements are stamped as `sim.stamp_ns` says; topics nobody listens to are skipped
(`sim.audience`); measured_js is always published, and last, so the rest of a state precedes
it (in lockstep it is the state a controller answers). setpoint_js / setpoint_cp are the
arm's own setpoint, published while the arm tracks one (not while effort-driven: then the
controller owns the setpoint). trajectory_j/ratio is latched, published at start and on every
change. crtk_msgs (operating_state, state_command, servo_ci, the kinematics services) is
optional at import: without it those are off, with a warning.
"""

from __future__ import annotations

import numpy as np

from dvrk_impedance.bags.cdr import read_joint_state
from dvrk_impedance.bags.schemas import BagError
from dvrk_impedance.ros import conversions as cv
from dvrk_impedance.servo_ci import ImpedanceGoal
from sim_bridge.adapters.crtk_state import StatePublisher
from sim_bridge.arm import Refused
from sim_bridge.motion import Unreachable, inverse_kinematics
from sim_bridge.world import CommandError

STATE_COPIES_KEPT = 1000  # state_command keys remembered to tell copies apart


class CrtkAdapter(StatePublisher):
    """Publishers (StatePublisher), subscriptions and services of the dVRK arm interface."""

    def __init__(self, sim):
        super().__init__(sim)
        self._subscriptions()
        try:
            import crtk_msgs.msg  # noqa: F401
        except ImportError:
            sim.log.warning(
                "crtk_msgs is not installed: operating_state, state_command, servo_ci and "
                "the kinematics services are off"
            )
            return
        self._crtk()

    def _subscriptions(self) -> None:
        from geometry_msgs.msg import PoseStamped, Quaternion, TwistStamped, WrenchStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Empty, Float64

        sim, core = self.sim, self.sim.core
        node, ns, qos = sim.node, sim.ns, sim.qos
        # Raw: the period's command is parsed from its CDR bytes (no rclpy message built) and
        # recorded as it arrived.
        self.sub_jf = node.create_subscription(
            JointState, f"{ns}/servo_jf", self._on_servo_jf, qos, raw=True
        )
        sim.recorded(f"{ns}/servo_jf", "sensor_msgs/msg/JointState")
        # The compiled engine reads the usual servo_jf in C++ (the names it learnt, n finite
        # efforts within the limits); the rest takes the reference path (errors, clamps).
        self._jf_reader = None
        if sim.engine == "compiled":
            from dvrk_impedance.model.robot_terms import _compiled

            w = sim.world
            self._jf_reader = _compiled.JointStateReader(w.n, "e", w.effort_limits)
        handlers = [
            (JointState, "servo_jp", self._on_servo_jp),
            (JointState, "servo_jr", lambda m: self._positions("servo_jr", core.servo_jr, m)),
            (JointState, "servo_jv", self._on_servo_jv),
            (JointState, "move_jp", lambda m: self._positions("move_jp", core.move_jp, m)),
            (JointState, "move_jr", lambda m: self._positions("move_jr", core.move_jr, m)),
            (Float64, "trajectory_j/set_ratio", self._on_set_ratio),
            (PoseStamped, "servo_cp", lambda m: self._pose("servo_cp", core.servo_cp, m)),
            (PoseStamped, "move_cp", lambda m: self._pose("move_cp", core.move_cp, m)),
            (TwistStamped, "servo_cv", self._on_servo_cv),
            (WrenchStamped, "body/servo_cf", lambda m: self._wrench(m, body=True)),
            (WrenchStamped, "spatial/servo_cf", lambda m: self._wrench(m, body=False)),
            (Bool, "use_gravity_compensation", self._on_gravity_compensation),
            (Empty, "hold", lambda _m: sim.command("hold", core.hold)),
            (Empty, "free", lambda _m: sim.command("free", core.free)),
            (Quaternion, "lock_orientation", self._on_lock_orientation),
            (
                Empty,
                "unlock_orientation",
                lambda _m: sim.command("unlock", core.unlock_orientation),
            ),
            (Bool, "body/set_cf_orientation_absolute", self._on_cf_absolute),
            (Float64, "sim/gripper", self._on_gripper),
            (JointState, "jaw/servo_jp", lambda m: self._jaw("servo_jp", m, m.position)),
            (JointState, "jaw/move_jp", lambda m: self._jaw("move_jp", m, m.position)),
            (JointState, "jaw/servo_jf", lambda m: self._jaw("servo_jf", m, m.effort)),
        ]
        if core.jaw is not None:  # the dVRK's PSM
            handlers.append((Bool, "emulate_tool_present", self._on_tool_present))
        self._subs = [
            node.create_subscription(msg_type, f"{ns}/{topic}", handler, qos)
            for msg_type, topic, handler in handlers
        ]
        self.pub_ratio = node.create_publisher(Float64, f"{ns}/trajectory_j/ratio", _latched())
        self._Float64 = Float64
        self.publish_ratio(core.ratio)

    def _crtk(self) -> None:
        from crtk_msgs.msg import CartesianImpedance as CartesianImpedanceMsg
        from crtk_msgs.msg import OperatingState, StringStamped
        from crtk_msgs.srv import QueryForwardKinematics, QueryInverseKinematics

        node, ns = self.sim.node, self.sim.ns
        self.pub_state = node.create_publisher(OperatingState, f"{ns}/operating_state", _latched())
        self.sim.recorded(f"{ns}/operating_state", "crtk_msgs/msg/OperatingState", self.pub_state)
        self.msg_state = OperatingState()
        # state_command from both kinds of publisher: the dVRK's Python client publishes it
        # latched, at once, and waits for the state to change; a volatile subscription alone
        # loses what was sent before discovery (its home then "failed within 10 s"), a latched
        # one alone matches no volatile publisher. A latched publisher's message reaches both:
        # taken once (by stamp and text, counted per subscription).
        self._state_copies = {}
        self.sub_state = [
            node.create_subscription(
                StringStamped,
                f"{ns}/state_command",
                lambda msg, k=k: self._on_state_command(msg, k),
                qos,
            )
            for k, qos in enumerate((self.sim.qos, _latched(depth=10)))
        ]
        self.sub_ci = node.create_subscription(
            CartesianImpedanceMsg, f"{ns}/servo_ci", self._on_servo_ci, self.sim.qos
        )
        # The dVRK's names: query_cp (and local/query_cp, no base frame here), and crtk's
        # client names, forward_kinematics and local/forward_kinematics; inverse_kinematics.
        self.srv_fk = [
            node.create_service(QueryForwardKinematics, f"{ns}/{name}", self._on_query_cp)
            for name in (
                "query_cp",
                "local/query_cp",
                "forward_kinematics",
                "local/forward_kinematics",
            )
        ]
        self.srv_ik = node.create_service(
            QueryInverseKinematics, f"{ns}/inverse_kinematics", self._on_inverse_kinematics
        )
        self.publish_operating_state()

    def peers_ready(self) -> bool:
        """A servo_jf publisher and a measured_js subscriber are matched (lockstep's start)."""
        return bool(self.sub_jf.get_publisher_count() and self.pub_js.get_subscription_count())

    # --- commands -----------------------------------------------------------------------

    def _on_servo_jf(self, data: bytes) -> None:
        sim, reader = self.sim, self._jf_reader
        read = reader.read(data) if reader is not None else None
        if read is not None:
            sim.record(self.sub_jf.topic_name, data)
            sim.servo_jf((), read[3], read[0], checked=True)
            return
        try:
            stamp, names, _q, _v, effort = read_joint_state(data)
        except BagError as exc:
            sim.error(f"servo_jf refused: {exc}; the last valid command stays", "jf:cdr")
            return
        sim.record(self.sub_jf.topic_name, data)
        if sim.servo_jf(names, effort, stamp) and reader is not None:
            reader.learn(data, sim.world.joint_order(names, len(effort)))

    def _joints(self, verb: str, msg, values):
        """(n,) values of a JointState field in the arm's joint order; None (reported) if
        the names or the count are wrong."""
        try:
            return self.sim.world.by_name(msg.name, values, what=f"{verb} values")
        except CommandError as exc:
            self.sim.error(f"{verb} refused: {exc}", f"refused:{verb}:{exc.kind}")
            return None

    def _on_servo_jp(self, msg) -> None:
        q = self._joints("servo_jp", msg, msg.position)
        v = self._joints("servo_jp", msg, msg.velocity) if len(msg.velocity) else None
        if q is not None and (v is not None or not len(msg.velocity)):
            self.sim.command("servo_jp", self.sim.core.servo_jp, q, v)

    def _positions(self, verb: str, apply, msg) -> None:
        """A joint command of positions (absolute or relative) by name or in joint order."""
        q = self._joints(verb, msg, msg.position)
        if q is not None:
            self.sim.command(verb, apply, q)

    def _jaw(self, verb: str, msg, values) -> None:
        """jaw/servo_jp, jaw/move_jp (position) or jaw/servo_jf (effort): one value, the jaw."""
        if msg.name and list(msg.name) != ["jaw"]:
            self.sim.error(
                f"jaw/{verb} refused: name {list(msg.name)}, expected ['jaw'] or none",
                f"refused:jaw/{verb}:name",
            )
            return
        self.sim.command(f"jaw/{verb}", getattr(self.sim.core, f"jaw_{verb}"), list(values))

    def _on_set_ratio(self, msg) -> None:
        self.sim.command("trajectory_j/set_ratio", self.sim.core.trajectory_j_set_ratio, msg.data)

    def _on_tool_present(self, msg) -> None:
        self.sim.command("emulate_tool_present", self.sim.core.emulate_tool_present, bool(msg.data))

    def _on_servo_ci(self, msg) -> None:
        if not self._frame_ok("servo_ci", msg):
            return
        try:
            gains = ImpedanceGoal(**cv.cartesian_impedance(msg))
        except ValueError as exc:
            self.sim.error(f"servo_ci refused: {exc}; nothing applied", "refused:servo_ci")
            return
        self.sim.command("servo_ci", self.sim.core.servo_ci, gains)

    def _on_servo_jv(self, msg) -> None:
        v = self._joints("servo_jv", msg, msg.velocity)
        if v is not None:
            self.sim.command("servo_jv", self.sim.core.servo_jv, v)

    def _frame_ok(self, verb: str, msg) -> bool:
        if msg.header.frame_id in ("", self.sim.frame_id):
            return True
        self.sim.error(
            f"{verb} refused: frame '{msg.header.frame_id}' is not the base frame "
            f"'{self.sim.frame_id}'",
            f"refused:{verb}:frame",
        )
        return False

    def _pose(self, verb: str, apply, msg) -> None:
        if not self._frame_ok(verb, msg):
            return
        try:
            T = cv.pose_matrix(msg.pose)
        except ValueError as exc:
            self.sim.error(f"{verb} refused: {exc}", f"refused:{verb}:pose")
            return
        self.sim.command(verb, apply, T)

    def _on_servo_cv(self, msg) -> None:
        if self._frame_ok("servo_cv", msg):
            self.sim.command("servo_cv", self.sim.core.servo_cv, cv.twist_vector(msg.twist))

    def _wrench(self, msg, *, body: bool) -> None:
        verb = "body/servo_cf" if body else "spatial/servo_cf"
        if body or self._frame_ok(verb, msg):
            self.sim.command(verb, self.sim.core.servo_cf, cv.wrench_vector(msg.wrench), body=body)

    def _set(self, name: str, value) -> None:
        with self.sim.lock:
            setattr(self.sim.core, name, value)

    def _on_gravity_compensation(self, msg) -> None:
        self._set("use_gravity_compensation", bool(msg.data))

    def _on_cf_absolute(self, msg) -> None:
        self._set("cf_orientation_absolute", bool(msg.data))

    def _on_lock_orientation(self, msg) -> None:
        from geometry_msgs.msg import Pose

        pose = Pose(orientation=msg)
        try:
            R = cv.pose_matrix(pose)[:3, :3]
        except ValueError as exc:
            self.sim.error(f"lock_orientation refused: {exc}", "refused:lock_orientation")
            return
        self.sim.command("lock_orientation", self.sim.core.lock_orientation, R)

    def _on_unlock_orientation(self, _msg) -> None:
        self.sim.command("unlock_orientation", self.sim.core.unlock_orientation)

    def _on_gripper(self, msg) -> None:
        if not np.isfinite(msg.data):
            self.sim.error(f"sim/gripper refused: {msg.data} is not finite", "refused:gripper")
            return
        self.gripper = float(np.clip(msg.data, *self.gripper_range))

    def _on_state_command(self, msg, subscription: int) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.string)
        copies = self._state_copies.setdefault(key, [0, 0])
        copies[subscription] += 1
        if copies[subscription] <= copies[1 - subscription]:
            return  # the other subscription's copy of a latched publisher's message
        if len(self._state_copies) > STATE_COPIES_KEPT:
            self._state_copies = {key: copies}
        self.sim.command("state_command", self.sim.core.state_command, msg.string)

    # --- services -----------------------------------------------------------------------

    def _on_query_cp(self, request, response):
        """The tip's pose at jp. As the dVRK's, jp may leave out what is not kinematic (the
        PSM's jaw: 6 values, the jaw taken closed); fewer joints, the dVRK's frame of an
        inner link, is refused: our link frames are not its DH frames."""
        robot, n = self.sim.kinematics, self.sim.world.n
        q = np.asarray(request.jp, dtype=float)
        if self.jaw is not None and q.shape == (n - 1,):
            q = np.insert(q, self.jaw, 0.0)  # the jaw moves no frame of the tip's chain
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            kinematic = n - (self.jaw is not None)
            response.result = False
            response.message = (
                f"jp: {len(request.jp)} values (finite), expected {kinematic} (the "
                "kinematic joints; an inner link's frame is not served)"
            )
            return response
        cv.fill_pose(response.cp, robot.forward_kinematics(q))
        response.result, response.message = True, ""
        return response

    def _on_inverse_kinematics(self, request, response):
        robot, n = self.sim.kinematics, self.sim.world.n
        try:
            T = cv.pose_matrix(request.cp)
            q0 = np.asarray(request.jp, dtype=float)
            if q0.size == 0:
                with self.sim.lock:
                    q0 = self.sim.core.q_d.copy()
            if q0.shape != (n,):
                raise ValueError(f"jp (the initial guess): {q0.size} values, expected {n}")
            response.jp = inverse_kinematics(robot, T, q0).tolist()
            response.result, response.message = True, ""
        except (ValueError, Unreachable) as exc:
            response.result, response.message = False, str(exc)
        return response

    # --- reports from the arm -----------------------------------------------------------

    def on_arm(self, outbox, t_ns: int) -> None:
        """What the arm said at simulated time t_ns [ns]: state changes (operating_state),
        goals (goal_reached), the trajectory ratio (trajectory_j/ratio)."""
        for kind, payload in outbox:
            if kind == "goal_reached":
                self.publish_goal_reached(payload)
            elif kind == "ratio":
                self.publish_ratio(payload)
        if any(kind == "state" for kind, _ in outbox):
            self.publish_operating_state(t_ns)

    def publish_ratio(self, ratio: float) -> None:
        self.pub_ratio.publish(self._Float64(data=float(ratio)))


def _latched(depth: int = 1):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


__all__ = ["CrtkAdapter", "Refused"]
