"""dvrk-controller against dvrk-sim, both as separate processes over real DDS, in lockstep.

The test is a third peer: it watches the state, pushes the tip and changes gains with
dvrk-gains, the way a user would.
"""

import bisect
import os
import subprocess
import time

import numpy as np
import pytest
from conftest import new_domain
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_testing import Peer, console_script, run_at_once, stamp_seconds
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from wall_clock import fifo_granted

from dvrk_impedance.control.parameters import PARAMETERS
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
        try:
            self.peer.spin_until(
                lambda: self.t >= t, timeout, f"/{self.arm} simulated time {t} s", processes
            )
        except AssertionError as exc:  # which stream this peer missed, if one
            streams = {"measured_js": self.states, "measured_cp": self.tip}
            seen = {k: (len(v), v[-1][0] if v else None) for k, v in streams.items()}
            seen["servo_jf"] = (len(self.commands), self.commands[-1] if self.commands else None)
            raise AssertionError(f"{exc}\nthis peer received (count, last stamp): {seen}") from None

    def tip_mean(self, t0, t1, processes, n=50):
        """The tip's mean position over [t0, t1] of simulated time, once the stream is past t1.
        This peer can fall behind the lockstep pair on a loaded machine, and the simulator's
        writer keeps a bounded history: samples are then lost. When fewer than n of the window
        arrived, the first n from t0 on count (each window lies where the arm has settled)."""
        self.until(t1, processes)
        start = bisect.bisect_left(self.tip, t0, key=lambda sample: sample[0])
        self.peer.spin_until(
            lambda: len(self.tip) - start >= n, 60.0, f"{n} tip poses from {t0} s", processes
        )
        window = [p for t, p in self.tip[start:] if t <= t1]
        return np.mean(window if len(window) >= n else [p for _, p in self.tip[start:][:n]], axis=0)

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
    """Paper Fig. 6: the arm under gravity compensation stays where it is put, the two nodes
    over DDS. One random configuration per arm: more configurations are the gravity_hold
    scenario's (test_scenarios, in-process: the engine test_engines shows bit-identical to
    this DDS pair on a hold)."""
    drifts = []
    for q0 in random_configurations(load(robot), 1, seed=12):
        domain = new_domain()  # one per run: see new_domain
        peer = Peer(domain)
        try:
            watch = Watch(peer, arm)
            sim, ctl = arm_pair(start_node, robot, q0, domain=domain, mode="gravity")
            watch.until(3.0, (sim, ctl))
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
    x0 = watch.tip_mean(t0 - 0.1, t0, procs)
    watch.push([0.0, 2.0, 0.0])
    t_push = watch.t
    d1 = watch.tip_mean(t_push + 1.8, t_push + 2.0, procs) - x0
    assert abs(d1[1] - 2.0 / K) < 0.05 * 2.0 / K, d1

    # A rejected change says why and changes nothing.
    bad = set_gains(peer, ros_domain, "stiffness:=[-1, 400, 400, 0.2, 0.2, 0.2]")
    assert bad.returncode == 1 and "stiffness" in bad.stderr and ">= 0" in bad.stderr, bad.stderr
    t_bad = watch.t
    d_bad = watch.tip_mean(t_bad + 0.3, t_bad + 0.5, procs) - x0
    assert abs(d_bad[1] - 2.0 / K) < 0.05 * 2.0 / K, d_bad

    good = set_gains(peer, ros_domain, f"stiffness:=[{2 * K}, {2 * K}, {2 * K}, 0.2, 0.2, 0.2]")
    assert good.returncode == 0, good.stderr
    t_change = watch.t
    d2 = watch.tip_mean(t_change + 2.3, t_change + 2.5, procs) - x0
    assert abs(d2[1] - 1.0 / K) < 0.05 * 1.0 / K, d2

    # controller/servo_cf (the teleoperation's force feedback) adds its wrench at the tip: the
    # opposite of the simulator's push cancels it, and the tip goes back to where it was.
    feedback = peer.node.create_publisher(WrenchStamped, "/MTMR/controller/servo_cf", QOS)
    msg = WrenchStamped()
    msg.wrench.force.y = -2.0
    peer.spin_until(lambda: feedback.get_subscription_count() > 0, 10.0, "servo_cf matched", procs)
    feedback.publish(msg)
    t_cf = watch.t
    d3 = watch.tip_mean(t_cf + 2.3, t_cf + 2.5, procs) - x0
    assert np.abs(d3).max() < 0.1 * 1.0 / K, d3
    assert not watch.errors, watch.errors  # no lockstep timeout: every state was answered


@pytest.mark.wall_clock
def test_stale_state_stops_commanding_and_says_so(start_node, peer):
    watch = Watch(peer, "MTMR")
    sim, ctl = arm_pair(start_node, "mtm", load("mtm").home, mode="gravity")
    # The simulator's first state can reach this peer before the controller has matched it:
    # only a stream of servo_jf shows the controller has states that can go stale.
    peer.spin_until(lambda: len(watch.commands) >= 10, 60, "the controller commanding", (sim, ctl))
    sim.stop()
    t_stop = time.monotonic()
    peer.spin_until(lambda: time.monotonic() > t_stop + 0.2, 5.0, "the last answers in flight")
    n_commands = len(watch.commands)
    peer.spin_until(lambda: watch.errors, 10.0, "the controller's stale-state error", (ctl,))
    assert "no measured_js" in watch.errors[0] and "stopped commanding" in watch.errors[0]
    assert len(watch.commands) == n_commands


@pytest.mark.wall_clock
def test_a_clock_catching_up_with_the_states_is_not_a_stale_state(start_node, peer):
    """On simulated time the node's clock (its /clock subscription) can trail the states it
    receives on a loaded machine, then catch up at once (a CI run: the lockstep answered every
    state, yet the controller stopped commanding). The test plays the arm: a state stamped
    80 ms ahead of the clock, then the clock 20 ms past it (no stale state), then 120 ms past
    it with no state since (stale)."""
    from crtk_msgs.msg import OperatingState
    from rosgraph_msgs.msg import Clock

    robot = load("mtm")
    ctl = start_node("dvrk-controller", robot="mtm", mode="gravity", **SIM_TIME)
    watch = Watch(peer, "MTMR")
    node = peer.node
    clock = node.create_publisher(Clock, "/clock", QOS)
    states = node.create_publisher(JointState, "/MTMR/measured_js", QOS)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)  # fmt: skip
    ready = OperatingState(state="ENABLED", is_homed=True, is_busy=False)
    ready.header.stamp.sec = 1
    node.create_publisher(OperatingState, "/MTMR/operating_state", latched).publish(ready)

    def tick(t):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = int(t), round((t % 1) * 1e9)
        clock.publish(msg)

    def state(t):
        msg = JointState(name=list(robot.joint_names), position=[float(x) for x in robot.home],
                         velocity=[0.0] * robot.nv, effort=[0.0] * robot.nv)  # fmt: skip
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), round((t % 1) * 1e9)
        states.publish(msg)

    def answered(t):
        return any(abs(stamp - t) < 1e-9 for stamp in watch.commands)

    deadline = time.monotonic() + 60.0
    while not answered(1.0):  # until the controller has matched and answers
        assert ctl.running() and time.monotonic() < deadline, "no answer to the first state"
        tick(1.0)
        state(1.0)
        peer.executor.spin_once(timeout_sec=0.05)
    state(1.08)  # the clock trails: still at 1.0
    peer.spin_until(lambda: answered(1.08), 5.0, "the answer to the state ahead", (ctl,))
    tick(1.1)  # caught up: 20 ms past the newest state
    wait = time.monotonic() + 0.3
    peer.spin_until(lambda: time.monotonic() > wait, 5.0, "0.3 s")
    assert not watch.errors, watch.errors
    tick(1.2)  # 120 ms past it, no state since
    peer.spin_until(lambda: watch.errors, 5.0, "the stale-state error", (ctl,))
    assert "no measured_js" in watch.errors[0] and "node's clock" in watch.errors[0], watch.errors


def test_realtime_priority_runs_every_thread_of_both_nodes_under_sched_fifo(start_node, peer):
    """realtime_priority: each node's threads (the middleware's included) under SCHED_FIFO at
    that priority while the loop runs; where this machine refuses SCHED_FIFO (no root, no
    rtprio limit), each node says so naming the parameter and runs on normally."""
    allowed = fifo_granted()
    watch = Watch(peer, "MTMR")
    sim = start_node("dvrk-sim", robot="mtm", mode="lockstep", start_enabled=True,
                     realtime_priority=7)  # fmt: skip
    ctl = start_node(
        "dvrk-controller", robot="mtm", mode="gravity", realtime_priority=7, **SIM_TIME
    )
    peer.spin_until(lambda: len(watch.commands) >= 10, 60, "the controller commanding", (sim, ctl))
    for node in (sim, ctl):
        pid = node.proc.pid
        threads = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        policies = {(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority)
                    for t in threads}  # fmt: skip
        if allowed:
            assert policies == {(os.SCHED_FIFO, 7)}, (node.name, len(threads), policies)
        else:
            assert policies == {(os.SCHED_OTHER, 0)}, (node.name, policies)
            assert "realtime_priority" in node.output(), node.output()


def gains(ros_domain, *args, timeout=60.0):
    """dvrk-gains on this test's domain (no simulator: nothing needs spinning meanwhile)."""
    return subprocess.run(
        [*console_script("dvrk-gains"), "/dvrk_controller", *args, "--timeout", "30"],
        env={**os.environ, "ROS_DOMAIN_ID": str(ros_domain)},
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def gains_here(capfd, *args):
    """dvrk-gains' main in this process, its output captured: the same code as the console
    script (run as a process once per test below) without an interpreter start per call."""
    from dvrk_impedance.ros.gains import main

    capfd.readouterr()
    code = main(["/dvrk_controller", *args, "--timeout", "30"])
    out, err = capfd.readouterr()
    return subprocess.CompletedProcess(["dvrk-gains", *args], code, out, err)


def listed(result):
    """name -> value text of a dvrk-gains listing."""
    return dict(line.split(": ", 1) for line in result.stdout.splitlines() if ": " in line)


def test_gains_lists_and_sets_every_parameter(start_node, ros_domain, capfd):
    ctl = start_node("dvrk-controller", robot="mtm", mode="impedance")
    listing = gains(ros_domain)
    assert listing.returncode == 0, listing.stderr
    values = listed(listing)
    missing = [p.name for p in PARAMETERS if p.name not in values]
    assert not missing, (missing, listing.stdout)
    assert (
        values["damping"] == "[]" and values["stiffness"] == "[200.0, 200.0, 200.0, 0.2, 0.2, 0.2]"
    )
    assert "remap" not in listing.stderr.lower(), listing.stderr  # name:=value is ours only

    # The parameters declared without a value (empty lists) exist and take their type.
    change = gains_here(
        capfd,
        "damping:=[20, 20, 20, 0.01, 0.01, 0.01]",
        "inertia:=[1, 1, 1, 0.01, 0.01, 0.01]",
        "joint_stiffness:=[50, 50, 50, 1, 1, 1, 1]",
        "joint_damping:=[5, 5, 5, 0.1, 0.1, 0.1, 0.1]",
        "damping_ratio:=1",  # an integer for a double: sent as a double
    )
    assert change.returncode == 0, change.stderr
    assert "remap" not in change.stderr.lower(), change.stderr
    back = listed(gains_here(capfd, "damping", "inertia", "joint_stiffness", "joint_damping"))
    assert back == {
        "damping": "[20.0, 20.0, 20.0, 0.01, 0.01, 0.01]",
        "inertia": "[1.0, 1.0, 1.0, 0.01, 0.01, 0.01]",
        "joint_stiffness": "[50.0, 50.0, 50.0, 1.0, 1.0, 1.0, 1.0]",
        "joint_damping": "[5.0, 5.0, 5.0, 0.1, 0.1, 0.1, 0.1]",
    }, back
    assert gains_here(capfd, "damping:=[]").returncode == 0  # back to damping_ratio

    unknown = gains_here(capfd, "stifness:=[1, 1, 1, 1, 1, 1]")
    assert unknown.returncode == 1 and "has no parameter stifness" in unknown.stderr, unknown
    huge = gains_here(capfd, "stiffness:=[1e300, 200, 200, 0.2, 0.2, 0.2]")
    assert huge.returncode == 1, huge
    assert "stiffness[0]: expected <= 100000 N/m (upper bound)" in huge.stderr, huge.stderr
    assert listed(gains_here(capfd, "stiffness"))["stiffness"].startswith("[200.0")
    assert ctl.running()


def test_help_answers_without_a_node_and_the_template_starts_one(start_node, ros_domain, tmp_path):
    ctl_cmd = console_script("dvrk-controller")
    started = time.monotonic()
    *helps, template = run_at_once(
        [[*ctl_cmd, "--help"], [*ctl_cmd, "-h"], [*ctl_cmd, "--params-template", "kuka"]]
    )
    for usage in helps:
        assert usage.returncode == 0, usage.stderr
        assert usage.stdout.startswith("usage: dvrk-controller"), usage.stdout
        assert "--params-file" in usage.stdout and "[INFO]" not in usage.stdout + usage.stderr
        for p in PARAMETERS:
            assert f"  {p.name}: " in usage.stdout, p.name
    assert "stiffness: double array (6) = [200, 200, 200, 0.2, 0.2, 0.2] in [0, 100000]" in (
        usage.stdout
    )
    assert time.monotonic() - started < 30.0
    assert template.returncode == 0, template.stderr
    path = tmp_path / "kuka.yaml"
    path.write_text(template.stdout)
    ctl = start_node("dvrk-controller", "--ros-args", "--params-file", str(path))
    values = listed(gains(ros_domain))
    assert values["robot"] == "kuka", values
    assert values["stiffness"] == "[1500.0, 1500.0, 1500.0, 100.0, 100.0, 100.0]"
    assert values["nullspace_stiffness"] == "20.0" and values["damping"] == "[]"
    assert ctl.running(), ctl.output()


def test_out_of_bounds_at_start_up_is_refused_with_the_reason(ros_domain):
    cases = (
        ("damping_ratio:=50.0", "damping_ratio: expected <= 10 (upper bound), got 50.0"),
        ("stiffness:=[1.0e+300, 1.0, 1.0, 1.0, 1.0, 1.0]", "stiffness[0]: expected <= 100000"),
        ("damping_ratio:=1", "damping_ratio: expected a double"),
    )
    runs = run_at_once(
        [[*console_script("dvrk-controller"), "--ros-args", "-p", arg] for arg, _ in cases],
        env={**os.environ, "ROS_DOMAIN_ID": str(ros_domain)},
    )
    for (arg, reason), run in zip(cases, runs, strict=True):
        assert run.returncode == 2 and reason in run.stderr, (arg, run.stderr)
        assert "Traceback" not in run.stderr, run.stderr


def test_handshake_enables_homes_then_commands_and_stops_when_disabled(start_node, peer, tmp_path):
    """As on a real dVRK arm: the arm starts DISABLED; the controller enables and homes it,
    commands only once it is ENABLED and homed, turns the arm's own gravity compensation off
    (it adds its own), and stops when the arm leaves ENABLED, saying so."""
    from crtk_msgs.msg import OperatingState, StringStamped
    from rclpy.qos import DurabilityPolicy
    from std_msgs.msg import Bool

    watch = Watch(peer, "MTMR")
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    states, gravity = [], []
    node = peer.node
    node.create_subscription(OperatingState, "/MTMR/operating_state", states.append, latched)
    node.create_subscription(Bool, "/MTMR/use_gravity_compensation", gravity.append, QOS)
    state_command = node.create_publisher(StringStamped, "/MTMR/state_command", QOS)
    home = load("mtm").home
    # The controller first, and matched with this test's servo_jf subscription before there is
    # an arm to command: the test sees the controller's very first command (a late match would
    # show a later one, of an arm floating from its homing's last velocity).
    ctl = start_node("dvrk-controller", robot="mtm", mode="gravity", **SIM_TIME)
    peer.spin_until(
        lambda: node.count_publishers("/MTMR/servo_jf") > 0, 60.0, "the controller", (ctl,)
    )
    bag = tmp_path / "sim.mcap"  # the simulator's own record: every state and command
    sim = start_node(
        "dvrk-sim", robot="mtm", mode="lockstep", initial_joint_positions=list(home + 0.05),
        record=str(bag),
    )  # fmt: skip
    peer.spin_until(lambda: watch.commands, 60.0, "the controller's first servo_jf", (sim, ctl))
    # The arm started DISABLED (dvrk-sim's default) and 0.05 rad off home; only the
    # controller talks to it, so an ENABLED, homed arm at home is its handshake's doing.
    peer.spin_until(
        lambda: states and states[-1].state == "ENABLED" and states[-1].is_homed and gravity,
        10.0,
        "operating_state ENABLED and homed, and the arm's gravity compensation set",
        (sim, ctl),
    )
    last = states[-1]
    assert last.state == "ENABLED" and last.is_homed and not last.is_busy, last
    assert gravity and gravity[-1].data is False  # the controller adds gravity: the arm not
    # Homed: the arm was driven to its home pose before the controller took over.
    watch.until(watch.commands[0] + 1.0, (sim, ctl))
    assert not watch.errors, watch.errors

    msg = StringStamped(string="disable")
    state_command.publish(msg)
    peer.spin_until(
        lambda: any("left ENABLED" in e for e in watch.errors), 30.0, "the stop report", (ctl,)
    )
    # The commands stop: none for a whole second. Those still arriving after the report were
    # in flight, in this peer's queue (depth QOS.depth) on a busy machine.
    n = len(watch.commands)
    seen = [n, time.monotonic()]

    def quiet_for_a_second():
        if len(watch.commands) != seen[0]:
            seen[:] = [len(watch.commands), time.monotonic()]
        return time.monotonic() - seen[1] > 1.0

    peer.spin_until(quiet_for_a_second, 10.0, "a second without commands", (sim, ctl))
    assert len(watch.commands) <= n + QOS.depth, (n, len(watch.commands))

    # The state the controller's first command answered (its stamp is that state's), from
    # the simulator's record (this test's own subscription may match the simulator late, or
    # drop states on a busy machine): the arm at home, held there by its homing. A later one
    # would show the arm already floating on the controller's gravity, drifting at its
    # homing's last speed (a CI run judged one 0.0203 rad off so).
    from dvrk_impedance.bags.reader import read_bag

    assert sim.stop() == 0, sim.output()
    record = read_bag(bag)
    states, t0 = record.topic("/MTMR/measured_js"), record.topic("/MTMR/servo_jf").stamp[0]
    k = int(np.argmin(np.abs(states.stamp - t0)))
    assert abs(states.stamp[k] - t0) < 1e-6, "the first command answers a recorded state"
    q_first = states.position[k, : len(home)]
    assert np.max(np.abs(q_first - home)) < 0.02, q_first - home  # it started 0.05 rad off


def test_first_command_answers_a_state_sampled_after_the_ready_report(start_node, peer):
    """The handshake race: states sampled while the arm was still homing can reach the
    controller after the ready report (two topics, no order between them). The test is the
    arm: ENABLED and homed as of t = 5 s; a state stamped 4.9 s (homing) is not answered, the
    one stamped 5.0 s is."""
    from crtk_msgs.msg import OperatingState
    from rclpy.qos import DurabilityPolicy

    mtm = load("mtm")
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    node = peer.node
    answered = []
    node.create_subscription(
        JointState, "/MTMR/servo_jf", lambda m: answered.append(stamp_seconds(m)), QOS
    )
    state_pub = node.create_publisher(OperatingState, "/MTMR/operating_state", latched)
    js_pub = node.create_publisher(JointState, "/MTMR/measured_js", QOS)
    ctl = start_node("dvrk-controller", robot="mtm", mode="gravity", **SIM_TIME)
    peer.spin_until(lambda: js_pub.get_subscription_count() > 0, 60.0, "the controller", (ctl,))

    def state(t):
        msg = JointState(name=list(mtm.joint_names), position=mtm.home.tolist())
        msg.velocity, msg.effort = [0.0] * mtm.nv, [0.0] * mtm.nv
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), round((t % 1) * 1e9)
        return msg

    ready = OperatingState(state="ENABLED", is_homed=True, is_busy=False)
    ready.header.stamp.sec = 5
    state_pub.publish(ready)
    peer.spin_until(lambda: state_pub.get_subscription_count() > 0, 10.0, "the subscription")
    # Until the controller has taken the report: homing states, none answered.
    deadline = time.monotonic() + 30.0
    t = 4.0
    while not answered or answered[-1] < 5.0:
        assert time.monotonic() < deadline, f"no answer to a ready arm's state: {answered}"
        js_pub.publish(state(min(t, 4.9)))
        js_pub.publish(state(5.0))
        t += 0.001
        peer.executor.spin_once(timeout_sec=0.05)
    assert all(s >= 5.0 for s in answered), f"a homing state (4.9 s) was answered: {answered}"


def test_a_state_sent_again_gets_the_same_answer(start_node, peer):
    """A lockstep simulator sends its first state again until an answer arrives (the first
    may have gone out before the match): the controller answers it alike, its state advanced
    once per state. Here with waypoints, whose target turns after the first period: answered
    twice, a second answer from the turned target would differ (the DDS run then differed from
    the in-process one)."""
    mtm = load("mtm")
    node = peer.node
    answers = []
    sub = node.create_subscription(
        JointState, "/MTMR/servo_jf",
        lambda m: answers.append((stamp_seconds(m), np.array(m.effort))), QOS,
    )  # fmt: skip
    js_pub = node.create_publisher(JointState, "/MTMR/measured_js", QOS)
    ctl = start_node(
        "dvrk-controller", robot="mtm", mode="impedance", crtk_handshake=False,
        waypoints=[0.05, 0.0, 0.0], **SIM_TIME,
    )  # fmt: skip
    peer.spin_until(
        lambda: js_pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0,
        60.0, "the controller matched both ways", (ctl,),
    )  # fmt: skip
    msg = JointState(name=list(mtm.joint_names), position=mtm.home.tolist())
    msg.velocity, msg.effort = [0.0] * mtm.nv, [0.0] * mtm.nv
    for n, t in ((1, 0.0), (2, 0.0), (3, 0.001)):
        msg.header.stamp.sec, msg.header.stamp.nanosec = 0, round(t * 1e9)
        js_pub.publish(msg)
        peer.spin_until(lambda n=n: len(answers) >= n, 30.0, f"answer {n}", (ctl,))
    (t0, first), (t1, again), (t2, next_) = answers
    assert (t0, t1, t2) == (0.0, 0.0, 0.001), answers
    assert np.array_equal(first, again), (first, again)
    # The target turned once, after the first period: the next state's answer pulls along +x.
    J = mtm.jacobian(mtm.home)
    assert (np.linalg.pinv(J.T) @ (next_ - first))[0] > 1.0, next_ - first


def test_a_measured_js_it_cannot_use_is_ignored_with_the_reason_and_any_order_is_answered(
    start_node, peer
):
    """measured_js as a driver may send it, over DDS: in our joint order, then in another
    (answered in ours: gravity mode, so each answer is g(q) of that state alone), with a
    NaN, a joint missing or too few positions (each ignored, the reason on /<arm>/warning,
    nothing answered), and again in order. The compiled engine reads the usual stream in
    C++: each of these must leave it, and come back to it, as the reference path decides."""
    mtm = load("mtm")
    node = peer.node
    answers, warnings = {}, []
    sub = node.create_subscription(
        JointState, "/MTMR/servo_jf",
        lambda m: answers.setdefault(round(stamp_seconds(m) * 1e3), np.array(m.effort)), QOS,
    )  # fmt: skip
    node.create_subscription(String, "/MTMR/warning", lambda m: warnings.append(m.data), QOS)
    js_pub = node.create_publisher(JointState, "/MTMR/measured_js", QOS)
    ctl = start_node("dvrk-controller", robot="mtm", mode="gravity", crtk_handshake=False)
    peer.spin_until(
        lambda: js_pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0,
        60.0, "the controller matched both ways", (ctl,),
    )  # fmt: skip
    names = list(mtm.joint_names)
    rng = np.random.default_rng(5)
    poses = {k: mtm.home + rng.uniform(-0.3, 0.3, mtm.nv) for k in range(12)}
    shuffled = [names.index(n) for n in (names[3:] + names[:3])]
    bad = {
        5: ("non-finite position or velocity", names, np.r_[np.nan, poses[5][1:]]),
        6: ("lacks joints ['wrist_roll']", names[:-1], poses[6][:-1]),
        7: ("expected 7 positions", names, poses[7][:6]),
    }

    def state(k):
        if k in bad:
            _, n, q = bad[k]
        elif 3 <= k <= 4 or 8 <= k <= 9:
            n, q = [names[i] for i in shuffled], poses[k][shuffled]
        else:
            n, q = names, poses[k]
        msg = JointState(name=n, position=list(q), velocity=[0.0] * len(q))
        msg.header.stamp.nanosec = k * 1_000_000
        return msg

    for k in range(12):
        js_pub.publish(state(k))
        if k in bad:
            reason = bad[k][0]
            peer.spin_until(
                lambda r=reason: any(r in w for w in warnings), 30.0, f"'{reason}'", (ctl,)
            )
        else:
            peer.spin_until(lambda k=k: k in answers, 30.0, f"the answer to state {k}", (ctl,))
    assert all("measured_js ignored" in w for w in warnings), warnings
    assert sorted(answers) == [k for k in range(12) if k not in bad], sorted(answers)
    for k, tau in answers.items():  # in our order whatever the state's
        np.testing.assert_allclose(tau, mtm.gravity(poses[k]), rtol=1e-9, atol=1e-12)
