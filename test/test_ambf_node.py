"""dvrk-sim's AMBF topics over real DDS: states, commands, bad input, the wall-clock watchdogs.

The simulator runs as its own process with `interfaces: [crtk, ambf]`; this test talks to it
with raw ambf_msgs (no client code of ours), so the topic contract itself is what is tested.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from ambf_msgs.msg import RigidBodyCmd, RigidBodyState, WorldCmd, WorldState
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from dvrk_impedance.model import load

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
NS = "/ambf/env/"
AMBF = {"interfaces": "[crtk, ambf]", "start_enabled": True}  # effort-driven arm, no brakes


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


class Listener:
    """The latest World and root-body states and everything on /MTMR/error, with wall times."""

    def __init__(self, peer, root: str):
        self.peer, self.world, self.root, self.errors = peer, [], [], []
        n = peer.node
        n.create_subscription(WorldState, NS + "World/State", self._world, QOS)
        n.create_subscription(RigidBodyState, f"{NS}{root}/State", self._root, QOS)
        n.create_subscription(String, "/MTMR/error", lambda m: self.errors.append(m.data), QOS)
        self.cmd = n.create_publisher(RigidBodyCmd, f"{NS}{root}/Command", QOS)
        self.world_cmd = n.create_publisher(WorldCmd, NS + "World/Command", QOS)

    def _world(self, msg):
        self.world.append((time.monotonic(), msg))

    def _root(self, msg):
        self.root.append((time.monotonic(), msg))

    def wait(self, sim, what, condition, timeout=20.0):
        self.peer.spin_until(condition, timeout, what, processes=[sim])

    def spin_for(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.peer.executor.spin_once(timeout_sec=0.005)


def body_cmd(types, cmds):
    msg = RigidBodyCmd()
    msg.joint_cmds_types, msg.joint_cmds = list(types), [float(x) for x in cmds]
    return msg


def test_states_carry_the_multibody_and_the_bodies(start_node, peer, mtm):
    d = mtm.description
    sim = start_node("dvrk-sim", robot="mtm", **AMBF)
    seen = {}
    for name in ["upper_arm", d.ee_body]:
        peer.node.create_subscription(
            RigidBodyState, f"{NS}{name}/State", lambda m, n=name: seen.setdefault(n, m), QOS
        )
    ears = Listener(peer, d.root)
    ears.wait(sim, "AMBF states", lambda: ears.root and ears.world and len(seen) == 2)
    root = ears.root[-1][1]
    assert list(root.joint_names) == mtm.joint_names
    assert len(root.joint_positions) == len(root.joint_velocities) == len(root.joint_efforts) == 7
    assert "upper_arm" in root.children_names
    arm = seen["upper_arm"]
    assert arm.mass == pytest.approx(d.bodies["upper_arm"].mass, rel=1e-6)
    moments = np.linalg.eigvalsh(d.bodies["upper_arm"].inertia)
    got = sorted([arm.p_inertia.x, arm.p_inertia.y, arm.p_inertia.z])
    np.testing.assert_allclose(got, moments, rtol=1e-5)
    assert not seen["upper_arm"].joint_names  # joints ride on the root body only
    # The tip body's pose is the forward kinematics of the joint positions it came with.
    tip = seen[d.ee_body]
    step = tip.sim_step
    ears.wait(
        sim, "the root state of that step", lambda: any(m.sim_step == step for _, m in ears.root)
    )
    q = next(m for _, m in ears.root if m.sim_step == step).joint_positions
    T = mtm.forward_kinematics(np.array(q, dtype=float))
    p = tip.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], T[:3, 3], atol=1e-5)
    assert ears.world[-1][1].dynamic_loop_freq == 1000


BAD_COMMANDS = [
    (body_cmd([], [0.1] * 8), "joint_cmds"),
    (body_cmd([0, 0], [0.1, float("inf")]), "joint_cmds"),
    (body_cmd([0, 9], [0.1, 0.1]), "joint_cmds_types"),
]


def test_bad_commands_are_refused_naming_topic_and_field(start_node, peer, mtm):
    """Each bad command in turn to one simulator (they differ, so each is reported): each
    refused on /MTMR/error naming the topic and field, none applied."""
    root = mtm.description.root
    sim = start_node("dvrk-sim", robot="mtm", **AMBF)
    ears = Listener(peer, root)
    ears.wait(sim, "the sim's AMBF states", lambda: ears.root and ears.cmd.get_subscription_count())
    for msg, field in BAD_COMMANDS:
        n = len(ears.errors)
        ears.cmd.publish(msg)
        ears.wait(sim, f"an error on {field}", lambda n=n: len(ears.errors) > n)
        text = ears.errors[n]
        assert f"{NS}{root}/Command" in text and field in text and "nothing applied" in text, text
        ears.spin_for(0.1)
        assert not np.any(ears.root[-1][1].joint_efforts), f"a refused command was applied: {msg}"


@pytest.mark.wall_clock
def test_body_watchdog_counts_wall_time(start_node, peer, mtm):
    """One command, then silence: its effort is applied until 0.5 s of wall time have passed,
    though the simulator runs at a quarter of real time (0.125 s of simulated time)."""
    root = mtm.description.root
    sim = start_node("dvrk-sim", robot="mtm", real_time_factor=0.25, **AMBF)
    ears = Listener(peer, root)
    ears.wait(sim, "the sim's AMBF states", lambda: ears.root and ears.cmd.get_subscription_count())
    sent = time.monotonic()
    ears.cmd.publish(body_cmd([0], [0.5]))  # +0.5 N m on outer_yaw, nothing else
    ears.wait(sim, "the effort applied", lambda: ears.root[-1][1].joint_efforts[0] == 0.5)
    t_on, on = next((t, m) for t, m in ears.root if t > sent and m.joint_efforts[0] == 0.5)
    ears.wait(sim, "the watchdog", lambda: ears.root[-1][1].joint_efforts[0] == 0.0, timeout=5)
    t_off, off = next((t, m) for t, m in ears.root if t > t_on and m.joint_efforts[0] == 0.0)
    # A wall-clock bound is the point here. Not before 0.5 s of wall time (this process's
    # clock, from before the send), and well before the 2 s a watchdog on simulated time would
    # take at 0.25x (the sim's own wall_time: this process may read its backlog late; a loaded
    # machine stalls the sim's loop for 0.1-0.4 s, so no tighter upper bound).
    wall = off.wall_time - on.wall_time
    assert t_off - sent >= 0.5 and wall < 1.0, (t_off - sent, wall)
    sim_elapsed = off.sim_time - on.sim_time
    assert sim_elapsed < 0.3, f"{sim_elapsed} s of simulated time: the watchdog counted sim time"
    assert any("watchdog" in e and f"{root}/Command" in e for e in ears.errors), ears.errors


@pytest.mark.wall_clock
def test_silent_world_client_releases_the_throttle(start_node, peer, mtm):
    sim = start_node("dvrk-sim", robot="mtm", **AMBF)
    ears = Listener(peer, mtm.description.root)
    ears.wait(sim, "World/State", lambda: ears.world and ears.world_cmd.get_subscription_count())
    held = WorldCmd(enable_step_throttling=True, step_clock=False, n_skip_steps=1)
    for _ in range(3):  # the world is held from the first message on
        ears.world_cmd.publish(held)
        last = time.monotonic()
        ears.spin_for(0.05)
    ears.spin_for(0.2)
    frozen = {m.sim_step for t, m in ears.world if last + 0.05 < t}
    assert len(frozen) == 1, f"the world stepped while throttled: {sorted(frozen)}"
    step = frozen.pop()
    ears.wait(sim, "the world running free", lambda: ears.world[-1][1].sim_step > step + 50)
    t_free = next(t for t, m in ears.world if m.sim_step > step)
    assert 0.5 <= t_free - last < 0.5 + 0.3, t_free - last
    assert any("World/Command" in e and "released" in e for e in ears.errors), ears.errors


def test_body_wrench_is_applied_and_joints_only_on_the_root(start_node, peer, mtm):
    """A wrench on the forearm is reported on its State while commanded and dropped by the
    watchdog (how it enters the dynamics: test_ambf_multibody); joint_cmds on a body other
    than the root are refused."""
    root = mtm.description.root
    sim = start_node("dvrk-sim", robot="mtm", **AMBF)
    ears = Listener(peer, root)
    forearm = []
    peer.node.create_subscription(
        RigidBodyState, f"{NS}forearm/State", lambda m: forearm.append(m), QOS
    )
    push = peer.node.create_publisher(RigidBodyCmd, f"{NS}forearm/Command", QOS)
    ears.wait(sim, "the forearm's State", lambda: forearm and push.get_subscription_count())
    bad = body_cmd([0], [0.1])
    push.publish(bad)
    ears.wait(sim, "an error", lambda: ears.errors)
    assert "joint_cmds" in ears.errors[0] and f"{NS}forearm/Command" in ears.errors[0]
    cmd = RigidBodyCmd()
    cmd.wrench.force.z = 5.0
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.3:  # AMBF's client repeats its commands
        push.publish(cmd)
        ears.spin_for(0.02)
    ears.wait(sim, "the wrench on the State", lambda: forearm[-1].wrench.force.z == 5.0)
    pushed = forearm[-1].wall_time
    # The watchdog drops it 0.5 s (wall) after the last command.
    ears.wait(sim, "the wrench dropped", lambda: forearm[-1].wrench.force.z == 0.0, timeout=10)
    assert forearm[-1].wall_time - pushed >= 0.5 - 0.05
