"""dvrk-sim: a MuJoCo world speaking the dVRK arm interface (CRTK names) over ROS 2.

    dvrk-sim --ros-args -p robot:=mtm                       # MTMR, real time, 1 kHz
    dvrk-sim --ros-args -p robot:=kuka -p mode:=lockstep    # KUKA, stepped by its controller

Publishes every control period, stamped with simulation time: /<arm>/measured_js (effort =
applied torque), /<arm>/measured_cp, /<arm>/measured_cv, /<arm>/spatial/measured_cf (frame
`<arm>_base`), /clock and /sim/<object>/measured_cp. Subscribes /<arm>/servo_jf (efforts by
joint name, or in measured_js order when names are empty) and /<arm>/sim/applied_wrench (base
frame, at the tool tip, until replaced; zero clears; a header stamp ahead of the simulated
time schedules it for that time; the `wrench_schedule` parameter, 7 numbers a push: t [s] and
the wrench, lays pushes out before the run starts). Service /<arm>/sim/reset (Trigger).
Reports on /<arm>/warning, /<arm>/error (std_msgs/String) and /<arm>/sim/rate (Float64, control
steps per wall second).

Modes: `realtime` paces physics against the wall clock in its own thread (absolute deadlines,
so sleep overshoot never accumulates) and applies each servo_jf as it arrives; `lockstep`
starts once a servo_jf publisher and a measured_js subscriber are matched, then publishes a
state and steps only once the servo_jf answering it (same header stamp) arrives, so runs are
deterministic. A rejected answer releases the step with the last valid command; no answer
within `lockstep_timeout` steps on with zero effort (reported on /<arm>/error), except before
the first answer (at start and after a reset), when the state is published again instead.

Safety: with no valid servo_jf for `watchdog_timeout` of simulated time the effort goes to zero
(/<arm>/error) until commands resume; bad commands are rejected whole and efforts beyond the
description's limits clamped (throttled, /<arm>/warning); a state that goes non-finite resets
the world (/<arm>/error). Topics nobody subscribes to are not serialised (re-checked every
0.1 s); measured_js is always published, last, so the rest of a state precedes it.

All physics lives in :mod:`sim_bridge.world`; this module is the ROS shell.
"""

from __future__ import annotations

import array
import signal
import sys
import threading
import time

import numpy as np
import yaml
from mujoco import mju_mat2Quat

from sim_bridge.world import CommandError, World

MODES = ("realtime", "lockstep")
INTERFACES = ("crtk", "ambf")
THROTTLE = 1.0  # [s, wall] per kind of warning/error: a 1 kHz stream of one mistake says it once
RATE_PUBLISH_PERIOD = 1.0  # [s, wall]
RATE_LOG_PERIOD = 5.0  # [s, wall]
LISTENERS_PERIOD = 0.1  # [s, wall]
FIRST_ANSWER_RETRY = 0.05  # [s, wall] lockstep: re-publish the first state until answered
MAX_LAG_PERIODS = 100  # realtime: further behind than this, drop the backlog instead of bursting
EXIT_BAD_INPUT = 2


def load_scene(path: str) -> list[dict]:
    """Objects of a scene YAML file (`objects:` list of dicts); [] for an empty path."""
    if not path:
        return []
    try:
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
    except OSError as exc:
        raise ValueError(f"scene {path}: {exc.strerror or exc}") from None
    objects = doc.get("objects", []) if isinstance(doc, dict) else None
    if not isinstance(objects, list) or not all(isinstance(o, dict) for o in objects):
        raise ValueError(f"{path}: 'objects' must be a list of object dicts")
    return objects


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _quaternion(R: np.ndarray, out: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (MuJoCo's order)."""
    mju_mat2Quat(out, np.ascontiguousarray(R).ravel())
    return out


def _doubles(x: np.ndarray) -> array.array:
    # array('d') is what the message setters store; building it from bytes skips their
    # per-element type checks.
    return array.array("d", np.ascontiguousarray(x, dtype=float).tobytes())


class Simulator:
    """The ROS shell around a World: parameters, publishers, subscriptions, the two loops."""

    def __init__(self, node, stop: threading.Event):
        from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64, String
        from std_srvs.srv import Trigger

        from dvrk_impedance.model.robot import default_arm, load

        self.node, self.stop = node, stop
        self.log = node.get_logger()
        p = self._parameters()
        robot = load(p["robot"])
        self.arm = p["arm"] or default_arm(p["robot"], robot)
        initial = p["initial_joint_positions"]
        self.world = World(
            robot,
            scene=load_scene(p["scene"]),
            physics_dt=p["physics_dt"],
            control_period=p["control_period"],
            initial_joint_positions=initial if initial else None,
        )
        w = self.world
        self.mode = p["mode"]
        self.real_time_factor = p["real_time_factor"]
        self.watchdog_ns = round(p["watchdog_timeout"] * 1e9)
        self.lockstep_timeout = p["lockstep_timeout"]
        self.frame_id = f"{self.arm}_base"

        self.lock = threading.Lock()  # World and the command state, shared by both threads
        self.zero = np.zeros(w.n)
        self.command = self.zero  # last valid servo_jf, clamped [N m]
        self.last_command_ns = 0  # simulated time of the last valid servo_jf
        self.armed = False  # the watchdog arms at the first valid command
        self.tripped = False
        self.awaiting_ns: int | None = None  # lockstep: stamp of the state waiting for its answer
        self.answered = False
        self.reset_requested = False
        # Pushes due at a simulated time [ns]: from the wrench_schedule parameter (part of the
        # initial state, re-armed by reset) and from applied_wrench messages stamped ahead.
        self.initial_schedule = sorted(p["wrench_schedule"], key=lambda item: item[0])
        self.scheduled: list[tuple[int, np.ndarray]] = list(self.initial_schedule)
        self._said_waiting = False
        self._last_said: dict[str, float] = {}
        self.published_js = 0  # measured_js published, servo_jf received (for the record)
        self.received_jf = 0

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        ns = f"/{self.arm}"
        self.pub_js = node.create_publisher(JointState, f"{ns}/measured_js", qos)
        self.pub_cp = node.create_publisher(PoseStamped, f"{ns}/measured_cp", qos)
        self.pub_cv = node.create_publisher(TwistStamped, f"{ns}/measured_cv", qos)
        self.pub_cf = node.create_publisher(WrenchStamped, f"{ns}/spatial/measured_cf", qos)
        self.pub_clock = node.create_publisher(Clock, "/clock", qos)
        self.pub_warning = node.create_publisher(String, f"{ns}/warning", qos)
        self.pub_error = node.create_publisher(String, f"{ns}/error", qos)
        self.pub_rate = node.create_publisher(Float64, f"{ns}/sim/rate", qos)
        self.pub_objects = {
            name: node.create_publisher(PoseStamped, f"/sim/{name}/measured_cp", qos)
            for name in w.objects
        }
        # Publishers nobody listens to are skipped (serialising for no reader costs ~10-40 us
        # each); who listens is re-read every LISTENERS_PERIOD.
        self._listened: set[int] = set()
        self._listeners_at = -1e9
        self._objects_listened = False
        self.sub_jf = node.create_subscription(JointState, f"{ns}/servo_jf", self._on_servo_jf, qos)
        self.sub_wrench = node.create_subscription(
            WrenchStamped, f"{ns}/sim/applied_wrench", self._on_wrench, qos
        )
        self.srv_reset = node.create_service(Trigger, f"{ns}/sim/reset", self._on_reset)
        self.ambf = None  # AMBF's topic set, when `interfaces` names it
        if "ambf" in p["interfaces"]:
            from sim_bridge.adapters.ambf import AmbfAdapter

            self.ambf = AmbfAdapter(self, node)

        # Messages are filled in place every period: no per-period allocation of the shells.
        self.msg_js = JointState()
        self.msg_js.name = list(w.joint_names)
        self.msg_cp, self.msg_cv, self.msg_cf = PoseStamped(), TwistStamped(), WrenchStamped()
        for msg in (self.msg_js, self.msg_cp, self.msg_cv, self.msg_cf):
            msg.header.frame_id = self.frame_id
        self.msg_objects = {name: PoseStamped() for name in w.objects}
        for msg in self.msg_objects.values():
            msg.header.frame_id = self.frame_id
        self.msg_clock = Clock()
        self._String, self._Float64, self._WrenchStamped = String, Float64, WrenchStamped
        self._quat = np.zeros(4)

        self.recording = None
        if p["record"]:
            extra = p["record_topics"] or [f"{ns}/setpoint_cp:geometry_msgs/msg/PoseStamped"]
            self.recording = Recording(node, p["record"], self._recorded_topics(), extra)
            pubs = (
                self.pub_clock,
                self.pub_cp,
                self.pub_cv,
                self.pub_cf,
                *self.pub_objects.values(),
            )
            self._listened = {id(x) for x in pubs}  # recording: every topic, listened to or not
            self._objects_listened = bool(self.pub_objects)
        self.steps_done = 0  # control steps since start (not reset), for the rate
        self.instabilities = 0
        self.failure: Exception | None = None  # what ended the physics thread, if anything
        self.log.info(
            f"{robot.name} as /{self.arm}: {w.n} joints {w.joint_names}, mode {self.mode}, "
            f"physics_dt {w.physics_dt * 1e3:g} ms x {w.n_substeps} = control period "
            f"{w.control_period * 1e3:g} ms, scene objects {w.objects}"
        )

    def _recorded_topics(self) -> dict:
        """Topic -> (type, the publisher or None for a subscription) of our own traffic."""
        ns = f"/{self.arm}"
        topics = {
            f"{ns}/measured_js": ("sensor_msgs/msg/JointState", self.pub_js),
            f"{ns}/measured_cp": ("geometry_msgs/msg/PoseStamped", self.pub_cp),
            f"{ns}/measured_cv": ("geometry_msgs/msg/TwistStamped", self.pub_cv),
            f"{ns}/spatial/measured_cf": ("geometry_msgs/msg/WrenchStamped", self.pub_cf),
            f"{ns}/servo_jf": ("sensor_msgs/msg/JointState", None),
            f"{ns}/sim/applied_wrench": ("geometry_msgs/msg/WrenchStamped", None),
            f"{ns}/error": ("std_msgs/msg/String", self.pub_error),
            f"{ns}/warning": ("std_msgs/msg/String", self.pub_warning),
        }
        for name, pub in self.pub_objects.items():
            topics[f"/sim/{name}/measured_cp"] = ("geometry_msgs/msg/PoseStamped", pub)
        return topics

    def _record(self, publisher_or_topic, msg) -> None:
        if self.recording is not None:
            self.recording.write(publisher_or_topic, msg, self.world.time_ns)

    # --- parameters ---------------------------------------------------------------------

    def _parameters(self) -> dict:
        from rcl_interfaces.msg import ParameterDescriptor

        node = self.node
        dynamic = ParameterDescriptor(dynamic_typing=True)
        defaults = {
            "robot": "mtm",
            "arm": "",
            "physics_dt": 0.001,
            "control_period": 0.001,
            "mode": "realtime",
            "real_time_factor": 1.0,
            "watchdog_timeout": 0.030,
            "lockstep_timeout": 1.0,
            "scene": "",
            "record": "",
            "ambf_namespace": "/ambf/env/",
        }
        p = {name: node.declare_parameter(name, value).value for name, value in defaults.items()}
        p["interfaces"] = list(node.declare_parameter("interfaces", ["crtk"]).value)
        unknown = [i for i in p["interfaces"] if i not in INTERFACES]
        if unknown or "crtk" not in p["interfaces"]:
            raise ValueError(
                f"parameter interfaces must list crtk and optionally ambf {INTERFACES}, "
                f"got {p['interfaces']}"
            )
        # Dynamic typing: [0, 1] (integers) is as good as [0.0, 1.0]; empty means robot.home.
        raw = node.declare_parameter("initial_joint_positions", None, dynamic).value
        if raw is not None and not (
            isinstance(raw, list | tuple | array.array)
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in raw)
        ):
            raise ValueError(
                f"parameter initial_joint_positions must be an array of numbers [rad], got {raw!r}"
            )
        p["initial_joint_positions"] = [float(x) for x in raw] if raw else []
        extra = node.declare_parameter("record_topics", [""]).value
        p["record_topics"] = [t for t in extra if t]
        schedule = node.declare_parameter("wrench_schedule", None, dynamic).value or []
        if len(schedule) % 7 or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x)
            for x in schedule
        ):
            raise ValueError(
                "parameter wrench_schedule must be finite numbers, 7 per push "
                f"(t [s], fx, fy, fz [N], tx, ty, tz [N m]), got {list(schedule)!r}"
            )
        p["wrench_schedule"] = [
            (round(schedule[k] * 1e9), np.array(schedule[k + 1 : k + 7], dtype=float))
            for k in range(0, len(schedule), 7)
        ]
        positive = ("physics_dt", "control_period", "real_time_factor", "watchdog_timeout")
        for name in (*positive, "lockstep_timeout"):
            if not p[name] > 0:
                raise ValueError(f"parameter {name} must be > 0, got {p[name]}")
        if p["mode"] not in MODES:
            raise ValueError(f"parameter mode must be one of {MODES}, got '{p['mode']}'")
        return p

    # --- reporting ----------------------------------------------------------------------

    def _throttled(self, key: str | None) -> bool:
        if key is None:
            return False
        now = time.monotonic()
        if now - self._last_said.get(key, -1e9) < THROTTLE:
            return True
        self._last_said[key] = now
        return False

    def warn(self, text: str, key: str | None = None) -> None:
        """Log a warning and publish it on /<arm>/warning (once a second per key)."""
        if not self._throttled(key):
            self.log.warning(text)
            message = self._String(data=text)
            self.pub_warning.publish(message)
            self._record(self.pub_warning, message)

    def error(self, text: str, key: str | None = None, *, log_level: str = "error") -> None:
        """Log (at `log_level`) and publish on /<arm>/error (once a second per key)."""
        if not self._throttled(key):
            # Separate calls: rclpy's logger pins one severity per call site.
            if log_level == "warning":
                self.log.warning(text)
            else:
                self.log.error(text)
            message = self._String(data=text)
            self.pub_error.publish(message)
            self._record(self.pub_error, message)

    # --- callbacks ----------------------------------------------------------------------

    def _on_servo_jf(self, msg) -> None:
        self.received_jf += 1
        self._record(self.sub_jf.topic_name, msg)
        stamp = _stamp_ns(msg.header.stamp)
        w = self.world
        try:
            tau, clamped = w.check_effort(w.by_name(msg.name, msg.effort))
        except CommandError as exc:
            self.warn(f"servo_jf rejected: {exc}; the last valid command stays", f"jf:{exc.kind}")
            if self.mode == "lockstep" and stamp == self.awaiting_ns:
                self.answered = True  # a (bad) answer: step on with the last valid command
            return
        if clamped:
            over = {n: float(msg.effort[k]) for k, n in enumerate(msg.name or w.joint_names)}
            limits = dict(zip(w.joint_names, w.effort_limits.tolist(), strict=True))
            detail = ", ".join(f"{n} {over[n]:.4g} (limit {limits[n]:.4g})" for n in clamped)
            self.warn(f"servo_jf clamped to the effort limits: {detail}", "jf:clamp")
        if self.mode == "lockstep" and stamp != self.awaiting_ns:
            self.warn(
                f"servo_jf stamped {stamp * 1e-9:.4f} s does not answer the latest state "
                f"({(self.awaiting_ns or 0) * 1e-9:.4f} s); ignored in lockstep",
                "jf:stale",
            )
            return
        with self.lock:
            self.answered = True  # (only read in lockstep)
            self.command = tau
            self.last_command_ns = w.time_ns
            self.armed = True
            if self.tripped:
                self.tripped = False
                self.log.info("servo_jf resumed: watchdog cleared")

    def _on_wrench(self, msg) -> None:
        self._record(self.sub_wrench.topic_name, msg)
        if msg.header.frame_id not in ("", self.frame_id):
            self.warn(
                f"applied_wrench rejected: frame '{msg.header.frame_id}' is not the base frame "
                f"'{self.frame_id}'",
                "wrench:frame",
            )
            return
        f, t = msg.wrench.force, msg.wrench.torque
        at = _stamp_ns(msg.header.stamp)
        try:
            with self.lock:
                wrench = self.world.check_wrench([f.x, f.y, f.z, t.x, t.y, t.z])
                if at > self.world.time_ns:  # stamped ahead: applied at that simulated time
                    self.scheduled.append((at, wrench))
                    self.scheduled.sort(key=lambda item: item[0])
                else:
                    self.world.set_applied_wrench(wrench)
        except CommandError as exc:
            self.warn(f"applied_wrench rejected: {exc}; the last one stays", f"wrench:{exc.kind}")

    def _record_push(self, at: int, wrench: np.ndarray) -> None:
        """A push of the schedule parameter, into the record as if it had been sent."""
        if self.recording is None:
            return
        msg = self._WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(at, 1_000_000_000)
        msg.header.frame_id = self.frame_id
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = (float(x) for x in wrench)
        self._record(self.sub_wrench.topic_name, msg)

    def _on_reset(self, _request, response):
        self.reset()
        response.success = True
        response.message = "reset to the initial state at t = 0"
        self.log.info(response.message)
        return response

    def reset(self) -> None:
        """Back to the initial state (the reset service, AMBF's World/Command/Reset)."""
        with self.lock:
            self._reset_locked()

    def _reset_locked(self) -> None:
        self.world.reset()
        if self.ambf is not None:
            self.ambf.reset()
        self.scheduled = list(self.initial_schedule)
        self.command = self.zero
        self.armed = self.tripped = False
        self.reset_requested = True

    # --- one control period -------------------------------------------------------------

    def publish_state(self) -> int:
        """Publish the current state (all topics); returns its stamp [ns]."""
        w = self.world
        listened = self._listeners()
        with self.lock:  # one consistent sample; only what somebody listens to
            t_ns = w.time_ns
            q, v, effort = w.measured_js()
            T = w.measured_cp() if id(self.pub_cp) in listened else None
            twist = w.measured_cv() if id(self.pub_cv) in listened else None
            wrench = w.measured_cf() if id(self.pub_cf) in listened else None
            objects = w.object_poses() if self._objects_listened else {}
        sec, nanosec = divmod(t_ns, 1_000_000_000)
        if id(self.pub_clock) in listened:
            self.msg_clock.clock.sec, self.msg_clock.clock.nanosec = sec, nanosec
            self.pub_clock.publish(self.msg_clock)
        if id(self.pub_cp) in listened:
            self._stamp(self.msg_cp, sec, nanosec)
            self._fill_pose(self.msg_cp.pose, T)
            self.pub_cp.publish(self.msg_cp)
            self._record(self.pub_cp, self.msg_cp)
        if id(self.pub_cv) in listened:
            self._stamp(self.msg_cv, sec, nanosec)
            lin, ang = self.msg_cv.twist.linear, self.msg_cv.twist.angular
            lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = twist.tolist()
            self.pub_cv.publish(self.msg_cv)
            self._record(self.pub_cv, self.msg_cv)
        if id(self.pub_cf) in listened:
            self._stamp(self.msg_cf, sec, nanosec)
            f, t = self.msg_cf.wrench.force, self.msg_cf.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = wrench.tolist()
            self.pub_cf.publish(self.msg_cf)
            self._record(self.pub_cf, self.msg_cf)
        for name, T_obj in objects.items():
            if id(self.pub_objects[name]) in listened:
                self._stamp(self.msg_objects[name], sec, nanosec)
                self._fill_pose(self.msg_objects[name].pose, T_obj)
                self.pub_objects[name].publish(self.msg_objects[name])
                self._record(self.pub_objects[name], self.msg_objects[name])
        # Always, and last: in lockstep it is what the controller answers, after the rest.
        js = self.msg_js
        self._stamp(js, sec, nanosec)
        js.position, js.velocity, js.effort = _doubles(q), _doubles(v), _doubles(effort)
        self.pub_js.publish(js)
        self._record(self.pub_js, js)
        self.published_js += 1
        if self.ambf is not None:
            self.ambf.publish_state(t_ns)
        return t_ns

    @staticmethod
    def _stamp(msg, sec: int, nanosec: int) -> None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec

    def _listeners(self) -> set[int]:
        """ids of the state publishers that have subscribers (re-read every LISTENERS_PERIOD)."""
        if self.recording is not None:
            return self._listened
        now = time.perf_counter()
        if now - self._listeners_at >= LISTENERS_PERIOD:
            pubs = [self.pub_clock, self.pub_cp, self.pub_cv, self.pub_cf]
            pubs += list(self.pub_objects.values())
            self._listened = {id(p) for p in pubs if p.get_subscription_count()}
            self._objects_listened = any(id(p) in self._listened for p in self.pub_objects.values())
            self._listeners_at = now
        return self._listened

    def _fill_pose(self, pose, T: np.ndarray) -> None:
        p, o = pose.position, pose.orientation
        p.x, p.y, p.z = T[:3, 3].tolist()
        o.w, o.x, o.y, o.z = _quaternion(T[:3, :3], self._quat).tolist()

    def advance(self, effort: np.ndarray | None = None) -> None:
        """Watchdog, then one control period with `effort` (default: the last valid command)."""
        w = self.world
        with self.lock:
            now = w.time_ns
            while self.scheduled and self.scheduled[0][0] <= now:
                at, wrench = self.scheduled.pop(0)
                w.set_applied_wrench(wrench)
                if any(at == a and wrench is x for a, x in self.initial_schedule):
                    self._record_push(at, wrench)
            if self.armed and not self.tripped and now - self.last_command_ns >= self.watchdog_ns:
                self.tripped = True
                self.command = self.zero
                self.error(
                    f"watchdog: no valid servo_jf for {(now - self.last_command_ns) * 1e-6:.0f} ms "
                    f"of simulated time (watchdog_timeout {self.watchdog_ns * 1e-6:.0f} ms) at "
                    f"t = {now * 1e-9:.3f} s; applying zero effort until commands resume"
                )
            tau = self.zero if self.tripped else (self.command if effort is None else effort)
            if self.ambf is not None:  # AMBF's joint commands add to the CRTK ones
                self.ambf.before_step()
                tau = tau + self.ambf.effort(*w.measured_js()[:2])
            w.set_effort(tau)
            stable = w.step()
            if not stable:
                self._reset_locked()
        self.steps_done += 1
        if not stable:
            self.instabilities += 1
            self.error(
                f"{w.instability}; commands and applied wrench cleared "
                f"(instability #{self.instabilities})",
                "unstable",
            )

    # --- loops --------------------------------------------------------------------------

    def run_lockstep(self, executor) -> None:
        """Publish, wait for the answer (spinning the executor), step; until stop."""
        self._wait_for_peers(executor)
        rate = RateMeter(self)
        while not self.stop.is_set():
            with self.lock:
                self.answered = False
                self.reset_requested = False
            self.awaiting_ns = stamp = self.publish_state()
            wait = self.lockstep_timeout if self.armed else FIRST_ANSWER_RETRY
            deadline = time.perf_counter() + wait
            while not (self.answered or self.reset_requested or self.stop.is_set()):
                remaining = deadline - time.perf_counter()
                if remaining <= 0:
                    break
                executor.spin_once(timeout_sec=min(remaining, 0.1))
            if self.stop.is_set():
                break
            if self.reset_requested:
                continue  # publish the reset state and wait for its answer
            if self.answered:
                self.advance()
            elif not self.armed:
                # Nothing answered yet (a controller still connecting): the first state is
                # published again rather than stepped past, so no run starts unanswered.
                self._say_waiting(stamp)
                continue
            else:
                self.error(
                    f"lockstep: no servo_jf answered the state at t = {stamp * 1e-9:.4f} s within "
                    f"lockstep_timeout {self.lockstep_timeout} s; stepping on with zero effort",
                    "lockstep:timeout",
                    log_level="warning",
                )
                self.advance(self.zero)
            rate.tick()

    def close(self) -> None:
        """Finish the recording; log what was published and received."""
        counts = f"measured_js published {self.published_js}, servo_jf received {self.received_jf}"
        if self.recording is not None:
            recorded = self.recording.close()
            self.log.info(f"recorded {self.recording.path}: {counts}; bag counts {recorded}")
        else:
            self.log.info(counts)

    def _say_waiting(self, stamp: int) -> None:
        if not self._said_waiting:
            self._said_waiting = True
            self.log.info(
                f"lockstep: holding t = {stamp * 1e-9:.3f} s until a first servo_jf answers it"
            )

    def _wait_for_peers(self, executor) -> None:
        """Lockstep starts once a controller is there, so no state goes unanswered by design."""
        said = False
        while not self.stop.is_set():
            if self.sub_jf.get_publisher_count() and self.pub_js.get_subscription_count():
                self._listeners_at = -1e9  # whoever is already listening gets every state
                return
            if not said:
                self.log.info(
                    f"lockstep: waiting for a /{self.arm}/servo_jf publisher and a "
                    f"/{self.arm}/measured_js subscriber"
                )
                said = True
            executor.spin_once(timeout_sec=0.05)

    def run_realtime(self) -> None:
        """Physics paced by absolute wall-clock deadlines (own thread); a failure stops all."""
        try:
            self._realtime_loop()
        except Exception as exc:
            self.failure = exc
            self.log.fatal(f"physics thread failed: {exc!r}")
            self.stop.set()
            raise

    def _realtime_loop(self) -> None:
        period = self.world.control_period / self.real_time_factor
        rate = RateMeter(self, period)
        start = time.perf_counter()
        k = 0
        while not self.stop.is_set():
            if self.ambf is not None and self.ambf.throttled():
                self._throttled_period(rate)
                start, k = time.perf_counter(), 0  # free running resumes from now
                continue
            self.publish_state()
            k += 1
            deadline = start + k * period
            now = time.perf_counter()
            if now < deadline:
                time.sleep(deadline - now)
            elif now - deadline > MAX_LAG_PERIODS * period:
                rate.overruns += 1  # stalled (machine busy): re-anchor rather than burst
                start, k = now, 0
            self.advance()
            rate.tick()

    def _throttled_period(self, rate) -> None:
        """AMBF step throttling: the steps the World client granted, at once, then the state
        (also published every idle period while no step is granted)."""
        from sim_bridge.adapters.ambf import IDLE_PERIOD

        for _ in range(self.ambf.wait_for_steps(IDLE_PERIOD)):
            self.advance()
            rate.tick()
        self.publish_state()


class Recording:
    """The simulator's own traffic, written in-process to an MCAP bag (rosbag2 layout): every
    state it published and every command it received, so a lockstep run's record is complete
    whatever the load. Log times are simulated time; `record_topics` entries ("topic" or
    "topic:pkg/msg/Type") are recorded raw as they arrive."""

    def __init__(self, node, path: str, own: dict, extra: list[str]):
        from dvrk_impedance.bags import BagWriter
        from dvrk_impedance.bags.cdr import serialize

        # Our serializer, not rclpy's: its bytes are the wire's (rclpy pads differently).
        self._serialize = serialize
        self.node, self.path = node, path
        self.writer = BagWriter(path)
        self.topic_of = {}  # id(publisher) -> topic
        self.type_of = {}
        for topic, (msg_type, pub) in own.items():
            self.writer.add_topic(topic, msg_type)
            self.type_of[topic] = msg_type
            if pub is not None:
                self.topic_of[id(pub)] = topic
        self.now_ns = 0
        self.pending = {}
        for entry in extra:
            topic, _, msg_type = entry.partition(":")
            self.pending[topic] = msg_type or None
        self._subscribe_pending()
        if self.pending:
            node.create_timer(0.2, self._subscribe_pending)

    def _subscribe_pending(self) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from dvrk_impedance.ros.record import message_class

        known = dict(self.node.get_topic_names_and_types())
        for topic, msg_type in list(self.pending.items()):
            msg_type = msg_type or (known.get(topic) or [None])[0]
            if msg_type is None:
                continue
            del self.pending[topic]
            self.writer.add_topic(topic, msg_type)
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            self.node.create_subscription(
                message_class(msg_type),
                topic,
                lambda data, topic=topic: self.writer.write(topic, data, self.now_ns),
                qos,
                raw=True,
            )

    def write(self, publisher_or_topic, msg, t_ns: int) -> None:
        self.now_ns = t_ns
        topic = self.topic_of.get(id(publisher_or_topic), publisher_or_topic)
        self.writer.write(topic, self._serialize(msg, self.type_of[topic]), t_ns)

    def close(self) -> dict:
        counts = dict(self.writer.message_counts)
        self.writer.close()
        return counts


class RateMeter:
    """Control steps per wall second: published every second, logged with period stats."""

    def __init__(self, sim: Simulator, period: float | None = None):
        self.sim, self.period = sim, period
        self.overruns = 0
        self.periods = np.zeros(10_000)  # ring of step-to-step wall intervals [s]
        self.count = 0
        now = time.perf_counter()
        self.last = now
        self.published_at, self.published_count = now, 0
        self.logged_at, self.logged_count = now, 0

    def tick(self) -> None:
        now = time.perf_counter()
        self.periods[self.count % self.periods.size] = now - self.last
        self.last = now
        self.count += 1
        if now - self.published_at >= RATE_PUBLISH_PERIOD:
            rate = (self.count - self.published_count) / (now - self.published_at)
            self.sim.pub_rate.publish(self.sim._Float64(data=rate))
            self.published_at, self.published_count = now, self.count
        if now - self.logged_at >= RATE_LOG_PERIOD:
            n = min(self.count - self.logged_count, self.periods.size)
            rate = (self.count - self.logged_count) / (now - self.logged_at)
            recent = np.roll(self.periods, -(self.count % self.periods.size))[-n:]
            p50, p99 = np.percentile(recent, [50, 99]) * 1e3
            sim_rate = rate * self.sim.world.control_period
            target = f", target {1.0 / self.period:.1f} Hz" if self.period else ""
            self.sim.log.info(
                f"{self.sim.mode}: {rate:.1f} steps/s{target} ({sim_rate:.2f}x real time), "
                f"period p50 {p50:.3f} ms p99 {p99:.3f} ms max {recent.max() * 1e3:.3f} ms, "
                f"overruns {self.overruns}"
            )
            self.logged_at, self.logged_count = now, self.count


def main(args: list[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from dvrk_impedance.model.robot import DescriptionError

    stop = threading.Event()

    def request_stop(_signum, _frame) -> None:
        stop.set()

    # Our handlers, not rclpy's: the loops finish their period and everything is torn down in
    # order (a context shut down under a running loop raises mid-publish).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    node = rclpy.create_node("dvrk_sim")
    try:
        try:
            sim = Simulator(node, stop)
        except (ValueError, DescriptionError, OSError, yaml.YAMLError) as exc:
            node.get_logger().error(f"dvrk-sim: {exc}")
            return EXIT_BAD_INPUT
        if sim.mode == "lockstep":
            # Its spin_once costs a fraction of SingleThreadedExecutor's: lockstep's round
            # trip is the throughput. (Its spin() is not used: it never fires callbacks here.)
            from rclpy.experimental import EventsExecutor

            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            if sim.mode == "lockstep":
                sim.run_lockstep(executor)
            else:
                # The physics thread must get the GIL back promptly after each sleep.
                sys.setswitchinterval(0.0005)
                physics = threading.Thread(target=sim.run_realtime, name="physics", daemon=True)
                physics.start()
                while not stop.is_set() and physics.is_alive():
                    executor.spin_once(timeout_sec=0.1)
                stop.set()
                physics.join(timeout=2.0)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown(timeout_sec=1.0)
            sim.close()
        if sim.failure is not None:
            return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
