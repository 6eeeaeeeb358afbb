"""Bad input that once got through dvrk-sim, sent over DDS as an outside tester would: pushes
beyond the bound, an AMBF wrench kept across a reset, AMBF position targets beyond the joint
limits, and different errors hidden by the rate limit. Each asserts the message and the state."""

from __future__ import annotations

import time

import numpy as np
from ambf_msgs.msg import RigidBodyCmd, RigidBodyState
from crtk_msgs.msg import OperatingState, StringStamped
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, String
from std_srvs.srv import Trigger

from sim_bridge.multibody import WATCHDOG_TIMEOUT

QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
NS = "/ambf/env/"
ROOT = "top_panel"  # the MTM's root body: it carries the joints
# DISABLED at the start: the brakes hold the arm where it is.
SIM = {"robot": "mtm", "interfaces": "[crtk, ambf]"}


class AmbfTester:
    """Publishers to the sim, and everything it says on /MTMR/error and /MTMR/warning."""

    def __init__(self, peer, sim):
        self.peer, self.sim, n = peer, sim, peer.node
        self.errors, self.warnings, self.states = [], [], {ROOT: [], "forearm": []}
        n.create_subscription(String, "/MTMR/error", lambda m: self.errors.append(m.data), QOS)
        n.create_subscription(String, "/MTMR/warning", lambda m: self.warnings.append(m.data), QOS)
        for body in self.states:
            n.create_subscription(
                RigidBodyState, f"{NS}{body}/State", lambda m, b=body: self.states[b].append(m), QOS
            )
        self.body = {
            b: n.create_publisher(RigidBodyCmd, f"{NS}{b}/Command", QOS) for b in self.states
        }
        self.wrench = n.create_publisher(WrenchStamped, "/MTMR/sim/applied_wrench", QOS)
        self.servo_cp = n.create_publisher(PoseStamped, "/MTMR/servo_cp", QOS)
        self.servo_jp = n.create_publisher(JointState, "/MTMR/servo_jp", QOS)
        self.hold = n.create_publisher(Empty, "/MTMR/hold", QOS)
        self.state_command = n.create_publisher(StringStamped, "/MTMR/state_command", QOS)
        self.operating = []
        n.create_subscription(
            OperatingState, "/MTMR/operating_state", self.operating.append, LATCHED
        )
        self.reset_client = n.create_client(Trigger, "/MTMR/sim/reset")
        pubs = [*self.body.values(), self.wrench, self.servo_cp, self.servo_jp, self.hold]
        pubs.append(self.state_command)
        self.wait("the sim's states and subscriptions", lambda: all(self.states.values())
                  and all(p.get_subscription_count() for p in pubs))  # fmt: skip

    def wait(self, what, condition, timeout=20.0):
        self.peer.spin_until(condition, timeout, what, processes=[self.sim])

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.peer.executor.spin_once(timeout_sec=0.005)

    def q(self) -> np.ndarray:
        return np.array(self.states[ROOT][-1].joint_positions, dtype=float)

    def said(self, words, what, topic="errors", timeout=10.0) -> str:
        """The first report on `topic` containing every one of `words`."""
        found = lambda: [e for e in getattr(self, topic) if all(w in e for w in words)]  # noqa: E731
        self.wait(what, found, timeout)
        return found()[0]

    def home(self):
        """Homed (at home already: a short move), then held there by the arm's own PID;
        returns the joint positions."""
        n = len(self.operating)
        self.state_command.publish(StringStamped(string="home"))
        self.wait("homed", lambda: any(s.is_homed and not s.is_busy for s in self.operating[n:]))
        self.hold.publish(Empty())
        self.spin_for(0.3)
        return self.q()


def body_cmd(*, types=(), cmds=(), force=(0.0, 0.0, 0.0)):
    msg = RigidBodyCmd()
    msg.joint_cmds_types, msg.joint_cmds = list(types), [float(x) for x in cmds]
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = map(float, force)
    return msg


def test_pushes_beyond_the_bound_and_position_targets_beyond_the_limits_are_refused(
    start_node, peer
):
    sim = start_node("dvrk-sim", **SIM)
    t = AmbfTester(peer, sim)
    q0 = t.home()
    # 1e6 N at the tip, 1e9 N on the forearm: both beyond max_applied_force (1000 N).
    push = WrenchStamped()
    push.wrench.force.x = 1e6
    t.wrench.publish(push)
    text = t.said(
        ["applied_wrench rejected", "wrench", "max_applied_force"], "the push", "warnings"
    )
    assert "1e+06 N" in text, text
    t.body["forearm"].publish(body_cmd(force=(0.0, 0.0, 1e9)))
    text = t.said([f"{NS}forearm/Command", "wrench", "max_applied_force"], "the AMBF wrench")
    assert "1e+09 N" in text and "nothing applied" in text, text
    # AMBF TYPE_POSITION and CRTK servo_jp at 100 rad: refused alike, naming joint and limits.
    t.body[ROOT].publish(body_cmd(types=[1], cmds=[100.0]))
    text = t.said([f"{NS}{ROOT}/Command", "joint_cmds", "outside the joint limits"], "AMBF")
    assert "outer_yaw = 100" in text, text
    jp = JointState(position=[100.0, *q0[1:]])
    t.servo_jp.publish(jp)
    text = t.said(["servo_jp refused", "outer_yaw = 100 outside"], "servo_jp")
    t.spin_for(0.5)
    assert not any("unstable" in e for e in t.errors), t.errors
    assert np.abs(t.q() - q0).max() < 2e-3, t.q() - q0  # nothing moved the arm
    assert t.states["forearm"][-1].wrench.force.z == 0.0


def test_a_reset_drops_the_ambf_commands(start_node, peer):
    sim = start_node("dvrk-sim", start_enabled=True, **SIM)  # effort-driven: efforts are AMBF's
    t = AmbfTester(peer, sim)
    t.wait("the reset service", t.reset_client.service_is_ready)

    def applied(effort=0.3, force=5.0):  # joint_efforts and wrench are float32
        return (
            abs(t.states[ROOT][-1].joint_efforts[0] - effort) < 1e-6
            and abs(t.states["forearm"][-1].wrench.force.z - force) < 1e-6
        )

    def command(effort, force):
        t.body[ROOT].publish(body_cmd(types=[0], cmds=[effort]))  # on outer_yaw [N m]
        t.body["forearm"].publish(body_cmd(force=(0.0, 0.0, force)))

    def clock_ran():
        """Both bodies' streams past step 100: a reset's step back to 1 shows in each (a reset
        a few steps after the start could leave a stream's last state below its first one
        after it, as once in a CI run)."""
        return all(t.states[b] and t.states[b][-1].sim_step > 100 for b in (ROOT, "forearm"))

    # The last commands in before the reset: a topic and a service have no order between them,
    # and a command still in flight when the reset runs is (rightly) applied after it. So one
    # last pair of its own values, seen applied: each publisher's earlier ones are in before it
    # (a fixed silence of 0.25 s was too short once, in a CI run: its late pair came in after
    # the reset and the watchdog zeroed it 0.5 s later). The reset's answer must come within
    # the watchdog's 0.5 s of that pair's sending, or the watchdog may have zeroed them before
    # the reset (this process was slow once in a suite run): then the attempt shows nothing,
    # and the commands go in again.
    for _attempt in range(3):
        deadline = time.monotonic() + 20
        # Repeated, as AMBF's client does, so its watchdog keeps quiet.
        while not (applied() and clock_ran()):
            assert time.monotonic() < deadline, "the AMBF commands were never applied"
            command(0.3, 5.0)
            t.spin_for(0.05)
        command(0.31, 5.1)
        sent = time.monotonic()
        t.wait("the last commands applied", lambda: applied(0.31, 5.1))
        n_errors = len(t.errors)
        future = t.reset_client.call_async(Trigger.Request())
        t.wait("the reset", future.done)
        if time.monotonic() - sent < WATCHDOG_TIMEOUT:
            break
    else:
        raise AssertionError(f"no reset answered within {WATCHDOG_TIMEOUT} s of the commands")

    def after(body):
        """A body's states from the last reset on: from where its clock last went back (a
        body's stream can lag another's by many states here, so no count or step taken at the
        call tells the two apart)."""
        states = t.states[body]
        steps = [s.sim_step for s in states]
        back = next((k for k in range(len(steps) - 1, 0, -1) if steps[k] < steps[k - 1]), None)
        return [] if back is None else states[back:]

    t.wait("states after the reset", lambda: after(ROOT) and after("forearm"))
    assert not np.any(after(ROOT)[0].joint_efforts), after(ROOT)[0].joint_efforts
    assert after("forearm")[0].wrench.force.z == 0.0
    # Dropped by the reset, not by AMBF's 0.5 s watchdog later.
    t.spin_for(0.8)
    assert not any("watchdog" in e for e in t.errors[n_errors:]), t.errors
    assert not np.any(t.states[ROOT][-1].joint_efforts)


def bad_pose(norm: float) -> PoseStamped:
    msg = PoseStamped()
    msg.pose.orientation.w = norm  # not a unit quaternion: refused, the norm in the message
    return msg


def test_different_errors_all_reach_the_topic_and_repeats_are_counted(start_node, peer):
    sim = start_node("dvrk-sim", max_applied_force=1e6, **SIM)
    t = AmbfTester(peer, sim)
    t.servo_cp.publish(bad_pose(2.0))
    t.said(["servo_cp refused", "norm 2"], "the first bad servo_cp")
    t.spin_for(0.3)
    t.servo_cp.publish(bad_pose(3.0))  # a different mistake, well within the second
    t.said(["servo_cp refused", "norm 3"], "the second, different bad servo_cp")
    for _ in range(10):  # one mistake repeated: said once a second, the rest counted
        t.servo_cp.publish(bad_pose(2.0))
        t.spin_for(0.01)
    t.spin_for(1.1)
    t.servo_cp.publish(bad_pose(2.0))
    text = t.said(["norm 2", "dropped"], "the repeat, with how many were dropped")
    assert "10 more of this kind dropped" in text, text
    # Two instabilities in a row: both reach the topic (each reset drops the push).
    push = WrenchStamped()
    push.wrench.force.x = 1e6
    t.wrench.publish(push)
    t.said(["instability #1", "cleared"], "the first instability")
    t.wrench.publish(push)
    t.said(["instability #2"], "the second instability")
    t.spin_for(0.3)
    assert not any("instability #3" in e for e in t.errors), t.errors
