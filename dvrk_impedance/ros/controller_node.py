"""dvrk-controller: gravity compensation and Cartesian impedance for a dVRK-style arm.

    dvrk-controller --ros-args -p robot:=mtm -p mode:=impedance
    dvrk-controller --ros-args --params-file config/controllers/mtm_impedance.yaml

Answers every /<arm>/measured_js with a /<arm>/servo_jf stamped like it (a simulator in
lockstep matches on the stamp), and publishes /<arm>/controller/setpoint_cp (the desired
pose) and /<arm>/error, /<arm>/warning. Reads /<arm>/spatial/measured_cf (external wrench;
subscribed only while use_measured_wrench), /<arm>/controller/servo_cp (a new pose to hold) and
/<arm>/controller/servo_cf (a wrench added at the tip on top of the law: the teleoperation's
force feedback) and /<arm>/controller/servo_ci (crtk_msgs/CartesianImpedance, the dVRK's own
vocabulary: the impedance law's stiffness and damping per axis, its target and a feed-forward
wrench; what the law cannot express is refused on /<arm>/error). Parameters are
the table of `dvrk_impedance.control.parameters.PARAMETERS` (`dvrk-controller --help` lists them,
`--params-template [ROBOT]` prints a params file of their defaults); changes are validated
atomically (a rejected change says why) and take effect at the next cycle, gains through a
first-order filter. With no
measured_js for `stale_timeout` of the node's clock (on simulated time counted from the later
of a state's arrival and its stamp, as /clock can trail the states; and `stale_wall_timeout`
of wall time) it stops commanding and says so on /<arm>/error.

The same node runs against a real dVRK MTM over the same topics; set
use_gravity_compensation:=false when the arm adds its own.
"""

from __future__ import annotations

import contextlib
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dvrk_impedance.bags.cdr import Template, read_joint_state
from dvrk_impedance.bags.schemas import BagError
from dvrk_impedance.calibration import loading as calibration
from dvrk_impedance.control.core import Controller
from dvrk_impedance.control.parameters import PARAMETERS, ROBOTS, SPECS, robot_key
from dvrk_impedance.model.robot import DescriptionError, default_arm
from dvrk_impedance.parameter_spec import cli
from dvrk_impedance.ros import conversions as cv
from dvrk_impedance.ros.common import spin, use_realtime_priority
from dvrk_impedance.ros.declare import declare
from dvrk_impedance.topics import (
    controller_servo_cf,
    controller_servo_ci,
    controller_servo_cp,
    controller_setpoint_cp,
)

STALE_CHECK_PERIOD = 0.01  # [s, wall]
HANDSHAKE_PERIOD = 0.2  # [s, wall] between enable / home requests until the arm is ready


class ControllerNode(Node):
    def __init__(self):
        super().__init__("dvrk_controller")
        robot_param = declare(self, [SPECS["robot"]])["robot"]
        values = {"robot": robot_param}
        values.update(declare(self, PARAMETERS[1:], robot_key(robot_param)))
        self.robot = calibration.load(robot_param, values["overlay"])
        if (
            getattr(self.robot, "gc", None) is not None
            and values.get("engine", "python") != "python"
        ):
            # The compiled periods take g from the description's model, not the gc file's.
            raise ValueError("overlay: a gc-MTMx.json gravity model runs with engine:=python")
        self.arm = values["arm"] or default_arm(robot_param, self.robot)
        self.controller = Controller(self.robot, values)
        use_realtime_priority("dvrk-controller", values["realtime_priority"])
        self.joint_names = self.robot.joint_names
        self._index = None  # measured_js order -> ours
        self._index_names = None
        # The compiled engine reads the usual measured_js in C++ (the names it learnt, n
        # finite positions and velocities); the rest takes the reference path below.
        self._reader = None
        if self.controller.engine == "compiled":
            from dvrk_impedance.model.robot_terms import _compiled

            self._reader = _compiled.JointStateReader(self.robot.nv, "pv")
        self._last_stamp_ns = None
        self._last_answer = None  # (servo_jf, setpoint_cp) bytes of the last state answered
        self._last_state_ns = None  # [ns, node clock] a state is fresh from
        self._last_state_wall = None
        self._stale = False
        self.add_on_set_parameters_callback(self._on_parameters)

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        ns = f"/{self.arm}"
        self.setpoint_cp = self.create_publisher(PoseStamped, controller_setpoint_cp(self.arm), qos)
        self.error_pub = self.create_publisher(String, f"{ns}/error", 10)
        self.warning_pub = self.create_publisher(String, f"{ns}/warning", 10)
        # Listen before servo_jf exists: a lockstep simulator starts once it sees servo_jf.
        self.create_subscription(
            JointState, f"{ns}/measured_js", self._on_measured_js, qos, raw=True
        )
        self._qos, self._wrench_sub = qos, None
        self._follow_wrench()
        self.create_subscription(PoseStamped, controller_servo_cp(self.arm), self._on_servo_cp, qos)
        self.create_subscription(
            WrenchStamped, controller_servo_cf(self.arm), self._on_servo_cf, qos
        )
        self._subscribe_servo_ci(qos)
        self.servo_jf = self.create_publisher(JointState, f"{ns}/servo_jf", qos)
        self.create_timer(
            STALE_CHECK_PERIOD, self._check_stale, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._ready = not values["crtk_handshake"]  # may command the arm
        self._ready_since_ns = None  # [ns] stamp of the report that the arm became ready
        if values["crtk_handshake"]:
            self._start_handshake(ns, qos)
        # The period's two messages as CDR templates (our writer, wire-exact): per period only
        # the stamp and the doubles are written, and rclpy publishes the bytes as they are.
        command = JointState(name=list(self.joint_names), effort=[0.0] * self.robot.nv)
        self._command = Template(command, "sensor_msgs/msg/JointState")
        setpoint = PoseStamped()
        setpoint.header.frame_id = f"{self.arm}_base"
        self._setpoint = Template(setpoint, "geometry_msgs/msg/PoseStamped")
        self.get_logger().info(
            f"{self.robot.name} on /{self.arm}: mode {values['mode']}, "
            f"trajectory {values['trajectory']}"
        )

    # --- the dVRK arm's handshake: enable, home, command only while ENABLED ---------------

    def _start_handshake(self, ns: str, qos) -> None:
        from crtk_msgs.msg import OperatingState, StringStamped
        from rclpy.qos import DurabilityPolicy
        from std_msgs.msg import Bool

        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._StringStamped, self._Bool = StringStamped, Bool
        self._arm_state = None  # the last operating_state
        self._was_ready = False
        self.state_command = self.create_publisher(StringStamped, f"{ns}/state_command", qos)
        self.arm_gravity = self.create_publisher(Bool, f"{ns}/use_gravity_compensation", qos)
        self.create_subscription(
            OperatingState, f"{ns}/operating_state", self._on_operating_state, latched
        )
        self.create_timer(
            HANDSHAKE_PERIOD, self._handshake, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(f"waiting for /{self.arm} to be ENABLED and homed")

    def _handshake(self) -> None:
        """Until the arm is first ready: ask it to enable, then to home (again every period, as
        late joiners and lost requests need). Once it has been ready, leaving ENABLED is the
        operator's decision: the controller waits to be enabled again, it does not insist.
        The arm's own gravity compensation is handed over when the controller takes the arm
        (the ready report) and set again every period after (a late-matched arm gets it);
        before, the arm keeps its own: turned off while homing, the dVRK MTM's soft wrist
        (0.15 N m/rad) sagged 0.02 rad before the first command."""
        if self._ready or self._was_ready:
            own = bool(self.controller.params["use_gravity_compensation"])
            self.arm_gravity.publish(self._Bool(data=not own))
            return
        state = self._arm_state
        if state is None or state.state != "ENABLED":
            self._send_state_command("enable")
        elif not state.is_homed and not state.is_busy:
            self._send_state_command("home")

    def _send_state_command(self, command: str) -> None:
        msg = self._StringStamped(string=command)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.state_command.publish(msg)

    def _on_operating_state(self, msg) -> None:
        self._arm_state = msg
        ready = msg.state == "ENABLED" and msg.is_homed and not msg.is_busy
        if ready and not self._ready:
            # Gravity once: the arm adds its own exactly when we do not.
            own = bool(self.controller.params["use_gravity_compensation"])
            self.arm_gravity.publish(self._Bool(data=not own))
            self._ready = self._was_ready = True
            # States sampled before this report (the arm still homing) may be queued behind it
            # (no order between two topics): the first command answers a state of the ready arm.
            self._ready_since_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.get_logger().info(f"/{self.arm} is ENABLED and homed: commanding servo_jf")
        elif self._ready and msg.state != "ENABLED":
            self._ready = False
            self.report_error(
                f"/{self.arm} left ENABLED ({msg.state}): stopped commanding servo_jf; "
                "enable it again to resume"
            )

    def report_error(self, text: str) -> None:
        """Log an error and publish it on /<arm>/error."""
        self.get_logger().error(text)
        self.error_pub.publish(String(data=text))

    def report_warning(self, text: str) -> None:
        """Log a warning and publish it on /<arm>/warning."""
        self.get_logger().warning(text)
        self.warning_pub.publish(String(data=text))

    def _on_parameters(self, params):
        changes = {p.name: p.value for p in params if p.name in SPECS}
        try:
            self.controller.configure(changes)  # converts and checks against PARAMETERS
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if changes:
            params = self.controller.params
            self.get_logger().info("set " + ", ".join(f"{k}={params[k]}" for k in changes))
            self._follow_wrench()
        return SetParametersResult(successful=True)

    def _follow_wrench(self) -> None:
        """Subscribe to spatial/measured_cf only while the law uses it: the simulator publishes
        no topic nobody reads, and each message less shortens every cycle's round trip."""
        wanted = bool(self.controller.params["use_measured_wrench"])
        if wanted and self._wrench_sub is None:
            topic = f"/{self.arm}/spatial/measured_cf"
            self._wrench_sub = self.create_subscription(
                WrenchStamped, topic, self._on_measured_cf, self._qos
            )
        elif not wanted and self._wrench_sub is not None:
            self.destroy_subscription(self._wrench_sub)
            self._wrench_sub = None
            self.controller.set_measured_wrench(np.zeros(6))

    def _on_measured_cf(self, msg):
        self.controller.set_measured_wrench(cv.wrench_vector(msg.wrench))

    def _on_servo_cp(self, msg):
        try:
            self.controller.servo_cp(cv.pose_matrix(msg.pose))
        except ValueError as exc:
            self.report_warning(f"servo_cp rejected: {exc}")

    def _on_servo_cf(self, msg):
        try:
            self.controller.servo_cf(cv.wrench_vector(msg.wrench))
        except ValueError as exc:
            self.report_warning(f"{controller_servo_cf(self.arm)} dropped: {exc}")

    def _subscribe_servo_ci(self, qos) -> None:
        try:
            from crtk_msgs.msg import CartesianImpedance
        except ImportError:
            self.get_logger().warning("crtk_msgs is not installed: controller/servo_ci is off")
            return
        topic = controller_servo_ci(self.arm)
        self.create_subscription(CartesianImpedance, topic, self._on_servo_ci, qos)

    def _on_servo_ci(self, msg):
        """The seed law's K_d, D_d, target and feed-forward from a servo_ci, all or nothing."""
        from rclpy.parameter import Parameter

        from dvrk_impedance.servo_ci import ImpedanceGoal, seed_law

        topic = controller_servo_ci(self.arm)
        try:
            changes, target, bias = seed_law(ImpedanceGoal(**cv.cartesian_impedance(msg)))
        except ValueError as exc:
            self.report_error(f"{topic} refused: {exc}; nothing applied")
            return
        # As parameters (through Controller.configure): dvrk-gains shows what servo_ci set.
        # (typed: an empty list, a symmetric side, has no type of its own)
        types = {str: Parameter.Type.STRING, list: Parameter.Type.DOUBLE_ARRAY}
        params = [Parameter(k, types[type(v)], v) for k, v in changes.items()]
        result = self.set_parameters_atomically(params)
        if not result.successful:
            self.report_error(f"{topic} refused: {result.reason}; nothing applied")
            return
        self.controller.servo_cp(target)
        self.controller.servo_cf(bias)
        self.get_logger().info(
            f"{topic}: stiffness {changes['stiffness']}, damping {changes['damping']}, "
            f"negative side {changes['stiffness_negative'] or 'as positive'}, "
            f"{changes['damping_negative'] or 'as positive'}"
        )

    def _order(self, names):
        """Index from measured_js order to ours; None when already ours (the usual case)."""
        if names == self._index_names:  # once per cycle: no copies on the hot path
            return self._index
        names = list(names)
        if not names or names == self.joint_names:
            index = None
        else:
            try:
                index = np.array([names.index(n) for n in self.joint_names])
            except ValueError:
                missing = sorted(set(self.joint_names) - set(names))
                raise ValueError(f"measured_js lacks joints {missing}") from None
        self._index, self._index_names = index, names
        return index

    def _on_measured_js(self, data: bytes):
        """The arm's state as it came off the wire (a raw subscription: our CDR reader, no
        rclpy message built), answered with servo_jf stamped alike. The answer goes out
        first: in lockstep the arm waits for it; the setpoint and the freshness after."""
        if not self._ready:
            return  # the arm is not ENABLED and homed: nothing is commanded
        read = self._reader.read(data) if self._reader is not None else None
        if read is not None:
            stamp_ns, q, v, _effort = read
        else:
            read = self._read_measured_js(data)
            if read is None:
                return
            stamp_ns, q, v = read
        if self._ready_since_ns is not None:
            if stamp_ns < self._ready_since_ns:
                return  # sampled before the arm was ready
            self._ready_since_ns = None  # then every state (a reset's clock may go back)
        if stamp_ns == self._last_stamp_ns and self._last_answer is not None:
            # The same state again (a lockstep simulator re-sends its first one until an answer
            # arrives: the first may have gone out before the match): the same answer, the
            # controller's state (filters, limiter, waypoints) advanced once per state.
            command, setpoint = self._last_answer
            self.servo_jf.publish(command)
            self.setpoint_cp.publish(setpoint)
            return
        if self._last_stamp_ns is not None and stamp_ns < self._last_stamp_ns:
            # The arm's clock went back (simulator reset): restart from the measured pose.
            self.controller.restart_target()
        dt = self.controller.dt
        if self._last_stamp_ns is not None and stamp_ns > self._last_stamp_ns:
            dt = (stamp_ns - self._last_stamp_ns) * 1e-9
        self._last_stamp_ns = stamp_ns
        try:
            tau = self.controller.update(stamp_ns * 1e-9, q, v, dt=min(dt, 0.1))
            command = self._command.fill(stamp_ns, tau)
            self.servo_jf.publish(command)
        finally:
            self._note_fresh(stamp_ns)
        setpoint = self._setpoint.fill(stamp_ns, cv.pose_values(self.controller.target_pose))
        self.setpoint_cp.publish(setpoint)
        self._last_answer = (command, setpoint)

    def _read_measured_js(self, data: bytes):
        """The reference reading: (stamp [ns], q, v) in our joint order, or None with the
        reason reported. A stream it accepts is read by the compiled reader from then on."""
        try:
            stamp_ns, names, q, v, _effort = read_joint_state(data)
        except BagError as exc:
            self.report_warning(f"measured_js ignored: {exc}")
            return None
        try:
            index = self._order(names)
            if index is not None:
                q, v = q[index], v[index]
            if q.shape != (self.robot.nv,) or v.shape != q.shape:
                raise ValueError(
                    f"expected {self.robot.nv} positions and velocities, got {q.shape}, {v.shape}"
                )
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                raise ValueError("non-finite position or velocity")
        except ValueError as exc:
            self.report_warning(f"measured_js ignored: {exc}")
            return None
        if self._reader is not None:
            self._reader.learn(data, index)
        return stamp_ns, q, v

    def _note_fresh(self, stamp_ns: int) -> None:
        """A state was answered: fresh for the stale check."""
        # On simulated time the state's stamp is on the node's clock too, and the clock (its own
        # /clock subscription) can trail the states on a loaded machine, then catch up at once:
        # a state is fresh from the later of its arrival and its stamp.
        clock = self.get_clock()
        now_ns = clock.now().nanoseconds
        self._last_state_ns = max(now_ns, stamp_ns) if clock.ros_time_is_active else now_ns
        self._last_state_wall = time.monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info("measured_js is back: commanding again")

    def _check_stale(self):
        if self._last_state_wall is None or self._stale:
            return
        params = self.controller.params
        wall_age = time.monotonic() - self._last_state_wall
        clock = self.get_clock()
        clock_age = (clock.now().nanoseconds - self._last_state_ns) * 1e-9
        if clock.ros_time_is_active and wall_age > params["stale_wall_timeout"]:
            age, of = wall_age, "wall time"
        elif clock_age > params["stale_timeout"]:
            age, of = clock_age, "the node's clock"
        else:
            return
        self._stale = True
        self.report_error(
            f"no measured_js for {age * 1e3:.0f} ms of {of}: stopped commanding "
            f"/{self.arm}/servo_jf"
        )


def main(args=None) -> int:
    argv = sys.argv[1:] if args is None else list(args)[1:]
    summary = (__doc__ or "").split("\n\n")[0]
    code = cli(argv, prog="dvrk-controller", summary=summary, specs=PARAMETERS, variants=ROBOTS)
    if code is not None:
        return code
    rclpy.init(args=args)
    try:
        node = ControllerNode()
    except (DescriptionError, ValueError) as exc:
        print(f"dvrk-controller: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        spin(node, node.report_error, events=True)
    finally:
        # A KeyboardInterrupt landing during clean-up must neither skip freeing the
        # shared-memory transport nor turn a requested stop into an exit by signal.
        with contextlib.suppress(KeyboardInterrupt):
            node.destroy_node()
        with contextlib.suppress(KeyboardInterrupt):
            rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
