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

import signal
import sys
import threading
import time

import numpy as np
import yaml

from dvrk_impedance.ros import conversions as cv
from sim_bridge import loops, parameters
from sim_bridge.adapters import adapter_class
from sim_bridge.world import CommandError, World

THROTTLE = 1.0  # [s, wall] per kind of warning/error: a 1 kHz stream of one mistake says it once
LISTENERS_PERIOD = 0.1  # [s, wall]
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


class Simulator:
    """The ROS shell around a World: parameters, the simulator's own topics, the interface
    adapters and the two loops. Adapters use `node`, `ns`, `qos`, `frame_id`, `world`,
    `lock`, `listening`/`watch`, `record`/`recorded`, `warn`/`error`, `stamp_ns` and the
    commands (`servo_jf`)."""

    def __init__(self, node, stop: threading.Event):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64, String

        from dvrk_impedance.model.robot import default_arm, load

        self.node, self.stop = node, stop
        self.log = node.get_logger()
        p = parameters.declare(node)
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
        self.ns = f"/{self.arm}"
        self.frame_id = f"{self.arm}_base"
        self.qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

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
        self.published_js = 0  # states published, servo_jf received (for the record)
        self.received_jf = 0
        # Publishers nobody listens to are skipped (serialising for no reader costs ~10-40 us
        # each); who listens is re-read every LISTENERS_PERIOD.
        self._watched: list = []
        self._listened: set[int] = set()
        self._listeners_at = -1e9
        self.recording = None
        if p["record"]:
            from sim_bridge.recording import Recording

            self.recording = Recording(node, p["record"])
        self._String, self._Float64 = String, Float64
        self._sim_topics(Clock, Float64, String)
        # CRTK last: its measured_js closes every state.
        names = [n for n in p["interfaces"] if n != "crtk"] + ["crtk"]
        self.adapters = [adapter_class(name)(self) for name in names]
        self.crtk = self.adapters[-1]
        if self.recording is not None:
            self._listened = {id(x) for x in self._watched}  # recording: every topic
            self.recording.subscribe(
                p["record_topics"] or [f"{self.ns}/setpoint_cp:geometry_msgs/msg/PoseStamped"]
            )
        self.steps_done = 0  # control steps since start (not reset), for the rate
        self.instabilities = 0
        self.failure: Exception | None = None  # what ended the physics thread, if anything
        self.log.info(
            f"{robot.name} as /{self.arm}: {w.n} joints {w.joint_names}, mode {self.mode}, "
            f"physics_dt {w.physics_dt * 1e3:g} ms x {w.n_substeps} = control period "
            f"{w.control_period * 1e3:g} ms, scene objects {w.objects}, interfaces {names}"
        )

    def _sim_topics(self, Clock, Float64, String) -> None:
        """The simulator's own topics: clock, reports, rate, pushes, reset, scene objects."""
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from std_srvs.srv import Trigger

        node, ns, qos = self.node, self.ns, self.qos
        self.pub_clock = node.create_publisher(Clock, "/clock", qos)
        self.pub_warning = node.create_publisher(String, f"{ns}/warning", qos)
        self.pub_error = node.create_publisher(String, f"{ns}/error", qos)
        self.pub_rate = node.create_publisher(Float64, f"{ns}/sim/rate", qos)
        self.pub_objects = {
            name: node.create_publisher(PoseStamped, f"/sim/{name}/measured_cp", qos)
            for name in self.world.objects
        }
        self.sub_wrench = node.create_subscription(
            WrenchStamped, f"{ns}/sim/applied_wrench", self._on_wrench, qos
        )
        self.srv_reset = node.create_service(Trigger, f"{ns}/sim/reset", self._on_reset)
        self.watch(self.pub_clock)
        for pub in self.pub_objects.values():
            self.watch(pub)
        self.recorded(f"{ns}/sim/applied_wrench", "geometry_msgs/msg/WrenchStamped")
        self.recorded(f"{ns}/error", "std_msgs/msg/String", self.pub_error)
        self.recorded(f"{ns}/warning", "std_msgs/msg/String", self.pub_warning)
        for name, pub in self.pub_objects.items():
            self.recorded(f"/sim/{name}/measured_cp", "geometry_msgs/msg/PoseStamped", pub)
        self.msg_clock = Clock()
        self.msg_objects = {name: PoseStamped() for name in self.world.objects}
        for msg in self.msg_objects.values():
            msg.header.frame_id = self.frame_id
        self._WrenchStamped = WrenchStamped

    # --- services for the adapters ------------------------------------------------------

    def watch(self, publisher) -> None:
        """Publish on `publisher` only while somebody subscribes (or while recording)."""
        self._watched.append(publisher)

    def listening(self, publisher) -> bool:
        """Whether a watched publisher has subscribers (re-read every LISTENERS_PERIOD)."""
        if self.recording is None:
            now = time.perf_counter()
            if now - self._listeners_at >= LISTENERS_PERIOD:
                self._listened = {id(p) for p in self._watched if p.get_subscription_count()}
                self._listeners_at = now
        return id(publisher) in self._listened

    def recorded(self, topic: str, msg_type: str, publisher=None) -> None:
        """`topic` is part of the record (when recording)."""
        if self.recording is not None:
            self.recording.add(topic, msg_type, publisher)

    def record(self, publisher_or_topic, msg) -> None:
        if self.recording is not None:
            self.recording.write(publisher_or_topic, msg, self.world.time_ns)

    def stamp_ns(self, t_ns: int) -> int:
        """The header stamp of a state sampled at simulated time t_ns."""
        return t_ns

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
            self.record(self.pub_warning, message)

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
            self.record(self.pub_error, message)

    # --- commands -----------------------------------------------------------------------

    def servo_jf(self, names, effort, stamp: int) -> None:
        """An effort command (n,) by joint name (or in joint order when names are empty),
        answering the state stamped `stamp` [ns] (lockstep)."""
        self.received_jf += 1
        w = self.world
        try:
            tau, clamped = w.check_effort(w.by_name(names, effort))
        except CommandError as exc:
            self.warn(f"servo_jf rejected: {exc}; the last valid command stays", f"jf:{exc.kind}")
            if self.mode == "lockstep" and stamp == self.awaiting_ns:
                self.answered = True  # a (bad) answer: step on with the last valid command
            return
        if clamped:
            over = {n: float(effort[k]) for k, n in enumerate(names or w.joint_names)}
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
        self.record(self.sub_wrench.topic_name, msg)
        if msg.header.frame_id not in ("", self.frame_id):
            self.warn(
                f"applied_wrench rejected: frame '{msg.header.frame_id}' is not the base frame "
                f"'{self.frame_id}'",
                "wrench:frame",
            )
            return
        at = cv.stamp_ns(msg.header.stamp)
        try:
            with self.lock:
                wrench = self.world.check_wrench(cv.wrench_vector(msg.wrench))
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
        cv.set_stamp(msg.header, at)
        msg.header.frame_id = self.frame_id
        cv.fill_wrench(msg.wrench, wrench)
        self.record(self.sub_wrench.topic_name, msg)

    def _on_reset(self, _request, response):
        with self.lock:
            self._reset_locked()
        response.success = True
        response.message = "reset to the initial state at t = 0"
        self.log.info(response.message)
        return response

    def _reset_locked(self) -> None:
        self.world.reset()
        self.scheduled = list(self.initial_schedule)
        self.command = self.zero
        self.armed = self.tripped = False
        self.reset_requested = True

    # --- one control period -------------------------------------------------------------

    def publish_state(self) -> int:
        """Publish the current state on every interface; returns its simulated time [ns]."""
        w = self.world
        t_ns = w.time_ns
        if self.listening(self.pub_clock):
            self.msg_clock.clock.sec, self.msg_clock.clock.nanosec = divmod(t_ns, cv.NS)
            self.pub_clock.publish(self.msg_clock)
        objects = [n for n, pub in self.pub_objects.items() if self.listening(pub)]
        if objects:
            with self.lock:
                poses = w.object_poses()
            stamp = self.stamp_ns(t_ns)
            for name in objects:
                msg, pub = self.msg_objects[name], self.pub_objects[name]
                cv.set_stamp(msg.header, stamp)
                cv.fill_pose(msg.pose, poses[name])
                pub.publish(msg)
                self.record(pub, msg)
        for adapter in self.adapters:
            adapter.publish_state(t_ns)
        self.published_js += 1
        return t_ns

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

    def close(self) -> None:
        """Finish the recording; log what was published and received."""
        counts = f"measured_js published {self.published_js}, servo_jf received {self.received_jf}"
        if self.recording is not None:
            recorded = self.recording.close()
            self.log.info(f"recorded {self.recording.path}: {counts}; bag counts {recorded}")
        else:
            self.log.info(counts)


USAGE = """usage: dvrk-sim [-h | --help] [--params-template] [--ros-args -p NAME:=VALUE ...]

A MuJoCo simulator of one robot arm speaking the dVRK arm interface (CRTK) over ROS 2.
ROS arguments: --ros-args -p NAME:=VALUE (one per parameter), --params-file FILE,
-r __ns:=/NS, -p use_sim_time:=true. --params-template prints a parameters file of every
default. Parameters:
"""


def _usage(argv: list[str]) -> int | None:
    """Handle --help / --params-template (before any ROS argument); None: run the node."""
    ours = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in ours or "--help" in ours:
        print(USAGE + parameters.table())
        return 0
    if "--params-template" in ours:
        print(parameters.template(), end="")
        return 0
    return None


def main(args: list[str] | None = None) -> int:
    done = _usage(sys.argv[1:] if args is None else list(args))
    if done is not None:
        return done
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
                loops.run_lockstep(sim, executor)
            else:
                # The physics thread must get the GIL back promptly after each sleep.
                sys.setswitchinterval(0.0005)
                physics = threading.Thread(
                    target=loops.run_realtime, args=(sim,), name="physics", daemon=True
                )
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
