"""AMBF's topic set for the simulator: ambf_msgs in, numpy to the world core and back.

Under `namespace` (default /ambf/env/), for every body of the robot (names with spaces
stripped, as AMBF does):

- `<body>/State` (ambf_msgs/RigidBodyState): world-frame pose and twist, the Cartesian wrench
  applied to the body, mass, principal inertia `p_inertia` (AMBF: pInertia), `sim_step`, `sim_time`,
  `wall_time` (since the simulator started); the root body also carries `joint_names`,
  `joint_positions`, `joint_velocities`, `joint_efforts` of the multibody's actuated joints.
- `<body>/Command` (ambf_msgs/RigidBodyCmd): `joint_cmds` with per-joint `joint_cmds_types`
  (TYPE_FORCE, TYPE_POSITION, TYPE_VELOCITY; position and velocity through the joint PID),
  taken on the root body; `wrench` (TYPE_FORCE `cartesian_cmd_type`), world axes, at the
  body's centre of mass, on any body, within the simulator's `max_applied_force` and
  `max_applied_torque`.
- `World/State` (ambf_msgs/WorldState): sim_step, sim_time, wall_time, dynamic_loop_freq.
- `World/Command` (ambf_msgs/WorldCmd): step throttling (see sim_bridge.multibody);
  `World/Command/Reset` (std_msgs/Empty): back to the initial state, as AMBF's.

States go out after every physics step while the world is throttled or a body is commanded,
at 50 Hz otherwise (AMBF's idle rate), and only on topics somebody subscribes to. A body
Command older than 0.5 s (wall) drops that body's commands (zero effort). Bad commands are
refused whole, with a message naming the topic and the field on the arm's `error` topic.
The watchdogs count wall time while the simulator runs (a stall of its own process, e.g. on a
loaded machine, does not count: the commands may be queued, unread).
"""

from __future__ import annotations

import array
import threading
import time

import numpy as np

from sim_bridge.multibody import (
    WATCHDOG_TIMEOUT,
    JointServo,
    StepThrottle,
    apply_body_wrenches,
    body_states,
    joint_gains,
    topic_name,
)
from sim_bridge.parameters import check_push
from sim_bridge.world import CommandError

__all__ = ["AmbfAdapter", "DEFAULT_NAMESPACE", "IDLE_PERIOD"]

DEFAULT_NAMESPACE = "/ambf/env/"
IDLE_PERIOD = 0.02  # [s, wall] AMBF's 50 Hz state rate when nothing is commanded
# [s, wall] a gap this long between two turns of the physics loop (which turns at least every
# IDLE_PERIOD) means the process was not running: that time does not count toward the
# watchdogs, since the client's commands may be waiting, unread, in the queue.
STALL_GAP = 0.1


def _floats(x: np.ndarray) -> array.array:
    return array.array("f", np.asarray(x, dtype=np.float32).tobytes())


class AmbfAdapter:
    """AMBF's topics on a Simulator (its world, lock, error reporting and stamps).

    The simulator calls, from its physics thread: `before_step()` and `effort(q, v)` inside
    each control period (under its lock), `publish_state(t_ns)` after it, `reset()` with the
    world's, and in realtime mode `throttled()` / `wait_for_steps()` to let the World client
    gate the clock. namespace: default the node's `ambf_namespace` parameter."""

    def __init__(self, sim, node=None, *, namespace: str | None = None):
        from ambf_msgs.msg import RigidBodyCmd, RigidBodyState, WorldCmd, WorldState
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Empty

        node = node or sim.node
        if namespace is None:
            namespace = node.get_parameter("ambf_namespace").value
        self.sim, self.world = sim, sim.world
        w = self.world
        d = w.robot.description
        ns = "/" + namespace.strip("/") + "/"
        self.namespace = ns
        self.root = d.root
        self.body_names = [d.root, *(j.child for j in d.joints)]
        self.body_ids = [w.model.body(name).id for name in self.body_names]
        self.servo = JointServo(
            w.joint_names, joint_gains(w.robot), w.control_period, limits=w.robot.joint_limits
        )
        self.throttle = StepThrottle()
        self.condition = threading.Condition()  # the throttle, shared with the physics thread
        self.start = time.monotonic()
        self.wrenches: dict[int, np.ndarray] = {}  # body id -> (6,) applied wrench
        self.commanded_at = {name: -np.inf for name in self.body_names}
        self._published_at = -np.inf
        self._generation = -1  # of the audience the two below were derived from
        self._listened: list[int] = []
        self._world_listened = False
        self._throttled = False
        self._said: set[str] = set()
        self._alive_at = time.monotonic()

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.topics = {name: ns + topic_name(name) for name in self.body_names}
        self.pub_bodies = [
            node.create_publisher(RigidBodyState, self.topics[name] + "/State", qos)
            for name in self.body_names
        ]
        self.subs = [
            node.create_subscription(
                RigidBodyCmd,
                self.topics[name] + "/Command",
                lambda msg, name=name: self._on_body_command(name, msg),
                qos,
            )
            for name in self.body_names
        ]
        self.pub_world = node.create_publisher(WorldState, ns + "World/State", qos)
        for pub in [*self.pub_bodies, self.pub_world]:  # states only for their readers
            sim.audience.watch(pub)
        self.subs.append(
            node.create_subscription(WorldCmd, ns + "World/Command", self._on_world_command, qos)
        )
        self.subs.append(
            node.create_subscription(Empty, ns + "World/Command/Reset", self._on_reset, qos)
        )
        self.msg_bodies = [self._body_message(RigidBodyState(), name) for name in self.body_names]
        self.msg_world = WorldState()
        self.msg_world.dynamic_loop_freq = round(1.0 / w.control_period)
        self._force_type = RigidBodyCmd.TYPE_FORCE
        gains = self.servo.gains
        sim.log.info(
            f"AMBF interface under {ns}: bodies {[topic_name(n) for n in self.body_names]}, "
            f"joint PID (P, I, D) "
            + ", ".join(
                f"{n} ({p:.3g}, {i:.3g}, {dd:.3g}) {src}"
                for n, p, i, dd, src in zip(
                    w.joint_names, gains.P, gains.I, gains.D, gains.source, strict=True
                )
            )
        )

    def _body_message(self, msg, name: str):
        d = self.world.robot.description
        msg.name.data = topic_name(name)
        msg.identifier.data = d.bodies[name].key
        below, frontier = [], [name]
        while frontier:
            kids = [j.child for j in d.joints if j.parent in frontier]
            below += kids
            frontier = kids
        msg.children_names = [topic_name(n) for n in below]
        msg.header.frame_id = "World"
        if name == self.root:
            msg.joint_names = list(self.world.joint_names)
        return msg

    # --- commands (executor thread) -----------------------------------------------------

    def _refuse(self, topic: str, exc: CommandError) -> None:
        self.sim.error(
            f"AMBF command rejected on {topic}: {exc}; nothing applied",
            f"ambf:{topic}:{exc.kind}",
        )

    def _on_body_command(self, name: str, msg) -> None:
        topic = self.topics[name] + "/Command"
        try:
            wrench = self._check_cartesian(msg)
            joint = None
            if len(msg.joint_cmds) or len(msg.joint_cmds_types):
                if name != self.root:
                    raise CommandError(
                        f"joint_cmds: joints are commanded on the multibody's root body "
                        f"{self.topics[self.root]}/Command, not on {topic_name(name)}",
                        "body",
                    )
                joint = self.servo.check(msg.joint_cmds_types, msg.joint_cmds)
        except CommandError as exc:
            self._refuse(topic, exc)
            return
        now = time.monotonic()
        b = self.body_ids[self.body_names.index(name)]
        with self.sim.lock:
            if np.any(wrench):
                self.wrenches[b] = wrench
            else:
                self.wrenches.pop(b, None)
            if name == self.root:
                q = self.world.measured_js()[0]
                types, values = joint if joint is not None else (np.zeros(0), np.zeros(0))
                self.servo.command(types, values, q, now)
            self.commanded_at[name] = now
        self._said.discard(name)

    def _check_cartesian(self, msg) -> np.ndarray:
        if msg.cartesian_cmd_type != self._force_type:
            raise CommandError(
                f"cartesian_cmd_type: {msg.cartesian_cmd_type} unsupported: a body of the "
                f"multibody takes TYPE_FORCE ({self._force_type}) only; move it through the "
                "root body's joint_cmds",
                "type",
            )
        f, t = msg.wrench.force, msg.wrench.torque
        wrench = np.array([f.x, f.y, f.z, t.x, t.y, t.z])
        if not np.all(np.isfinite(wrench)):
            bad = np.flatnonzero(~np.isfinite(wrench)).tolist()
            raise CommandError(f"wrench: non-finite values at indices {bad}", "non-finite")
        check_push(wrench, *self.sim.push_limits, "wrench")
        return wrench

    def _on_world_command(self, msg) -> None:
        with self.condition:
            self.throttle.command(
                msg.enable_step_throttling, msg.step_clock, msg.n_skip_steps, time.monotonic()
            )
            self.condition.notify_all()

    def _on_reset(self, _msg) -> None:
        with self.sim.lock:
            self.sim.reset_locked()
        self.sim.log.info("AMBF World/Command/Reset: back to the initial state at t = 0")

    # --- the control period (physics thread, under the simulator's lock) --------------

    def effort(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(n,) the AMBF joint commands' torque for this control period [N m]."""
        return self.servo.effort(q, v)

    def _alive(self, now: float) -> None:
        """Push the watchdogs' clocks past a stall of this process (see STALL_GAP); physics
        thread, under the simulator's lock."""
        gap, self._alive_at = now - self._alive_at, now
        if gap > STALL_GAP:
            for name in self.commanded_at:
                self.commanded_at[name] += gap
            self.servo.commanded_at += gap
            with self.condition:
                self.throttle.commanded_at += gap

    def before_step(self) -> None:
        """Watchdogs (wall clock), then the bodies' wrenches into the world."""
        now = time.monotonic()
        self._alive(now)
        for name, b in zip(self.body_names, self.body_ids, strict=True):
            if name in self._said or now - self.commanded_at[name] <= WATCHDOG_TIMEOUT:
                continue
            if self.commanded_at[name] == -np.inf:
                continue
            self._said.add(name)
            self.wrenches.pop(b, None)
            if name == self.root:
                self.servo.watchdog(now)
            self.sim.error(
                f"AMBF watchdog: no Command on {self.topics[name]}/Command for "
                f"{WATCHDOG_TIMEOUT} s (wall); its commands reset to zero effort",
                f"ambf:watchdog:{name}",
                log_level="warning",
            )
        if self.wrenches or self.world.data.qfrc_applied.any():
            apply_body_wrenches(self.world.model, self.world.data, self.wrenches)

    def reset(self) -> None:
        """The world was reset: every body's commands dropped (zero effort, no wrench), the
        watchdogs quiet until the next Command (a wrench that made the world unstable must
        not do it again after the reset)."""
        self.servo.drop()
        self.wrenches.clear()
        self.commanded_at = dict.fromkeys(self.commanded_at, -np.inf)
        self._said.clear()

    # --- step throttling (realtime loop) ------------------------------------------------

    def throttled(self) -> bool:
        """Whether a World client holds the clock (logs when it takes or releases it)."""
        with self.sim.lock:
            self._alive(time.monotonic())
        with self.condition:
            now = time.monotonic()
            silent = self.throttle.enabled and now - self.throttle.commanded_at > WATCHDOG_TIMEOUT
            held = self.throttle.throttled(now)
        if held != self._throttled:
            self._throttled = held
            if held:
                self.sim.log.info("AMBF step throttling on: the World client steps the clock")
            elif silent:
                self.sim.error(
                    f"AMBF watchdog: no Command on {self.namespace}World/Command for "
                    f"{WATCHDOG_TIMEOUT} s (wall); step throttling released, the world runs free",
                    "ambf:watchdog:World",
                    log_level="warning",
                )
            else:
                self.sim.log.info("AMBF step throttling off: the world runs free")
        return held

    def wait_for_steps(self, timeout: float) -> int:
        """Steps the World client granted (0 if none within timeout [s])."""
        with self.condition:
            t = self.throttle
            self.condition.wait_for(lambda: t.owed or not t.enabled, timeout)
            return self.throttle.take()

    # --- states (physics thread) ----------------------------------------------------------

    def _listeners(self) -> None:
        """Which bodies' states and whether the world's somebody reads (the simulator's
        audience, re-derived when it changes)."""
        audience = self.sim.audience
        ids = audience.listened()
        if audience.generation != self._generation:
            self._generation = audience.generation
            self._listened = [k for k, p in enumerate(self.pub_bodies) if id(p) in ids]
            self._world_listened = id(self.pub_world) in ids

    def publish_state(self, t_ns: int | None = None) -> None:
        """States of the world and the bodies, at the physics rate while something is
        commanded or the world is throttled, else every IDLE_PERIOD. (t_ns: the simulated
        time the simulator is publishing; the sample is taken here, under its lock.)"""
        now = time.monotonic()
        busy = self._throttled or not self.servo.expired or bool(self.wrenches)
        if not busy and now - self._published_at < IDLE_PERIOD:
            return
        self._published_at = now
        self._listeners()
        if not (self._listened or self._world_listened):
            return
        w = self.world
        with self.sim.lock:
            steps, t_ns = w.steps, w.time_ns
            q, v, effort = (x.copy() for x in w.measured_js())
            ids = [self.body_ids[k] for k in self._listened]
            states = body_states(w.model, w.data, ids)
            wrenches = [self.wrenches.get(b) for b in ids]
        stamp = self.sim.stamp_ns(t_ns)
        sec, nanosec = divmod(stamp, 1_000_000_000)
        wall = now - self.start
        if self._world_listened:
            m = self.msg_world
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
            m.sim_step, m.sim_time, m.wall_time = steps, t_ns * 1e-9, wall
            self.pub_world.publish(m)
        for k, s, wrench in zip(self._listened, states, wrenches, strict=True):
            m = self.msg_bodies[k]
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
            m.sim_step, m.sim_time, m.wall_time = steps, t_ns * 1e-9, wall
            m.mass = s.mass
            m.p_inertia.x, m.p_inertia.y, m.p_inertia.z = s.inertia.tolist()
            p, o = m.pose.position, m.pose.orientation
            p.x, p.y, p.z = s.position.tolist()
            o.w, o.x, o.y, o.z = s.quaternion.tolist()
            lin, ang = m.twist.linear, m.twist.angular
            lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = s.twist.tolist()
            f, t = m.wrench.force, m.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = (np.zeros(6) if wrench is None else wrench).tolist()
            if self.body_names[k] == self.root:
                m.joint_positions, m.joint_velocities = _floats(q), _floats(v)
                m.joint_efforts = _floats(effort)
            self.pub_bodies[k].publish(m)
