"""dvrk-sim over real DDS: the simulator runs as its own process, this test is its controller.

Every test gets its own ROS_DOMAIN_ID (the sim's env and this process's rclpy context), and
every sim is stopped with SIGINT/SIGTERM and waited for (a SIGKILL leaves /dev/shm/fastrtps_*).
Lockstep makes the runs exact: the sim steps only once the answer to its latest state arrives.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from conftest import new_domain
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_testing import run_at_once
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from dvrk_impedance.experiments.runner import executable
from dvrk_impedance.model.robot import load

KUKA_BENT = "[0.0, 0.6, 0.0, -1.6, 0.0, 0.95, 0.0]"  # gravity acts (home is upright)
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope="module")
def robots():
    return {"mtm": load("mtm"), "kuka": load("kuka")}


@pytest.fixture
def domain():
    return new_domain()


class Sim:
    """A dvrk-sim process; `stop()` sends a signal to its group and waits for a clean exit."""

    def __init__(self, domain: int, log: Path, **params):
        args = [*executable("dvrk-sim"), "--ros-args"]
        for name, value in params.items():
            args += ["-p", f"{name}:={value}"]
        self.log = log
        self.expected_returncode = 0
        self.proc = subprocess.Popen(
            args,
            env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
            stdout=log.open("w"),
            stderr=subprocess.STDOUT,
            start_new_session=True,  # the venv python re-executes itself: signal the group
        )

    def stop(self, sig=signal.SIGINT) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
                raise
        return self.proc.returncode


@pytest.fixture
def start_sim(tmp_path, domain):
    """start_sim(**params) -> Sim on this test's domain; all stopped at the end."""
    sims = []

    def start(**params):
        # These tests drive the arm with servo_jf from the start, as a scenario does.
        params.setdefault("start_enabled", "true")
        sim = Sim(domain, tmp_path / f"sim{len(sims)}.log", **params)
        sims.append(sim)
        return sim

    yield start
    for sim in sims:
        sim.stop()
    for sim in sims:
        assert sim.proc.returncode == sim.expected_returncode, sim.log.read_text()[-3000:]


def servo(stamp, names, effort) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.effort = [float(x) for x in effort]
    return msg


class Controller:
    """This test's node: answers measured_js with `policy(msg) -> [JointState, ...]`, records
    states (stamp [ns], q, v, effort) and everything said on warning/error."""

    def __init__(self, domain: int, arm: str = "MTMR"):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("test_controller", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.policy = None
        self.pending: list[JointState] = []  # answers held until our servo_jf is matched
        self.closed = False
        self.states: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self.warnings: list[str] = []
        self.errors: list[tuple[str, int]] = []  # (text, stamp of the latest state then)
        self.poses: dict[str, list] = {}
        node, ns = self.node, f"/{arm}"
        self.pub_jf = node.create_publisher(JointState, f"{ns}/servo_jf", QOS)
        self.pub_wrench = node.create_publisher(WrenchStamped, f"{ns}/sim/applied_wrench", QOS)
        node.create_subscription(JointState, f"{ns}/measured_js", self._on_state, QOS)
        node.create_subscription(String, f"{ns}/warning", self._on_warning, QOS)
        node.create_subscription(String, f"{ns}/error", self._on_error, QOS)
        self.reset_client = node.create_client(Trigger, f"{ns}/sim/reset")

    def _on_state(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        # In lockstep the first state comes again until an answer reaches the simulator (no
        # run starts unanswered): each repeat is answered, the state counted once.
        if not (self.states and self.states[-1][0] == stamp):
            self.states.append(
                (stamp, np.array(msg.position), np.array(msg.velocity), np.array(msg.effort))
            )
        self.pending += self.policy(msg) if self.policy else []
        if self.pending and self.pub_jf.get_subscription_count():
            for answer in self.pending:
                self.pub_jf.publish(answer)
            self.pending.clear()

    def _on_warning(self, msg):
        self.warnings.append(msg.data)

    def _on_error(self, msg):
        self.errors.append((msg.data, self.states[-1][0] if self.states else -1))

    def subscribe_poses(self, topic: str):
        self.poses[topic] = []
        self.node.create_subscription(
            PoseStamped, topic, lambda m: self.poses[topic].append(m), QOS
        )

    def spin_until(self, condition, timeout: float = 20.0, what: str = "condition"):
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def steps(self, n: int, timeout: float = 30.0):
        """Spin until n more states have arrived; returns them."""
        start = len(self.states)
        self.spin_until(lambda: len(self.states) >= start + n, timeout, f"{n} states")
        return self.states[start:]

    def start(self, policy, timeout: float = 20.0):
        """Answer with `policy` from now on; returns once our servo_jf reaches the sim (an
        answer published before that would be lost, and lockstep would time out)."""
        self.policy = policy
        self.spin_until(lambda: self.pub_jf.get_subscription_count() > 0, timeout, "the sim")
        for answer in self.pending:
            self.pub_jf.publish(answer)
        self.pending.clear()

    def reset(self):
        self.spin_until(lambda: self.reset_client.service_is_ready(), 10, "the reset service")
        future = self.reset_client.call_async(Trigger.Request())
        self.spin_until(future.done, 10, "the reset response")
        assert future.result().success

    def push(self, wrench, frame_id=""):
        msg = WrenchStamped()
        msg.header.frame_id = frame_id
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = (float(x) for x in wrench)
        self.pub_wrench.publish(msg)

    def close(self):
        if self.closed:
            return
        self.closed = True
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def controller(domain):
    made = []

    def make(arm="MTMR"):
        made.append(Controller(domain, arm))
        return made[-1]

    yield make
    for c in made:
        c.close()


def gravity_policy(robot):
    return lambda msg: [servo(msg.header.stamp, msg.name, robot.gravity(np.array(msg.position)))]


def zero_policy(msg):
    return [servo(msg.header.stamp, msg.name, np.zeros(len(msg.name)))]


def positions(states):
    return np.array([s[1] for s in states])


# --- tests ------------------------------------------------------------------------------


def test_arm_names_and_scene_file(robots, tmp_path):
    from dvrk_impedance.model.robot import default_arm
    from sim_bridge.sim_node import load_scene

    assert default_arm("mtm", robots["mtm"]) == "MTMR"
    assert default_arm("kuka", robots["kuka"]) == "KUKA"
    assert default_arm("/some/mtm.yaml", robots["mtm"]) == "MTMR"  # the file's namespace
    assert load_scene("") == []
    scene = tmp_path / "scene.yaml"
    scene.write_text("objects:\n- {name: a, size: [1, 1, 1]}\n")
    assert load_scene(str(scene)) == [{"name": "a", "size": [1, 1, 1]}]
    scene.write_text("objects: 3\n")
    with pytest.raises(ValueError, match="'objects' must be a list"):
        load_scene(str(scene))
    with pytest.raises(ValueError, match="No such file"):
        load_scene(str(tmp_path / "missing.yaml"))


BAD_PARAMETERS = [
    ({"mode": "fast"}, "mode: expected one of realtime, lockstep"),
    ({"initial_joint_positions": "[0.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0]"}, "shoulder_pitch"),
    ({"wrench_schedule": "[0.5, 1.0, 0.0]"}, "7 numbers per push"),
]


def test_bad_parameters_exit_2_naming_the_problem(start_sim):
    sims = [start_sim(robot="mtm", **params) for params, _ in BAD_PARAMETERS]  # all at once
    for sim, (_, words) in zip(sims, BAD_PARAMETERS, strict=True):
        sim.expected_returncode = 2
        assert sim.proc.wait(30) == 2
        assert words in sim.log.read_text()


@pytest.mark.parametrize(
    "name, arm, extra",
    [("mtm", "MTMR", {}), ("kuka", "KUKA", {"initial_joint_positions": KUKA_BENT})],
)
def test_gravity_holds_zero_falls_velocity_consistent(
    robots, start_sim, controller, name, arm, extra
):
    robot = robots[name]
    start_sim(robot=name, mode="lockstep", **extra)
    c = controller(arm)
    c.start(gravity_policy(robot))
    c.spin_until(lambda: len(c.states) >= 2001, 30, "2 s of held states")
    held = c.states[:2001]
    assert held[0][0] == 0 and [s[0] for s in held[:3]] == [0, 1_000_000, 2_000_000]
    Q = positions(held)
    assert np.abs(Q - Q[0]).max() < 1e-3, "gravity compensation must hold the pose"

    c.policy = zero_policy
    c.reset()
    c.spin_until(lambda: c.states[-1][0] == 0, what="the reset state")
    start = len(c.states) - 1
    c.steps(400)
    fall = c.states[start : start + 400]
    assert [s[0] for s in fall[:2]] == [0, 1_000_000]
    Q = positions(fall)
    np.testing.assert_array_equal(Q[0], held[0][1])  # reset: the initial pose again
    assert np.abs(Q[-1] - Q[0]).max() > 0.1, "zero effort must let the arm fall"
    # measured_js velocity vs the central difference of positions (within 1% after 0.1 s,
    # before any joint limit is reached)
    V = np.array([s[2] for s in fall])
    central = (Q[2:] - Q[:-2]) / 0.002
    err = np.linalg.norm(central - V[1:-1], axis=1) / np.linalg.norm(V[1:-1], axis=1)
    assert err[100:].max() < 0.01
    # The fall's first acceleration, MuJoCo's (from its velocities), is the description's
    # -M^-1 g (Pinocchio, v ~ 0): the simulator's gravity, masses and loop are the model's.
    a_sim = (V[2] - V[1]) / 0.001
    a_model = np.linalg.solve(robot.mass_matrix(Q[1]), -robot.gravity(Q[1]))
    assert np.linalg.norm(a_sim - a_model) < 0.02 * np.linalg.norm(a_model), (a_sim, a_model)


@pytest.mark.wall_clock
def test_bad_commands_rejected_and_watchdog(robots, start_sim, controller):
    robot = robots["mtm"]
    start_sim(robot="mtm", mode="lockstep", lockstep_timeout=0.05)
    c = controller()
    gravity = gravity_policy(robot)
    bad = {
        100: lambda m: [servo(m.header.stamp, m.name, [math.nan] + [0.0] * 6)],
        101: lambda m: [servo(m.header.stamp, m.name[:6], [0.0] * 6)],
        102: lambda m: [servo(m.header.stamp, ["nope"] + m.name[1:], robot.gravity(m.position))],
        103: lambda m: [servo(m.header.stamp, [], [0.0] * 5)],
    }

    def policy(msg):
        k = len(c.states) - 1
        if k in bad:
            return bad[k](msg)
        if k == 110:  # beyond the limit: clamped (and held by the rest)
            tau = robot.gravity(np.array(msg.position))
            tau[1] = 10.0
            return [servo(msg.header.stamp, msg.name, tau)]
        return gravity(msg)

    c.start(policy)
    c.steps(200)
    said = "\n".join(e for e, _ in c.errors)  # refused commands: on error (the dVRK's way)
    assert "non-finite" in said, said
    assert "missing joints" in said, said
    assert "unknown joint names ['nope']" in said, said
    assert "5 values, expected 7" in said, said
    warned = "\n".join(c.warnings)
    assert "clamped" in warned and "shoulder_pitch" in warned, warned
    assert all("refused" in e for e, _ in c.errors), c.errors  # a rejected answer still
    # releases the step: no lockstep timeout
    effort = {s[0]: s[3] for s in c.states}
    assert effort[111_000_000][1] == robot.effort_limits[1]  # clamped value applied
    Q = positions(c.states)
    assert np.isfinite(Q).all() and np.abs(Q - Q[0]).max() < 5e-3  # last valid command held

    # The controller goes silent: the sim steps on (lockstep_timeout) and the watchdog trips.
    last_answered = c.states[-1][0]
    c.policy = None
    c.spin_until(lambda: any("watchdog" in e for e, _ in c.errors), 10, "the watchdog")
    text = next(e for e, _ in c.errors if "watchdog" in e)
    assert any("lockstep" in e for e, _ in c.errors)
    tripped_at = round(float(re.search(r"at t = ([0-9.]+) s", text).group(1)) * 1e9)
    assert 29_000_000 <= tripped_at - last_answered <= 30_000_000, text
    c.steps(2)
    assert not c.states[-1][3].any()  # zero effort applied
    # Commands resume it.
    c.policy = gravity
    c.steps(5)
    assert c.states[-1][3].any()


@pytest.mark.wall_clock
def test_realtime_pace_clock_rate_and_watchdog(robots, start_sim, controller):
    robot = robots["mtm"]
    wall0 = time.time()
    start_sim(robot="mtm")  # realtime is the default
    c = controller()
    clock, rate = [], []

    def sim_time():  # simulated time is on /clock (the stamps are the ROS clock)
        return clock[-1].clock.sec + clock[-1].clock.nanosec * 1e-9

    def on_rate(m):  # each report with the wall and simulated times it arrived at
        rate.append((time.monotonic(), sim_time() if clock else None, m.data))

    c.node.create_subscription(Clock, "/clock", lambda m: clock.append(m), QOS)
    c.node.create_subscription(Float64, "/MTMR/sim/rate", on_rate, QOS)
    c.start(gravity_policy(robot))
    c.steps(300)
    c.spin_until(lambda: clock, 10, "/clock")
    n = len(rate)
    c.spin_until(lambda: len(rate) >= n + 2, 10, "two /MTMR/sim/rate reports")
    # Over the window of the last report (between two reports, 1 s of wall time apart): the
    # simulated time against the wall clock. Paced, never ahead of the wall clock (that is the
    # wall-clock point here); a busy machine may hold it back, and then the rate it reports
    # must say so (its own count of 1 ms steps against the test's clocks).
    (w0, s0, _), (w1, s1, reported) = rate[-2], rate[-1]
    measured = (s1 - s0) / (w1 - w0)
    assert measured < 1.1, f"simulated time ran at {measured:.2f}x real time"
    assert reported / 1000 == pytest.approx(measured, abs=0.15), (reported, measured)
    assert clock and clock[-1].clock.sec * 10**9 + clock[-1].clock.nanosec > 0
    # Realtime stamps are the ROS clock (wall time here), as the real arm's.
    stamps = np.array([s[0] for s in c.states])
    assert np.all(np.diff(stamps) > 0)
    # (ordered against the test's wall clock, no bound: simulated time would be near 0)
    assert wall0 < stamps[0] * 1e-9 < stamps[-1] * 1e-9 < time.time(), "stamped with wall clock"

    c.policy = None
    c.spin_until(lambda: any("watchdog" in e for e, _ in c.errors), 5, "the watchdog")
    assert "no valid servo_jf for 30 ms" in next(e for e, _ in c.errors if "watchdog" in e)


def test_applied_wrench_pushes_tip_and_reset(robots, start_sim, controller, tmp_path):
    robot = robots["mtm"]
    scene = tmp_path / "scene.yaml"
    scene.write_text(
        "objects:\n- {name: table, type: box, size: [0.4, 0.4, 0.02], mass: 0.0,\n"
        "   position: [0.0, -0.4, -0.6], orientation: [0, 0, 0], friction: 0.5}\n"
    )
    # The largest push allowed (max_applied_force): enough to make the physics blow up.
    start_sim(robot="mtm", mode="lockstep", scene=str(scene), max_applied_force="1000000.0")
    c = controller()
    c.subscribe_poses("/MTMR/measured_cp")
    c.subscribe_poses("/sim/table/measured_cp")
    c.start(gravity_policy(robot))
    c.steps(50)
    c.spin_until(lambda: c.poses["/MTMR/measured_cp"], what="measured_cp")
    p0 = c.poses["/MTMR/measured_cp"][0].pose.position
    # At home: the first pose this subscription got, a few periods after t = 0 when it matched
    # after measured_js (once in a CI run: x 5.3e-12 m, z 1.3e-9 m off, the gravity hold's
    # drift in its first 5 ms), so to 1 um, not to approx's default of 1e-12 m for x (home's
    # x is 1.6e-17 m).
    home = robot.forward_kinematics(robot.home)[:3, 3]
    assert (p0.x, p0.y, p0.z) == pytest.approx(home, abs=1e-6)
    assert c.poses["/MTMR/measured_cp"][0].header.frame_id == "MTMR_base"
    table = c.poses["/sim/table/measured_cp"][-1].pose.position
    assert (table.x, table.y, table.z) == pytest.approx((0.0, -0.4, -0.6))

    c.push([1.0, 0, 0, 0, 0, 0])
    c.push([1.0, 0, 0, 0, 0, 0], frame_id="world")  # not the base frame: rejected
    c.push([math.nan, 0, 0, 0, 0, 0])  # rejected, the 1 N push stays
    c.steps(400)
    p = c.poses["/MTMR/measured_cp"][-1].pose.position
    assert p.x - p0.x > 0.01 and p.x - p0.x > 5 * max(abs(p.y - p0.y), abs(p.z - p0.z))
    said = "\n".join(c.warnings)
    assert "frame 'world'" in said and "applied_wrench rejected" in said, said
    assert "non-finite" in said, said

    poses = c.poses["/MTMR/measured_cp"]
    n = len(poses)
    c.reset()

    def restarted():  # the state at t = 0 again
        return next(
            (m for m in poses[n:] if m.header.stamp.sec == m.header.stamp.nanosec == 0), None
        )

    c.spin_until(restarted, what="the state at t = 0 after the reset")
    q = restarted().pose.position
    assert (q.x, q.y, q.z) == pytest.approx((p0.x, p0.y, p0.z), abs=1e-6)
    c.steps(100)
    Q = positions(c.states[-100:])
    assert np.abs(Q - Q[0]).max() < 1e-3  # the reset cleared the push

    # An absurd (finite) push makes the physics blow up: reset and reported, never garbage.
    c.push([1e6, 0, 0, 0, 0, 0])
    c.spin_until(lambda: any("unstable" in e for e, _ in c.errors), 10, "the instability")
    c.steps(20)
    assert all(np.isfinite(s[1]).all() and np.isfinite(s[2]).all() for s in c.states)
    assert np.abs(c.states[-1][1] - c.states[0][1]).max() < 1e-3  # back at the start


def run_sequence(start_sim, controller, robot, sig):
    """A lockstep run of a fixed command law of the state's stamp; returns the first 1000
    states."""
    sim = start_sim(robot="kuka", mode="lockstep", initial_joint_positions=KUKA_BENT)
    c = controller("KUKA")

    def policy(msg):
        k = msg.header.stamp.sec * 1000 + msg.header.stamp.nanosec // 1_000_000  # [ms]
        q = np.array(msg.position)
        tau = robot.gravity(q) + 2.0 * np.sin(0.01 * k + np.arange(len(q)))
        return [servo(msg.header.stamp, msg.name, tau)]

    c.start(policy)
    c.steps(1000)
    states = list(c.states[:1000])
    assert sim.stop(sig) == 0
    c.close()
    return states


def test_lockstep_is_deterministic(robots, start_sim, controller):
    a = run_sequence(start_sim, controller, robots["kuka"], signal.SIGINT)
    b = run_sequence(start_sim, controller, robots["kuka"], signal.SIGTERM)
    assert [s[0] for s in a] == [s[0] for s in b] == [k * 1_000_000 for k in range(1000)]
    for field in (1, 2, 3):
        A, B = np.array([s[field] for s in a]), np.array([s[field] for s in b])
        assert np.array_equal(A, B), f"field {field} differs by {np.abs(A - B).max()}"
    assert np.abs(a[-1][1] - a[0][1]).max() > 0.01  # it did move


def test_help_and_params_template_exit_0_without_a_node(tmp_path):
    import yaml

    from sim_bridge.parameters import PARAMETERS

    sim = executable("dvrk-sim")
    *helps, out = run_at_once([[*sim, "--help"], [*sim, "-h"], [*sim, "--params-template"]])
    for out_help in helps:
        assert out_help.returncode == 0, out_help.stderr
        assert "usage: dvrk-sim" in out_help.stdout and "--ros-args" in out_help.stdout
        for p in PARAMETERS:
            assert p.name in out_help.stdout
        assert "[dvrk_sim]" not in out_help.stdout + out_help.stderr  # no node was created
    assert out.returncode == 0, out.stderr
    values = yaml.safe_load(out.stdout)["/**"]["ros__parameters"]
    assert values["mode"] == "realtime" and values["start_enabled"] is False
    assert "servo_p: []" in out.stdout  # empty: derived (declared with its type)
