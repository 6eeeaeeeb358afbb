"""dvrk-sim: a MuJoCo world that behaves as a dVRK arm over ROS 2 (CRTK names).

    dvrk-sim --ros-args -p robot:=mtm                       # MTMR, real time, 1 kHz
    dvrk-sim --ros-args -p robot:=kuka -p mode:=lockstep    # KUKA, stepped by its controller
    dvrk-sim --help                                         # usage and the parameter table

The node: parameters (`sim_bridge.parameters`), the World (`sim_bridge.world`), the arm's own
controller (`sim_bridge.arm`), the interface adapters (`sim_bridge.adapters`: the simulator's
own topics, CRTK, ...), the two loops (`sim_bridge.loops`) and recording
(`sim_bridge.recording`). Reports go to /<arm>/error (refused commands, faults, watchdog,
instabilities, as the dVRK does) and /<arm>/warning (clamped efforts, stale answers, rejected
sim controls). The topic table, the state machine and the modes are in the README.

Safety: a servo_jf stream silent for `watchdog_timeout` (simulated) gets zero effort; bad
commands are refused whole, efforts clamped; a non-finite state resets the world.
"""

from __future__ import annotations

import signal
import sys
import threading
import time

import numpy as np
import yaml

from dvrk_impedance.errors import EXIT_BAD_INPUT
from dvrk_impedance.model.mujoco_model import load_scene
from dvrk_impedance.parameter_spec import cli
from dvrk_impedance.ros.common import use_realtime_priority
from dvrk_impedance.topics import controller_setpoint_cp
from sim_bridge import loops, parameters
from sim_bridge.adapters import adapter_class
from sim_bridge.adapters.sim_control import SimControl
from sim_bridge.arm import Arm, Mode, Refused
from sim_bridge.audience import Audience
from sim_bridge.compiled_world import CompiledWorld
from sim_bridge.reports import ReportFilter
from sim_bridge.world import CommandError, World


class Simulator:
    """The ROS shell around the World and the arm (`core`). Adapters use `node`, `ns`, `qos`,
    `frame_id`, `world`, `core`, `lock`, `audience` (who reads what), `send`, `record`/`recorded`,
    `warn`/`error`, `stamp_ns`, `command` and `servo_jf`."""

    def __init__(self, node, stop: threading.Event):
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from dvrk_impedance.calibration import loading as calibration
        from dvrk_impedance.model.robot import default_arm

        self.node, self.stop = node, stop
        self.log = node.get_logger()
        p = parameters.declare(node)
        # Before the physics thread starts: it inherits the policy.
        use_realtime_priority("dvrk-sim", p["realtime_priority"])
        robot = calibration.load(p["robot"], p["overlay"])
        self.arm = p["arm"] or default_arm(p["robot"], robot)
        initial = p["initial_joint_positions"]
        self.world = (CompiledWorld if p["engine"] == "compiled" else World)(
            robot,
            scene=load_scene(p["scene"]),
            physics_dt=p["physics_dt"],
            control_period=p["control_period"],
            initial_joint_positions=initial if initial else None,
        )
        w = self.world
        self.mode = p["mode"]
        self.engine = p["engine"]
        self.real_time_factor = p["real_time_factor"]
        self.watchdog_ns = round(p["watchdog_timeout"] * 1e9)
        self.lockstep_timeout = p["lockstep_timeout"]
        self.ns = f"/{self.arm}"
        self.frame_id = f"{self.arm}_base"
        self.qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

        self.lock = threading.Lock()  # World, arm and command state, shared by both threads
        self.core = self._make_arm(p, robot)
        self.kinematics = robot.copy()  # for the services (the executor's thread)
        self.zero = np.zeros(w.n)
        self.state_every = (
            max(1, round(1.0 / (p["state_rate"] * w.control_period))) if p["state_rate"] else 1
        )
        self.last_command_ns = 0  # simulated time of the last valid servo_jf
        self.armed = False  # the watchdog arms at the first valid command
        self.tripped = False
        self.awaiting_ns: int | None = None  # lockstep: stamp of the state waiting for its answer
        self.answered = False
        self.reset_requested = False
        # Pushes due at a simulated time [ns]: from the wrench_schedule parameter (part of the
        # initial state, re-armed by reset) and from applied_wrench messages stamped ahead.
        self.push_limits = p["max_applied_force"], p["max_applied_torque"]  # [N, N m]
        self.initial_schedule = sorted(p["wrench_schedule"], key=lambda item: item[0])
        self.scheduled: list[tuple[int, np.ndarray]] = list(self.initial_schedule)
        self._said_waiting = False
        self._reports = ReportFilter()  # what reaches error / warning (both share it)
        self.published_js = 0  # states published, servo_jf received (for the record)
        self.received_jf = 0
        self.audience = Audience()  # publishers nobody reads are skipped
        self.recording = None
        if p["record"]:
            from sim_bridge.recording import Recording

            self.recording = Recording(node, p["record"])
            self._record_frames(p)
        names = self._interfaces(p)
        self.steps_done = 0  # control steps since start (not reset), for the rate
        self.instabilities = 0
        self.failure: Exception | None = None  # what ended the physics thread, if anything
        self.log.info(
            f"{robot.name} as /{self.arm}: {w.n} joints {w.joint_names}, mode {self.mode}, "
            f"physics_dt {w.physics_dt * 1e3:g} ms x {w.n_substeps} = control period "
            f"{w.control_period * 1e3:g} ms, scene objects {w.objects}, interfaces {names}"
        )

    def _interfaces(self, p: dict) -> list[str]:
        """Reports, then the adapters: the simulator's own topics first, CRTK last (its
        measured_js closes every state); returns the interface names."""
        from std_msgs.msg import String

        node, ns, self._String = self.node, self.ns, String
        self.pub_warning = node.create_publisher(String, f"{ns}/warning", self.qos)
        self.pub_error = node.create_publisher(String, f"{ns}/error", self.qos)
        self.recorded(f"{ns}/error", "std_msgs/msg/String", self.pub_error)
        self.recorded(f"{ns}/warning", "std_msgs/msg/String", self.pub_warning)
        self.control = SimControl(self)
        names = [n for n in p["interfaces"] if n != "crtk"] + ["crtk"]
        self.adapters = [self.control] + [adapter_class(name)(self) for name in names]
        self.crtk = self.adapters[-1]
        # AMBF's interface also takes part in each period: joint commands, step throttling.
        self.ambf = self.adapters[1 + names.index("ambf")] if "ambf" in names else None
        if self.recording is not None:
            self.recording.subscribe(
                p["record_topics"]
                or [f"{controller_setpoint_cp(self.arm)}:geometry_msgs/msg/PoseStamped"]
            )
        return names

    def _record_frames(self, p: dict) -> None:
        """The bag also gets what Foxglove shows in 3D, from the world's own state: /tf of
        every link, the URDF on /robot_description, the scene as markers; and which robot and
        scene ran (dvrk-render reads it)."""
        from dvrk_impedance.viz.foxglove import Recorder

        writer = self.recording.writer
        self.frames = Recorder(writer, self.world, base_frame=self.frame_id)
        writer.add_metadata(
            "dvrk_impedance", {"robot": p["robot"], "scene": p["scene"], "arm": self.arm}
        )

    def _make_arm(self, p: dict, robot) -> Arm:
        arm = parameters.make_arm(p, self.world, robot.copy())
        self.node.add_on_set_parameters_callback(self._on_parameters)
        return arm

    def _on_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult

        try:
            with self.lock:
                parameters.apply_dynamic(self.core, {x.name: x.value for x in params})
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # --- services for the adapters ------------------------------------------------------

    def send(self, publisher, msg) -> None:
        """Publish msg if somebody reads `publisher` (`audience.heard`), and write it if the
        record has it."""
        if self.audience.heard(publisher):
            publisher.publish(msg)
        self.record(publisher, msg)

    def recorded(self, topic: str, msg_type: str, publisher=None) -> None:
        """`topic` is part of the record (when recording): published every state."""
        if self.recording is not None:
            self.recording.add(topic, msg_type, publisher)
            if publisher is not None:
                self.audience.record(publisher)

    def record(self, publisher_or_topic, msg, t_ns: int | None = None) -> None:
        """Write msg if its topic is part of the record: a topic named, or a publisher the
        record has (`recorded`); the others are published only (e.g. setpoint_js). Logged at
        t_ns [ns] of simulated time (the time its content was sampled; default: now)."""
        if self.recording is not None and (
            isinstance(publisher_or_topic, str) or self.audience.is_recorded(publisher_or_topic)
        ):
            at = self.world.time_ns if t_ns is None else t_ns
            self.recording.write(publisher_or_topic, msg, at)

    def stamp_ns(self, t_ns: int) -> int:
        """The header stamp of a state sampled at simulated time t_ns: the ROS clock in
        realtime (wall time unless use_sim_time), as the real arm stamps; simulated time in
        lockstep (a controller answers a state by its stamp)."""
        if self.mode == "realtime":
            return self.node.get_clock().now().nanoseconds
        return t_ns

    def command(self, verb: str, apply, *args, **kwargs) -> bool:
        """Apply one command to the arm under the lock; a refusal is reported on error (the
        dVRK's convention) and changes nothing. Returns whether it was applied."""
        at = None
        try:
            with self.lock:
                apply(*args, **kwargs)
                at = self.world.time_ns
            ok = True
        except Refused as exc:
            self.error(str(exc), f"refused:{verb}")
            ok = False
        self.deliver(at)
        return ok

    def deliver(self, at: int | None = None) -> None:
        """Hand what the arm said (state changes, goals, faults) to the adapters, with the
        simulated time [ns] it said it at: `at` (a command's, taken as it was applied: the
        physics may run periods before this), else now."""
        with self.lock:
            outbox, self.core.outbox = self.core.outbox, []
            at = self.world.time_ns if at is None else at
        if not outbox:
            return
        for kind, text in outbox:
            if kind == "error":
                self.error(text)
        for adapter in self.adapters:
            on_arm = getattr(adapter, "on_arm", None)
            if on_arm is not None:
                on_arm(outbox, at)

    # --- reporting ----------------------------------------------------------------------

    def warn(self, text: str, kind: str | None = None) -> None:
        """Log a warning and publish it on /<arm>/warning (see `sim_bridge.reports`)."""
        text = self._reports.admit(text, kind, time.monotonic())
        if text is not None:
            self.log.warning(text)
            message = self._String(data=text)
            self.pub_warning.publish(message)
            self.record(self.pub_warning, message)

    def error(self, text: str, kind: str | None = None, *, log_level: str = "error") -> None:
        """Log (at `log_level`) and publish on /<arm>/error (see `sim_bridge.reports`)."""
        text = self._reports.admit(text, kind, time.monotonic())
        if text is not None:
            # Separate calls: rclpy's logger pins one severity per call site.
            if log_level == "warning":
                self.log.warning(text)
            else:
                self.log.error(text)
            message = self._String(data=text)
            self.pub_error.publish(message)
            self.record(self.pub_error, message)

    # --- commands -----------------------------------------------------------------------

    def servo_jf(self, names, effort, stamp: int, *, checked: bool = False) -> bool:
        """An effort command (n,) by joint name (or in joint order when names are empty),
        answering the state stamped `stamp` [ns] (lockstep). checked: `effort` is in joint
        order, finite and within the effort limits already (the compiled reader's). Returns
        whether the names and values were valid (clamped ones are)."""
        self.received_jf += 1
        w = self.world
        lockstep = self.mode == "lockstep" and self.awaiting_ns is not None
        if checked:
            tau = effort
        else:
            try:
                tau, clamped = w.check_effort(w.by_name(names, effort))
            except CommandError as exc:
                self.error(
                    f"servo_jf refused: {exc}; the last valid command stays", f"jf:{exc.kind}"
                )
                if lockstep and stamp == self.awaiting_ns:
                    self.answered = True  # a (bad) answer: step on with the last valid command
                return False
            if clamped:
                over = {n: float(effort[k]) for k, n in enumerate(names or w.joint_names)}
                limits = dict(zip(w.joint_names, w.effort_limits.tolist(), strict=True))
                detail = ", ".join(f"{n} {over[n]:.4g} (limit {limits[n]:.4g})" for n in clamped)
                self.warn(f"servo_jf clamped to the effort limits: {detail}", "jf:clamp")
        if lockstep and stamp != self.awaiting_ns:
            self.warn(
                f"servo_jf stamped {stamp * 1e-9:.4f} s does not answer the latest state "
                f"({(self.awaiting_ns or 0) * 1e-9:.4f} s); ignored in lockstep",
                "jf:stale",
            )
            return True
        if not self.command("servo_jf", self.core.servo_jf, tau):
            if lockstep and stamp == self.awaiting_ns:
                self.answered = True
            return True
        with self.lock:
            self.answered = True  # (only read in lockstep)
            self.last_command_ns = w.time_ns
            self.armed = True
            if self.tripped:
                self.tripped = False
                self.log.info("servo_jf resumed: watchdog cleared")
        return True

    def reset_locked(self) -> None:
        """Back to the initial state: the world, the arm and every interface's commands."""
        self.world.reset()
        self.core.reset(self.world.initial_joint_positions)
        for adapter in self.adapters:
            if hasattr(adapter, "reset"):
                adapter.reset()
        self.scheduled = list(self.initial_schedule)
        self.armed = self.tripped = False
        self.reset_requested = True

    # --- one control period -------------------------------------------------------------

    def publish_state(self) -> int:
        """Publish the current state on every interface; returns its simulated time [ns]."""
        t_ns = self.world.time_ns
        for adapter in self.adapters:
            adapter.publish_state(t_ns)
        if self.recording is not None:
            self.frames.record(t_ns)
        self.published_js += 1
        return t_ns

    def advance(self, effort: np.ndarray | None = None) -> None:
        """Watchdog, then one control period: the arm's own torque, or `effort` if given."""
        w, arm = self.world, self.core
        with self.lock:
            now = w.time_ns
            while self.scheduled and self.scheduled[0][0] <= now:
                at, wrench = self.scheduled.pop(0)
                w.set_applied_wrench(wrench)
                if any(at == a and wrench is x for a, x in self.initial_schedule):
                    self.control.record_push(at, wrench)
            if arm.mode is not Mode.EFFORT:
                self.armed = self.tripped = False  # the watchdog guards servo_jf streams only
            elif self.armed and not self.tripped and now - self.last_command_ns >= self.watchdog_ns:
                self.tripped = True
                arm.tau_cmd = self.zero
                self.error(
                    f"watchdog: no valid servo_jf for {(now - self.last_command_ns) * 1e-6:.0f} ms "
                    f"of simulated time (watchdog_timeout {self.watchdog_ns * 1e-6:.0f} ms) at "
                    f"t = {now * 1e-9:.3f} s; applying zero effort until commands resume"
                )
            q, v, _ = w.measured_js()
            tau = arm.update(q, v)
            if self.ambf is not None:  # AMBF's joint efforts add to the arm's own torque
                self.ambf.before_step()
                tau = tau + self.ambf.effort(q, v)
            w.set_effort(tau if effort is None else effort)
            stable = w.step()
            if not stable:
                self.reset_locked()
        self.steps_done += 1
        if arm.outbox:
            self.deliver()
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


def main(args: list[str] | None = None) -> int:
    argv = sys.argv[1:] if args is None else list(args)
    summary = (
        "A MuJoCo simulator of one robot arm speaking the dVRK arm interface (CRTK) over ROS 2."
    )
    done = cli(argv, prog="dvrk-sim", summary=summary, specs=parameters.PARAMETERS)
    if done is not None:
        return done
    import rclpy
    from rclpy.executors import ExternalShutdownException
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
        # Its spin_once costs a fraction of SingleThreadedExecutor's: lockstep's round trip is
        # the throughput, and in realtime the executor thread, sharing the GIL with the
        # physics, took a third of the servo_jf stream with SingleThreadedExecutor (its
        # queue overflowed). (Its spin() is not used: it never fires callbacks here.)
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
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
