"""dvrk-teleop: an MTM drives a PSM over CRTK topics, with force feedback (thin ROS shell
over dvrk_impedance.teleop).

Inputs: /<mtm>/measured_cp, operating_state; /<psm>/measured_cp, measured_js (insertion),
operating_state, spatial/measured_cf; the console's foot pedals /console/operator_present and
/console/clutch (std_msgs/Bool). Outputs: /<psm>/servo_cp (following), /<psm>/hold (stale
stream or an arm lost), /<mtm>/move_cp (alignment), the force feedback on
/<mtm>/spatial/servo_cf (with /<mtm>/use_gravity_compensation true: a dVRK MTM) or, with
feedback_via:=controller, on /<mtm>/controller/servo_cf (dvrk-controller adds it to its
impedance law), /<psm>/jaw/servo_jp (the MTM's /<mtm>/gripper/measured_js angle, within
jaw_limits, while following), and the teleop's own /<mtm>_<psm>/current_state (String,
transient local), following (Bool), error and warning (String). Inputs also:
/<mtm>/gripper/measured_js, /<mtm>/measured_cv (the passivity layer's MTM velocity).

Both directions go through `teleop.channel.TeleopChannel`: `delay` [s] added each way (0 by
default, to study it), and, with force_feedback, the passivity layer (`passivity`, on by
default; its MTM damper bounded by `passivity_max_damping`).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from dvrk_impedance.errors import EXIT_BAD_INPUT
from dvrk_impedance.parameter_spec import cli
from dvrk_impedance.ros import conversions as cv
from dvrk_impedance.ros.common import spin, use_realtime_priority
from dvrk_impedance.teleop import (
    NonFinite,
    Teleop,
    TeleopState,
    feedback_wrench,
    jaw_command,
)
from dvrk_impedance.teleop.channel import StampedPairs, TeleopChannel
from dvrk_impedance.teleop.parameters import PARAMETERS, settings_from
from dvrk_impedance.topics import controller_servo_cf


class TeleopNode:
    def __init__(self, node):
        from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Empty, String

        from dvrk_impedance.ros.declare import declare

        self.node, self.log = node, node.get_logger()
        p = declare(node, PARAMETERS)
        use_realtime_priority("dvrk-teleop", p["realtime_priority"])
        self.teleop = Teleop(settings_from(p), p["mtm"], p["psm"])
        self.p = p
        self.channel = TeleopChannel(
            delay=float(p["delay"]), passivity=p["passivity"] and p["force_feedback"],
            max_damping=float(p["passivity_max_damping"]), max_force=float(p["max_force"]),
            power_scale=float(p["force_scale"]) / self.teleop.s.scale,
            registration=self.teleop.s.registration,
            # Over DDS the loop is late even at delay 0: the PSM 50 ms behind its servo_cp,
            # the streams 10 ms and more (0.3 s seen loaded).
            contact_damping=float(p["passivity_contact_damping"]),
        )  # fmt: skip
        self.v_mtm = np.zeros(3)  # [m/s] the MTM tip's measured velocity, MTM base
        self.v_stamp_ns = 0  # [ns] its stamp
        # The passivity observers' samples, paired by their stamps (the sims stamp with the
        # ROS clock, as this node does): the MTM's tip positions with the forces sent it, the
        # PSM's contact forces with the positions commanded it.
        self.mtm_port, self.psm_port = StampedPairs(), StampedPairs()
        self.following = False  # the channel carries commands (reset on every change)
        self.last_tick: float | None = None
        mtm, psm = f"/{p['mtm']}", f"/{p['psm']}"
        me = f"/{p['mtm']}_{p['psm']}"
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._Bool, self._String, self._Empty = Bool, String, Empty
        t = self.teleop
        sub = node.create_subscription
        self._subs = [
            sub(PoseStamped, f"{mtm}/measured_cp", self._on_mtm_cp, qos),
            sub(PoseStamped, f"{psm}/measured_cp", lambda m: self._pose(t.psm, m), qos),
            sub(JointState, f"{psm}/measured_js", self._on_psm_js, qos),
            sub(TwistStamped, f"{mtm}/measured_cv", self._on_mtm_cv, qos),
            sub(WrenchStamped, f"{psm}/spatial/measured_cf", self._on_cf, qos),
            sub(Bool, "/console/operator_present", self._on_operator, qos),
            sub(Bool, "/console/clutch", self._on_clutch, qos),
            sub(JointState, f"{mtm}/gripper/measured_js", self._on_gripper, qos),
        ]
        try:
            from crtk_msgs.msg import OperatingState

            self._subs += [
                sub(
                    OperatingState, f"{mtm}/operating_state", lambda m: self._op(t.mtm, m), latched
                ),
                sub(
                    OperatingState, f"{psm}/operating_state", lambda m: self._op(t.psm, m), latched
                ),
            ]
        except ImportError:
            self.log.warning("crtk_msgs is not installed: arms taken as ENABLED and homed")
            for arm in (t.mtm, t.psm):
                arm.state, arm.is_homed = "ENABLED", True
        pub = node.create_publisher
        self.pub_servo_cp = pub(PoseStamped, f"{psm}/servo_cp", qos)
        self.pub_jaw = pub(JointState, f"{psm}/jaw/servo_jp", qos)
        self.msg_jaw = JointState(name=["jaw"], position=[0.0])
        self.gripper: float | None = None  # the MTM's last gripper angle [rad]
        self.psm_jaw = 0.0  # [rad] the PSM's measured jaw
        self.jaw_cmd: float | None = None  # [rad] the jaw commanded, None while not following
        self.jaw_limits = tuple(p["jaw_limits"])
        self.jaw_step = float(p["jaw_rate"]) * float(p["period"])  # [rad] per period at most
        self.jaw_lead = float(p["jaw_lead"])
        self.pub_hold = pub(Empty, f"{psm}/hold", qos)
        self.pub_align = pub(PoseStamped, f"{mtm}/move_cp", qos)
        self.via_controller = p["feedback_via"] == "controller"
        cf_topic = (
            controller_servo_cf(p["mtm"]) if self.via_controller else f"{mtm}/spatial/servo_cf"
        )
        self.pub_cf = pub(WrenchStamped, cf_topic, qos)
        self.pub_gc = pub(Bool, f"{mtm}/use_gravity_compensation", qos)
        self.pub_state = pub(String, f"{me}/current_state", latched)
        self.pub_following = pub(Bool, f"{me}/following", qos)
        self.pub_error = pub(String, f"{me}/error", qos)
        self.pub_warning = pub(String, f"{me}/warning", qos)
        self.msg_cp = PoseStamped()
        self.msg_cp.header.frame_id = f"{p['psm']}_base"
        self.msg_align = PoseStamped()
        self.msg_align.header.frame_id = f"{p['mtm']}_base"
        self.msg_cf = WrenchStamped()
        self.msg_cf.header.frame_id = f"{p['mtm']}_base"
        self.cf_psm = np.zeros(6)
        self.dropped = 0
        self.feeding = False  # the MTM is in servo_cf under our feedback
        self._publish_state()
        self.timer = node.create_timer(float(p["period"]), self._tick)
        self.log.info(
            f"teleop {mtm} -> {psm}: scale {t.s.scale:g}, registration "
            f"{t.s.registration.tolist()}, force_feedback {p['force_feedback']}, delay "
            f"{p['delay']:g} s, passivity {self.channel.passivity}"
        )

    # --- inputs -------------------------------------------------------------------------

    def _pose(self, arm, msg) -> bool:
        try:
            arm.pose = cv.pose_matrix(msg.pose)
        except ValueError as exc:
            self._say(self.pub_warning, f"{arm.name}/measured_cp dropped: {exc}")
            return False
        arm.pose_time = time.monotonic()
        return True

    def _on_mtm_cp(self, msg) -> None:
        if self._pose(self.teleop.mtm, msg) and self.following and self.channel.passivity:
            self.mtm_port.measured(cv.stamp_ns(msg.header.stamp), self.teleop.mtm.pose[:3, 3])

    def _op(self, arm, msg) -> None:
        arm.state, arm.is_homed, arm.is_busy = msg.state, msg.is_homed, msg.is_busy

    def _on_psm_js(self, msg) -> None:
        names = list(msg.name)
        if "outer_insertion" in names:
            self.teleop.insertion = float(msg.position[names.index("outer_insertion")])
        if "jaw" in names:
            self.psm_jaw = float(msg.position[names.index("jaw")])

    def _on_cf(self, msg) -> None:
        """The PSM's contact wrench; a non-finite one is dropped (the last finite one stays)."""
        w = cv.wrench_vector(msg.wrench)
        if np.all(np.isfinite(w)):
            self.cf_psm = w
            if self.following and self.channel.passivity:
                self.psm_port.measured(cv.stamp_ns(msg.header.stamp), w[:3])
            return
        self.dropped += 1
        self._say(
            self.pub_error,
            f"feedback dropped ({self.dropped} so far): non-finite {self.p['psm']}/spatial/"
            f"measured_cf {w.tolist()}",
        )

    def _on_mtm_cv(self, msg) -> None:
        v = cv.twist_vector(msg.twist)[:3]
        if np.all(np.isfinite(v)):
            self.v_mtm = v
            self.v_stamp_ns = cv.stamp_ns(msg.header.stamp)

    def _on_operator(self, msg) -> None:
        self.teleop.operator_present = bool(msg.data)

    def _on_clutch(self, msg) -> None:
        self.teleop.clutch = bool(msg.data)

    def _on_gripper(self, msg) -> None:
        if len(msg.position) == 1 and np.isfinite(msg.position[0]):
            self.gripper = float(msg.position[0])

    # --- one period ---------------------------------------------------------------------

    def _tick(self) -> None:
        t = self.teleop
        now = time.monotonic()
        # The period as it ran (a loaded machine stretches it), within reason for the energy.
        last, self.last_tick = self.last_tick, now
        dt = self.p["period"] if last is None else min(max(now - last, 1e-4), 0.1)
        cmd = t.update(now)
        if cmd.following != self.following:  # nothing in flight survives a stop or a start
            self.channel.reset()
            self.following = cmd.following
        if not cmd.following:  # nothing counted across a stop or a start
            self.mtm_port.clear()
            self.psm_port.clear()
        stamp = self.node.get_clock().now().nanoseconds
        if cmd.psm_hold:
            self.pub_hold.publish(self._Empty())
        if cmd.mtm_align is not None:
            cv.set_stamp(self.msg_align.header, stamp)
            cv.fill_pose(self.msg_align.pose, cmd.mtm_align)
            self.pub_align.publish(self.msg_align)
        if t.state is not TeleopState.FOLLOWING:
            self.jaw_cmd = None
        if cmd.psm_servo_cp is not None:
            self.channel.send_command(now, cmd.psm_servo_cp)
        T_cmd = self.channel.command(now, self.cf_psm[:3], dt) if cmd.following else None
        if T_cmd is not None:
            cv.set_stamp(self.msg_cp.header, stamp)
            cv.fill_pose(self.msg_cp.pose, T_cmd)
            self.pub_servo_cp.publish(self.msg_cp)
            self.psm_port.sent(stamp, T_cmd[:3, 3])
            self._jaw(stamp)
        for f_e, dp in self.psm_port.forces():
            self.channel.observe_psm(f_e, dp)
        if self.p["force_feedback"]:
            self._feedback(t.state, stamp, now, dt)
        if cmd.changed:
            self._publish_state()
            if t.state in (TeleopState.STALE, TeleopState.WAITING) and t.reason:
                self._say(self.pub_error if t.state is TeleopState.STALE else None, t.reason)

    def _jaw(self, stamp: int) -> None:
        """The gripper onto the jaw while following (teleop.jaw_command)."""
        if self.gripper is None:
            return
        if self.jaw_cmd is None:
            self.jaw_cmd = self.psm_jaw
        self.jaw_cmd = jaw_command(
            self.jaw_cmd, self.gripper, self.psm_jaw, jaw_limits=self.jaw_limits,
            max_step=self.jaw_step, max_lead=self.jaw_lead,
        )  # fmt: skip
        cv.set_stamp(self.msg_jaw.header, stamp)
        self.msg_jaw.position = [self.jaw_cmd]
        self.pub_jaw.publish(self.msg_jaw)

    def _feedback(self, state: TeleopState, stamp: int, now: float, dt: float) -> None:
        """While following or clutched, the MTM is wrench-driven: the scaled PSM contact
        force while following (through the channel: delayed, made passive), zero (free to
        reposition) while clutched."""
        if state not in (TeleopState.FOLLOWING, TeleopState.CLUTCHED):
            if self.feeding:  # the MTM keeps the last wrench it got: leave it free, not pushed
                cv.set_stamp(self.msg_cf.header, stamp)
                cv.fill_wrench(self.msg_cf.wrench, np.zeros(6))
                self.pub_cf.publish(self.msg_cf)
            self.feeding = False
            return
        if not self.feeding:
            if not self.via_controller:  # wrench-driven, the arm holds itself up
                self.pub_gc.publish(self._Bool(data=True))
            self.feeding = True
        w = np.zeros(6)
        if state is TeleopState.FOLLOWING:
            try:
                w = feedback_wrench(
                    self.cf_psm,
                    self.teleop.s.registration,
                    scale=float(self.p["force_scale"]),
                    max_force=float(self.p["max_force"]),
                )
            except NonFinite as exc:
                self.dropped += 1
                self._say(self.pub_error, f"feedback dropped ({self.dropped} so far): {exc}")
            self.channel.send_feedback(now, w[:3])
            for f, dx in self.mtm_port.motions():
                self.channel.observe(f, dx)
            v_age = max(stamp - self.v_stamp_ns, 0) * 1e-9
            w[:3] = self.channel.feedback(now, self.v_mtm, dt, v_age=v_age)
            self.mtm_port.sent(stamp, self.channel.sent)  # the channel's part: its energy
        cv.set_stamp(self.msg_cf.header, stamp)
        cv.fill_wrench(self.msg_cf.wrench, w)
        self.pub_cf.publish(self.msg_cf)

    def _publish_state(self) -> None:
        t = self.teleop
        text = t.state.value + (f": {t.reason}" if t.reason else "")
        self.pub_state.publish(self._String(data=text))
        self.pub_following.publish(self._Bool(data=t.state is TeleopState.FOLLOWING))
        self.log.info(f"teleop {text}")

    def _say(self, pub, text: str) -> None:
        if pub is not None:
            pub.publish(self._String(data=text))
        self.log.warning(text)


def main(args: list[str] | None = None) -> int:
    argv = sys.argv[1:] if args is None else list(args)[1:]
    summary = (__doc__ or "").split("\n\n")[0]
    code = cli(argv, prog="dvrk-teleop", summary=summary, specs=PARAMETERS)
    if code is not None:
        return code
    import rclpy

    rclpy.init(args=args)
    node = rclpy.create_node("dvrk_teleop")
    try:
        try:
            teleop = TeleopNode(node)
        except ValueError as exc:
            node.get_logger().error(f"dvrk-teleop: {exc}")
            return EXIT_BAD_INPUT
        spin(node, lambda text: teleop._say(teleop.pub_warning, text), events=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
