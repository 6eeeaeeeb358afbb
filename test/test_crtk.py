"""The simulator as a drop-in dVRK arm, over real DDS: clients written only against the CRTK
conventions (rclpy, crtk_msgs and the standard messages, none of our code) drive dvrk-sim in
realtime mode, as they would drive a real arm. Each test has its own ROS domain.

Physical claims use independent quantities: the measured joints against the commands sent,
the goal times against the closed-form duration of the planned profile, the contact wrench
the simulator reports against the commanded force, and the tip's acceleration against the
model's Lambda^-1 F.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import wall_clock
from crtk_msgs.msg import OperatingState, StringStamped
from crtk_msgs.srv import QueryInverseKinematics
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
# Subscribing to a latched topic: every message kept (a move's busy state and its end, taken
# late by a loaded process, left only the end in a queue of one).
LATCHED_ALL = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
MOVE_VELOCITY, MOVE_ACCELERATION = 1.0, 2.0  # [rad/s, rad/s^2] the simulator's defaults


def pose_of(msg) -> np.ndarray:
    """(4, 4) of a geometry_msgs/Pose (quaternion to matrix, by hand: no project code)."""
    p, o = msg.position, msg.orientation
    w, x, y, z = o.w, o.x, o.y, o.z
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = p.x, p.y, p.z
    return T


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(Ra.T @ Rb) - 1) / 2)))


class ArmClient:
    """A CRTK client of one arm: latest messages, errors, and the state machine calls."""

    def __init__(self, peer, arm: str = "MTMR"):
        self.peer, node, ns = peer, peer.node, f"/{arm}"
        self.last: dict[str, object] = {}
        self.history: dict[str, list] = {"measured_js": [], "measured_cv": [], "goal_reached": []}
        self.errors: list[str] = []
        self.states: list[OperatingState] = []
        self.clock = None
        for topic, msg_type in (
            ("measured_js", JointState),
            ("setpoint_js", JointState),
            ("measured_cp", PoseStamped),
            ("measured_cv", TwistStamped),
            ("spatial/measured_cf", WrenchStamped),
            ("goal_reached", Bool),
        ):
            node.create_subscription(msg_type, f"{ns}/{topic}", self._keeper(topic), QOS)
        node.create_subscription(String, f"{ns}/error", lambda m: self.errors.append(m.data), QOS)
        node.create_subscription(
            OperatingState, f"{ns}/operating_state", self._on_state, LATCHED_ALL
        )
        node.create_subscription(Clock, "/clock", self._on_clock, QOS)
        self.pub = {}
        for topic, msg_type in (
            ("state_command", StringStamped),
            ("servo_jp", JointState),
            ("move_jp", JointState),
            ("servo_cp", PoseStamped),
            ("move_cp", PoseStamped),
            ("body/servo_cf", WrenchStamped),
            ("spatial/servo_cf", WrenchStamped),
            ("use_gravity_compensation", Bool),
        ):
            self.pub[topic] = node.create_publisher(msg_type, f"{ns}/{topic}", QOS)
        self.ik = node.create_client(QueryInverseKinematics, f"{ns}/inverse_kinematics")

    def _keeper(self, topic):
        def keep(msg):
            self.last[topic] = msg
            if topic in self.history:
                self.history[topic].append((time.monotonic(), msg))

        return keep

    def _on_state(self, msg):
        self.states.append(msg)

    def _on_clock(self, msg):
        self.clock = msg.clock.sec + msg.clock.nanosec * 1e-9

    def wait(self, condition, what: str, timeout: float = 30.0, processes=()):
        self.peer.spin_until(condition, timeout, what, processes)

    def connect(self, sim):
        self.wait(
            lambda: (
                self.states
                and "measured_js" in self.last
                and all(p.get_subscription_count() for p in self.pub.values())
            ),
            "the arm's topics",
            processes=[sim],
        )

    def state_command(self, command: str) -> int:
        """Send a state command; returns how many operating states had arrived before it."""
        count = len(self.states)
        self.pub["state_command"].publish(StringStamped(string=command))
        return count

    def enable_and_home(self):
        self.wait_state(self.state_command("enable"), lambda s: s.state == "ENABLED", "ENABLED")
        self.wait_state(
            self.state_command("home"), lambda s: s.is_homed and not s.is_busy, "homed", 60
        )

    def wait_state(self, after: int, condition, what: str, timeout: float = 30.0):
        self.wait(lambda: any(condition(s) for s in self.states[after:]), what, timeout)

    def joints(self, topic: str, q) -> None:
        self.pub[topic].publish(JointState(position=[float(x) for x in q]))

    def pose(self, topic: str, T) -> None:
        msg = PoseStamped()
        p, o = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = (float(x) for x in T[:3, 3])
        R = T[:3, :3]
        w = math.sqrt(max(0.0, 1 + np.trace(R))) / 2
        o.w, o.x = w, (R[2, 1] - R[1, 2]) / (4 * w)
        o.y, o.z = (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)
        self.pub[topic].publish(msg)

    def wrench(self, topic: str, w) -> None:
        msg = WrenchStamped()
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = (float(x) for x in w)
        self.pub[topic].publish(msg)

    def q(self) -> np.ndarray:
        return np.array(self.last["measured_js"].position)

    def cp(self) -> np.ndarray:
        return pose_of(self.last["measured_cp"].pose)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.wait(lambda: time.monotonic() > end, f"{seconds} s", seconds + 5)

    def pace(self, seconds: float = 1.0) -> float:
        """Simulated seconds per wall second, from /clock."""
        self.wait(lambda: self.clock is not None, "/clock")
        t0, s0 = time.monotonic(), self.clock
        self.spin_for(seconds)
        return (self.clock - s0) / (time.monotonic() - t0)

    def said(self, words: str, after: int, what: str):
        self.wait(lambda: any(words in e for e in self.errors[after:]), what, 10)
        return next(e for e in self.errors[after:] if words in e)


@pytest.fixture
def arm_client(peer):
    return ArmClient(peer)


def planned_duration(distance: float) -> float:
    """Closed form of the simulator's rest-to-rest profile (smoothstep ramps, peak
    acceleration A = 1.5 V / T_b): distance / V + T_b, or 2 T_b when V is not reached."""
    V, A = MOVE_VELOCITY, MOVE_ACCELERATION
    V = min(V, math.sqrt(distance * A / 1.5))
    return distance / V + 1.5 * V / A


SINE_ATTEMPTS = 2


@pytest.mark.realtime
def test_servo_jp_sine_follows_within_one_degree(start_node, arm_client):
    c = arm_client
    # Simulated time on the stamps and /clock: the sine is sent on the arm's clock, so a slow
    # simulator does not count against the arm; the commands' transport latency in wall time
    # still does (the arm runs in realtime), hence the simulator under SCHED_FIFO, as the
    # dVRK's loop (beside two busy loops: rms 0.38 / 0.22 deg against 0.37 / 0.22 alone).
    # The state topics at the real arm's 100 Hz (FACTS: the dVRK's default), as the stock
    # example sees them: a 1 kHz stream decoded in this process only costs the test CPU.
    sim = start_node(
        "dvrk-sim", robot="mtm", use_sim_time=True, state_rate=100.0,
        realtime_priority=wall_clock.REALTIME_PRIORITY,
    )  # fmt: skip
    c.connect(sim)
    assert c.states[-1].state == "DISABLED" and not c.states[-1].is_homed
    q_start = c.q()
    n_errors = len(c.errors)
    c.joints("servo_jp", q_start + 0.1)  # before enable: refused and reported
    assert "DISABLED" in c.said("servo_jp refused", n_errors, "the refusal")
    c.enable_and_home()
    c.wait(lambda: "setpoint_js" in c.last and c.clock is not None, "setpoint_js and /clock")
    q0 = np.array(c.last["setpoint_js"].position)
    assert np.abs(c.q() - q0).max() < 0.01  # homed: at its setpoint

    # A stall of the loaded machine (0.1-0.4 s seen) between a state and its command still
    # shows; a lag of the arm's own fails every attempt.
    worst = []
    for _attempt in range(SINE_ATTEMPTS):
        errors = _sine_errors(c, q0)
        rms = np.sqrt((errors**2).mean(axis=0))
        worst.append(rms.max())
        assert len(errors) > 500, f"{len(errors)} states over the sine"  # 100 Hz, 10 s
        assert np.abs(errors).max() > 0.01, "the arm cannot track with no lag at all"
        if np.all(rms < 1.0):
            break
    assert min(worst) < 1.0, f"rms per attempt, deg: {np.round(worst, 3)}"


def _sine_errors(c, q0) -> np.ndarray:
    """Send the stock example's +-10 deg, 10 s servo_jp sine on the first two joints at 200 Hz
    of simulated time (/clock); (n, 2) errors [deg] of each measured state of the sine against
    the last command sent before its stamp."""
    amplitude, period, rate = math.radians(10.0), 10.0, 200.0
    sent = []  # (simulated time, command)
    n_states = len(c.history["measured_js"])
    start = c.clock
    next_at = start
    deadline = time.monotonic() + 20 * period  # a wall bound only against a dead simulator
    while (t := c.clock - start) < period:
        assert time.monotonic() < deadline, f"the sine reached {t:.1f} s of simulated time"
        if c.clock >= next_at:
            q = q0.copy()
            q[:2] += amplitude * math.sin(2 * math.pi * t / period)
            c.joints("servo_jp", q)
            sent.append((c.clock, q))
            next_at += 1.0 / rate
        c.peer.executor.spin_once(timeout_sec=0.002)
    times = np.array([s[0] for s in sent])
    errors = []
    for _, msg in c.history["measured_js"][n_states:]:
        at = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        k = np.searchsorted(times, at) - 1
        if 0 <= k and at - start < period:
            errors.append(np.array(msg.position[:2]) - sent[k][1][:2])
    return np.degrees(np.array(errors))


def test_moves_servo_cp_and_bad_input(start_node, arm_client, tmp_path):
    c = arm_client
    bag = tmp_path / "sim.mcap"  # the simulator's own record: every state it published
    sim = start_node("dvrk-sim", robot="mtm", use_sim_time=True, record=str(bag))
    c.connect(sim)
    c.wait(lambda: c.clock is not None and "measured_cp" in c.last, "/clock and measured_cp")
    c.enable_and_home()
    q0 = c.q()
    goal = q0.copy()
    goal[:3] += [0.3, 0.2, -0.25]

    def stamp(msg) -> float:
        return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def move(topic, target):
        """Send a move and wait for its end; its duration is judged on the record below."""
        before = len(c.history["goal_reached"])
        if topic == "move_jp":
            c.joints(topic, target)
        else:
            c.pose(topic, target)
        c.wait(lambda: len(c.history["goal_reached"]) > before, f"{topic} goal_reached", 60)
        assert c.history["goal_reached"][before][1].data is True
        # Busy while it moves is judged on the record below (each move's busy span): the
        # simulator's latched operating_state keeps only its latest state, so a client behind
        # on a loaded machine may never get one (a CI run took goal_reached, not the busy state).
        c.wait(lambda: not c.states[-1].is_busy, "is_busy false")

    move("move_jp", goal)
    c.wait(lambda: np.abs(c.q() - goal).max() < 2e-3, "the arm at the move_jp goal", 5)
    moves = [("move_jp", 0.3)]

    # move_cp: 3 cm along y; the joint distance comes from the arm's inverse kinematics.
    T = c.cp()
    T[:3, 3] += [0.0, 0.03, 0.0]
    c.wait(lambda: c.ik.service_is_ready(), "inverse_kinematics")
    request = QueryInverseKinematics.Request(jp=[float(x) for x in c.q()])
    request.cp = c.last["measured_cp"].pose
    request.cp.position.y += 0.03
    future = c.ik.call_async(request)
    c.wait(future.done, "the inverse kinematics answer")
    assert future.result().result, future.result().message
    moves.append(("move_cp", float(np.abs(np.array(future.result().jp) - c.q()).max())))
    move("move_cp", T)
    c.wait(lambda: np.linalg.norm(c.cp()[:3, 3] - T[:3, 3]) < 1e-3, "the tip at the goal", 5)

    # servo_cp holds a pose within 1 mm and 1 degree.
    T = c.cp()
    T[:3, 3] += [0.02, -0.01, 0.015]
    c.pose("servo_cp", T)
    c.wait(lambda: np.linalg.norm(c.cp()[:3, 3] - T[:3, 3]) < 1e-3, "servo_cp reached", 5)
    c.spin_for(1.0)
    assert np.linalg.norm(c.cp()[:3, 3] - T[:3, 3]) < 1e-3
    assert math.degrees(angle_between(c.cp()[:3, :3], T[:3, :3])) < 1.0

    # Bad input: each refused on error, naming the problem; the arm keeps its command.
    held = c.q()
    far = T.copy()
    far[0, 3] += 5.0  # 5 m away
    cases = [
        (lambda: c.state_command("jump"), "state_command 'jump' unknown"),
        (lambda: c.joints("servo_jp", held[:5]), "5 joint values, expected 7"),
        (lambda: c.joints("move_jp", held[:6]), "6 joint values, expected 7"),
        (lambda: c.pose("servo_cp", np.full((4, 4), np.nan)), "non-finite"),
        (lambda: c.pose("move_cp", far), "unreachable"),
    ]
    for send, words in cases:
        n = len(c.errors)
        send()
        c.said(words, n, words)
    n = len(c.errors)
    c.joints("move_jp", q0)  # back home: 0.3 rad
    c.joints("move_jp", goal)  # while the first runs: refused
    c.said("a move is running", n, "the second move's refusal")
    n_states = len(c.states)
    c.state_command("enable")  # changes nothing, still answered
    c.wait_state(n_states, lambda s: s.state == "ENABLED", "the answer to enable")
    assert sim.running()

    # disable stops all motion: sent while the move runs (a sixth of the way in: on a loaded
    # machine it lands up to 0.25 s later; sent a third in, one landed four fifths in),
    # judged on the simulator's own record (this process's queue drops states under load), by
    # its log times: the simulated time each state was sampled at (the stamps are the node's
    # clock in realtime, /clock as the simulator received it: several states share one).
    start = c.q()  # the move's busy state may not reach this client (above): judged by q
    span = np.abs(q0 - start).max()
    c.wait(lambda: np.abs(c.q() - start).max() > span / 6, "a sixth of the move", 10)
    n_states = c.state_command("disable")
    c.wait(lambda: c.states[-1].state == "DISABLED" and not c.states[-1].is_busy, "DISABLED")
    later = stamp(c.states[-1]) + REST[1] + 0.2
    c.wait(lambda: stamp(c.last["measured_js"]) > later, "disabled, at rest", 60)
    assert sim.stop() == 0, sim.output()
    from dvrk_impedance.bags.reader import read_bag

    record = read_bag(bag)
    js, states = record.topic("/MTMR/measured_js"), record.topic("/MTMR/operating_state")
    # Each move's duration in simulated time, busy to done (a state's log time is when the
    # arm changed; header stamps in realtime are the node's lagging clock): the last busy
    # spans are move_jp, move_cp and the disabled move.
    busy = np.array([m.is_busy for m in states.messages])
    starts = np.flatnonzero(busy[1:] & ~busy[:-1]) + 1
    ends = np.flatnonzero(~busy[1:] & busy[:-1]) + 1
    assert len(starts) >= 3 and len(ends) == len(starts), (starts, ends)
    for (topic, distance), a, b in zip(moves, starts[-3:-1], ends[-3:-1], strict=True):
        took, planned = states.t[b] - states.t[a], planned_duration(distance)
        # (the arm's profile to a period: 0.949 s for 0.949, 0.573 for 0.572 measured)
        assert abs(took - planned) < 0.03 * planned + 2e-3, (topic, took, planned)
    moving = ends[-1] - 1  # the move's last busy state
    disabled = next(t for t, m in zip(states.t[moving:], states.messages[moving:], strict=True)
                    if m.state == "DISABLED")  # fmt: skip
    t, Q = js.t, js.position
    # The brake holds the arm where its last period saw it: the state a period before.
    k = int(np.argmin(np.abs(t - disabled))) - 1
    assert abs(t[k + 1] - disabled) < 1e-6, "a state recorded at the DISABLED state's time"
    speed = np.abs(Q[k] - Q[k - 10]).max() / (t[k] - t[k - 10])
    assert speed > 0.05, f"{speed:.3f} rad/s when DISABLED: no move running (or it ran on)"
    left = np.abs(q0 - Q[k]).max()
    assert left > span / 10, f"disabled {left:.3f} rad before the move's end: too late"
    rest = Q[(t >= disabled + REST[0]) & (t <= disabled + REST[1])]
    assert len(rest) > 0.99 * (REST[1] - REST[0]) / 1e-3, f"{len(rest)} states recorded at rest"
    assert np.ptp(rest, axis=0).max() < 1e-4, "disabled: the arm comes to rest"
    stopped = np.abs(rest[0] - Q[k]).max()
    # (a brake holding 98 % of gravity rests 0.24 mrad off; this one 7 urad, still ringing)
    assert stopped < 1e-4, f"disabled: at rest {stopped:.2e} rad from where the brake took it"


# [s] after the DISABLED state: the brake (the joints' PD on where they were, with gravity
# compensation) stops a move at 0.6-0.7 rad/s ringing up to 16 mrad, within 0.01 mrad by 1 s.
REST = (1.0, 1.5)


def test_servo_cf_accelerates_as_the_model_and_presses_a_wall(start_node, arm_client, tmp_path):
    from dvrk_impedance.model.robot import load  # the model's prediction (not the client)

    robot = load("mtm")
    tip = robot.forward_kinematics(robot.home)[:3, 3]
    scene = tmp_path / "wall.yaml"
    below = tip[2] - 0.03  # a 2 cm slab whose top is 2 cm below the tip
    scene.write_text(
        "objects:\n- {name: wall, type: box, size: [0.2, 0.2, 0.02], mass: 0.0,\n"
        f"   position: [{tip[0]}, {tip[1]}, {below}], friction: 0.5}}\n"
    )
    c = arm_client
    bag = tmp_path / "sim.mcap"  # the simulator's own record: every state it published
    sim = start_node("dvrk-sim", robot="mtm", scene=str(scene), record=str(bag))
    c.connect(sim)
    c.enable_and_home()
    c.pub["use_gravity_compensation"].publish(Bool(data=True))
    c.wait(lambda: "measured_cp" in c.last and "measured_cv" in c.last, "measured_cp/cv")
    c.spin_for(0.2)
    q, R = c.q(), c.cp()[:3, :3]
    F = np.array([0.6, -0.8, 0.5])  # [N] base frame, away from the wall
    J, M = robot.jacobian(q), robot.mass_matrix(q)
    predicted = (J @ np.linalg.solve(M, J.T) @ np.concatenate((F, np.zeros(3))))[:3]
    start = len(c.history["measured_cv"])
    sent_after = c.history["measured_cv"][-1][1].header.stamp  # the last state before it
    c.wrench("body/servo_cf", np.concatenate((R.T @ F, np.zeros(3))))
    c.wait(lambda: len(c.history["measured_cv"]) > start + 400, "400 states", 20)

    # Back home, then press down on the wall with 2 N: the contact wrench balances it.
    c.pub["use_gravity_compensation"].publish(Bool(data=True))
    c.enable_and_home()
    c.wrench("spatial/servo_cf", [0.0, 0.0, -2.0, 0.0, 0.0, 0.0])
    n = len(c.history["measured_cv"])
    c.wait(lambda: len(c.history["measured_cv"]) > n + 1500, "1.5 s simulated of pressing", 120)
    cf = c.last["spatial/measured_cf"].wrench.force
    assert cf.z == pytest.approx(2.0, rel=0.05), (cf.x, cf.y, cf.z)
    assert abs(cf.x) < 0.1 and abs(cf.y) < 0.1
    assert c.cp()[2, 3] < tip[2] - 0.005, "the tip went down onto the wall"

    # The acceleration's direction from the simulator's record of the 400 states after the
    # push was sent: this client's own queue loses runs of them on a loaded machine (a CI
    # run's first sample left was already at 0.49 m/s, the arm turned away from home).
    assert sim.stop() == 0, sim.output()
    from dvrk_impedance.bags.reader import read_bag

    cv_bag = read_bag(bag).topic("/MTMR/measured_cv")
    after = cv_bag.stamp > sent_after.sec + sent_after.nanosec * 1e-9
    V = cv_bag["linear"][after][:400]
    moving = np.flatnonzero(np.linalg.norm(V, axis=1) > 1e-3)
    assert moving.size, "the force must move the tip"
    v_early = V[moving[0] : moving[0] + 10].mean(axis=0)  # v = a t from rest
    cosine = v_early @ predicted / (np.linalg.norm(v_early) * np.linalg.norm(predicted))
    assert cosine > 0.99, (v_early, predicted, cosine)
