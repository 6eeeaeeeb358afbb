"""dvrk-controller against dvrk-sim, both as separate processes over real DDS, in lockstep.

The test is a third peer: it watches the state, pushes the tip and changes gains with
dvrk-gains, the way a user would.
"""

import os
import subprocess
import time

import numpy as np
import pytest
from conftest import new_domain
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_testing import Peer, console_script, stamp_seconds
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dvrk_impedance.model.robot import load

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
SIM_TIME = {"use_sim_time": True}


class Watch:
    """Everything the arm says: states (t, q), tip poses (t, p), servo_jf stamps, errors."""

    def __init__(self, peer, arm):
        self.peer, self.arm = peer, arm
        self.states, self.tip, self.commands, self.errors = [], [], [], []
        node = peer.node
        node.create_subscription(JointState, f"/{arm}/measured_js", self._state, QOS)
        node.create_subscription(PoseStamped, f"/{arm}/measured_cp", self._tip, QOS)
        node.create_subscription(JointState, f"/{arm}/servo_jf", self._command, QOS)
        node.create_subscription(String, f"/{arm}/error", lambda m: self.errors.append(m.data), QOS)
        self.push_pub = node.create_publisher(WrenchStamped, f"/{arm}/sim/applied_wrench", QOS)

    def _state(self, msg):
        self.states.append((stamp_seconds(msg), np.array(msg.position)))

    def _tip(self, msg):
        p = msg.pose.position
        self.tip.append((stamp_seconds(msg), np.array([p.x, p.y, p.z])))

    def _command(self, msg):
        self.commands.append(stamp_seconds(msg))

    @property
    def t(self):
        """Latest simulated time seen on both the joint state and the tip pose [s]."""
        if not (self.states and self.tip):
            return -1.0
        return min(self.states[-1][0], self.tip[-1][0])

    def until(self, t, processes, timeout=120.0):
        self.peer.spin_until(
            lambda: self.t >= t, timeout, f"/{self.arm} simulated time {t} s", processes
        )

    def tip_mean(self, t0, t1):
        return np.mean([p for t, p in self.tip if t0 <= t <= t1], axis=0)

    def push(self, force):
        msg = WrenchStamped()
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(f) for f in force)
        self.push_pub.publish(msg)


def arm_pair(start_node, robot, q0, domain=None, **controller):
    sim = start_node(
        "dvrk-sim",
        domain=domain,
        robot=robot,
        mode="lockstep",
        start_enabled=True,  # the controller drives it with servo_jf from the first state
        initial_joint_positions=list(q0),
    )
    ctl = start_node("dvrk-controller", domain=domain, robot=robot, **SIM_TIME, **controller)
    return sim, ctl


def random_configurations(robot, n, seed):
    lo, hi = np.clip(robot.joint_limits.T, -np.pi, np.pi)
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    # Within 60% of each range around its middle: away from limits and the MTM's gimbal lock.
    return np.random.default_rng(seed).uniform(
        mid - 0.6 * half, mid + 0.6 * half, size=(n, robot.nv)
    )


@pytest.mark.parametrize(("robot", "arm"), [("mtm", "MTMR"), ("kuka", "KUKA")])
def test_gravity_compensation_holds_random_configurations(start_node, robot, arm):
    """Paper Fig. 6: the arm under gravity compensation stays where it is put."""
    drifts = []
    for q0 in random_configurations(load(robot), 5, seed=12):
        domain = new_domain()  # one per run: see new_domain
        peer = Peer(domain)
        try:
            watch = Watch(peer, arm)
            sim, ctl = arm_pair(start_node, robot, q0, domain=domain, mode="gravity")
            watch.until(5.0, (sim, ctl))
            q = np.array([s[1] for s in watch.states])
            drifts.append(float(np.max(np.abs(q - q0))))
            assert not watch.errors, watch.errors
            assert ctl.stop() == 0 and sim.stop() == 0
        finally:
            peer.close()
    assert max(drifts) < 1e-3, drifts


def set_gains(peer, ros_domain, *assignments):
    """dvrk-gains, with this peer spinning meanwhile (a reader that stops reading would hold
    the lockstep simulator back through reliable flow control)."""
    proc = subprocess.Popen(
        [*console_script("dvrk-gains"), "/dvrk_controller", *assignments],
        env={**os.environ, "ROS_DOMAIN_ID": str(ros_domain)},
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    peer.spin_until(lambda: proc.poll() is not None, 60.0, "dvrk-gains")
    out, err = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_impedance_resists_a_push_in_proportion_to_stiffness(start_node, peer, ros_domain):
    K = 200.0
    watch = Watch(peer, "MTMR")
    sim, ctl = arm_pair(
        start_node, "mtm", load("mtm").home, mode="impedance", stiffness=[K, K, K, 0.2, 0.2, 0.2]
    )
    procs = (sim, ctl)
    watch.until(0.0, procs)  # the sim may run ahead before this peer is matched
    t0 = watch.t + 0.5
    watch.until(t0, procs)
    x0 = watch.tip_mean(t0 - 0.1, t0)
    watch.push([0.0, 2.0, 0.0])
    t_push = watch.t
    watch.until(t_push + 2.0, procs)
    d1 = watch.tip_mean(t_push + 1.8, t_push + 2.0) - x0
    assert abs(d1[1] - 2.0 / K) < 0.05 * 2.0 / K, d1

    # A rejected change says why and changes nothing.
    bad = set_gains(peer, ros_domain, "stiffness:=[-1, 400, 400, 0.2, 0.2, 0.2]")
    assert bad.returncode == 1 and "stiffness" in bad.stderr and ">= 0" in bad.stderr, bad.stderr
    watch.until(watch.t + 0.5, procs)
    assert abs(watch.tip_mean(watch.t - 0.2, watch.t)[1] - x0[1] - 2.0 / K) < 0.05 * 2.0 / K

    good = set_gains(peer, ros_domain, f"stiffness:=[{2 * K}, {2 * K}, {2 * K}, 0.2, 0.2, 0.2]")
    assert good.returncode == 0, good.stderr
    t_change = watch.t
    watch.until(t_change + 2.5, procs)
    d2 = watch.tip_mean(t_change + 2.3, t_change + 2.5) - x0
    assert abs(d2[1] - 1.0 / K) < 0.05 * 1.0 / K, d2
    assert not watch.errors, watch.errors  # no lockstep timeout: every state was answered


def test_stale_state_stops_commanding_and_says_so(start_node, peer):
    watch = Watch(peer, "MTMR")
    sim, ctl = arm_pair(start_node, "mtm", load("mtm").home, mode="gravity")
    watch.until(0.0, (sim, ctl))
    sim.stop()
    t_stop = time.monotonic()
    peer.spin_until(lambda: time.monotonic() > t_stop + 0.2, 5.0, "the last answers in flight")
    n_commands = len(watch.commands)
    peer.spin_until(lambda: watch.errors, 10.0, "the controller's stale-state error", (ctl,))
    assert "no measured_js" in watch.errors[0] and "stopped commanding" in watch.errors[0]
    assert len(watch.commands) == n_commands
