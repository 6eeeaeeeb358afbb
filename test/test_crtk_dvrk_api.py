"""The dVRK's own Python API (dvrk_python's dvrk.arm, dvrk.mtm, dvrk.psm, dvrk.ecm) against
dvrk-sim over real DDS, through a client of our own written to that contract (the topics
each class connects to and what it sends, from the dVRK's public sources; none of its code):
the connection check of each class, relative moves, the trajectory ratio, servo_ci's
impedance and half-space walls, the PSM's jaw, the controller's servo_ci, the pedals, and the
bad input each refuses on /<arm>/error. The simulators run with use_sim_time, so the stamps
(operating_state, measured_cp) are simulated time whatever the machine's load.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest
import wall_clock
from crtk_msgs.msg import CartesianImpedance, OperatingState, StringStamped
from crtk_msgs.srv import QueryForwardKinematics, QueryInverseKinematics
from geometry_msgs.msg import PoseStamped, Quaternion, TwistStamped, WrenchStamped
from ros_testing import console_script
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Bool, Empty, Float64, Float64MultiArray, String
from test_crtk import LATCHED, LATCHED_ALL, QOS, ArmClient, planned_duration, pose_of

# The state topics at the real arm's rate (the dVRK's ROS bridge: 100 Hz by default), which
# dvrk_python's clients are written for; every control period decoded here costs CPU only.
STATE_RATE = 100.0

# What each class of dvrk_python 2.4 connects to under /<arm>/: (topic, type) it publishes
# (the arm must subscribe) and subscribes (the arm must publish), and its services.
ARM_SENDS = [
    ("state_command", StringStamped),
    ("hold", Empty),
    ("free", Empty),
    ("servo_jp", JointState),
    ("servo_jr", JointState),
    ("servo_jf", JointState),
    ("move_jp", JointState),
    ("move_jr", JointState),
    ("servo_cp", PoseStamped),
    ("move_cp", PoseStamped),
    ("spatial/servo_cf", WrenchStamped),
    ("body/servo_cf", WrenchStamped),
    ("body/set_cf_orientation_absolute", Bool),
    ("use_gravity_compensation", Bool),
    ("trajectory_j/set_ratio", Float64),
]
ARM_READS = [
    ("operating_state", OperatingState),
    ("setpoint_js", JointState),
    ("setpoint_cp", PoseStamped),
    ("measured_js", JointState),
    ("measured_cp", PoseStamped),
    ("measured_cv", TwistStamped),
    ("spatial/measured_cf", WrenchStamped),
    ("spatial/jacobian", Float64MultiArray),
    ("body/measured_cf", WrenchStamped),
    ("body/jacobian", Float64MultiArray),
    ("local/measured_cp", PoseStamped),
    ("local/setpoint_cp", PoseStamped),
    ("trajectory_j/ratio", Float64),
]
ARM_SERVICES = [
    ("forward_kinematics", QueryForwardKinematics),
    ("local/forward_kinematics", QueryForwardKinematics),
    ("inverse_kinematics", QueryInverseKinematics),
]
CLASSES = {
    "arm": (ARM_SENDS, ARM_READS),
    "ecm": (ARM_SENDS, ARM_READS),
    "mtm": (
        ARM_SENDS
        + [
            ("lock_orientation", Quaternion),
            ("unlock_orientation", Empty),
            ("servo_ci", CartesianImpedance),
        ],
        ARM_READS + [("gripper/measured_js", JointState)],
    ),
    "psm": (
        ARM_SENDS
        + [
            ("jaw/servo_jp", JointState),
            ("jaw/move_jp", JointState),
            ("jaw/servo_jf", JointState),
            ("emulate_tool_present", Bool),
        ],
        ARM_READS + [("jaw/measured_js", JointState), ("jaw/setpoint_js", JointState)],
    ),
}


def check_connections(peer, arm: str, kind: str, timeout: float = 20.0) -> list[str]:
    """The connection check of one class: its publishers, subscriptions and service clients
    under /<arm>, waited on up to `timeout` s; what is still not connected (then removed)."""
    node, sends, reads = peer.node, *CLASSES[kind]
    pubs = [node.create_publisher(t, f"/{arm}/{name}", 10) for name, t in sends]
    subs = [node.create_subscription(t, f"/{arm}/{name}", lambda _m: None, 10) for name, t in reads]
    clients = [node.create_client(t, f"/{arm}/{name}") for name, t in ARM_SERVICES]

    def missing():
        return [p.topic_name for p in pubs if not p.get_subscription_count()] + [
            s.topic_name for s in subs if not s.get_publisher_count()
        ] + [c.srv_name for c in clients if not c.service_is_ready()]  # fmt: skip

    try:
        peer.spin_until(lambda: not missing(), timeout, f"{kind} connections")
    except AssertionError:
        pass
    left = missing()
    for p in pubs:
        node.destroy_publisher(p)
    for s in subs:
        node.destroy_subscription(s)
    for c in clients:
        node.destroy_client(c)
    return left


class DvrkClient(ArmClient):
    """ArmClient (test_crtk: CRTK state machine, measured_*) plus what the dVRK classes add."""

    def __init__(self, peer, arm: str):
        super().__init__(peer, arm)
        ns, node = f"/{arm}", peer.node
        for topic, msg_type in (
            ("servo_jr", JointState),
            ("move_jr", JointState),
            ("trajectory_j/set_ratio", Float64),
            ("servo_ci", CartesianImpedance),
            ("sim/applied_wrench", WrenchStamped),
            ("jaw/move_jp", JointState),
            ("jaw/servo_jp", JointState),
            ("hold", Empty),
        ):
            self.pub[topic] = node.create_publisher(msg_type, f"{ns}/{topic}", QOS)
        self.ratios: list[float] = []
        node.create_subscription(  # transient local: the latched value reaches it
            Float64, f"{ns}/trajectory_j/ratio", lambda m: self.ratios.append(m.data), LATCHED_ALL
        )
        for topic in ("jaw/measured_js", "jaw/setpoint_js"):
            node.create_subscription(JointState, f"{ns}/{topic}", self._keeper(topic), QOS)

    def t(self) -> float:
        """Simulated time [s] of the latest measured_cp (use_sim_time)."""
        s = self.last["measured_cp"].header.stamp
        return s.sec + s.nanosec * 1e-9

    def run_for(self, seconds: float) -> None:
        """Spin until `seconds` of simulated time have passed."""
        end = self.t() + seconds
        self.wait(lambda: self.t() >= end, f"{seconds} s of simulated time", 30 + 10 * seconds)

    def moves_away(self, axis: int, distance: float, force) -> float:
        """Push `force` (3,) [N] from a moment 0.2 s ahead (stamped: the simulator applies
        it then, whatever the transport's delay); simulated seconds from then until the tip
        is `distance` [m] further along +axis (base axes)."""
        x0, at = self.cp()[axis, 3], self.t() + 0.2
        self.push(force, at=at)
        self.wait(lambda: self.cp()[axis, 3] - x0 > distance, f"{distance} m along {axis}", 30)
        return self.t() - at

    def push(self, force, *, at: float = 0.0) -> None:
        """A push at the tip (3,) [N], base axes, now or at simulated time `at` [s]."""
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(at), round(at % 1 * 1e9) % 10**9
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(f) for f in force)
        self.pub["sim/applied_wrench"].publish(msg)

    def move(self, topic: str, values) -> float:
        """A move (move_jp, move_jr, jaw/move_jp); its time from is_busy to done [s, sim]."""
        before, n_states = len(self.history["goal_reached"]), len(self.states)
        self.joints(topic, values)
        self.wait(lambda: len(self.history["goal_reached"]) > before, f"{topic} goal", 60)
        assert self.history["goal_reached"][before][1].data is True

        def busy_then_done():
            # Its states, not goal_reached's order: a stalled executor takes ready messages in
            # its own order, goal_reached perhaps before the state that said busy.
            states = self.states[n_states:]
            k = next((i for i, s in enumerate(states) if s.is_busy), None)
            return k is not None and any(not s.is_busy for s in states[k:])

        self.wait(busy_then_done, f"{topic}: is_busy, then not")
        states = self.states[n_states:]
        busy = next(s for s in states if s.is_busy)
        done = next(s for s in states if _stamp(s) >= _stamp(busy) and not s.is_busy)
        return _stamp(done) - _stamp(busy)


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def servo_ci(T, *, k=(0.0, 0.0, 0.0), k_neg=None, d=(0.0, 0.0, 0.0)) -> CartesianImpedance:
    """The dVRK's example, written anew: stiffness and damping about the tip pose T, base
    axes, negative numbers for a restoring spring (its sign convention)."""
    msg = CartesianImpedance()
    msg.force_orientation.w = msg.torque_orientation.w = 1.0
    msg.force_position.x, msg.force_position.y, msg.force_position.z = (float(x) for x in T[:3, 3])
    for side, stiffness in (("positive", k), ("negative", k if k_neg is None else k_neg)):
        gains = getattr(msg, f"position_{side}")
        gains.p.x, gains.p.y, gains.p.z = (-float(x) for x in stiffness)
        gains.d.x, gains.d.y, gains.d.z = (-float(x) for x in d)
    return msg


# operating_state stamped on the node clock (the /clock the simulator received): the move times,
# hence the simulator under SCHED_FIFO, as the dVRK's loop (beside two busy loops: 0.99-1.01x
# the planned time, 0.05 allowed)
@pytest.mark.realtime
def test_mtm_connects_as_dvrk_arm_mtm_and_ecm_moves_relatively_ratio_and_servo_ci(start_node, peer):
    sim = start_node(
        "dvrk-sim", robot="mtm", use_sim_time=True, state_rate=STATE_RATE,
        realtime_priority=wall_clock.REALTIME_PRIORITY,
    )  # fmt: skip
    for kind in ("arm", "ecm", "mtm"):
        assert check_connections(peer, "MTMR", kind) == [], kind
    c = DvrkClient(peer, "MTMR")
    c.connect(sim)
    c.wait(lambda: c.ratios and "measured_cp" in c.last, "the latched trajectory_j/ratio")
    assert c.ratios == [1.0]  # latched: a late subscriber has it without asking
    c.enable_and_home()

    # move_jr goes by the relative amount, from the setpoint.
    c.wait(lambda: "setpoint_js" in c.last, "setpoint_js")
    q0 = np.array(c.last["setpoint_js"].position)
    dq = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    took = c.move("move_jr", dq)
    # (operating_state is stamped with the node's clock, /clock as the simulator received it:
    # tens of ms of jitter on a loaded machine; the exact times are test_crtk_dvrk_core's)
    assert took == pytest.approx(planned_duration(0.3), rel=0.05)
    c.wait(lambda: np.abs(c.q() - (q0 + dq)).max() < 3e-3, "the arm at q0 + dq", 10)

    # A ratio of 0.5: the same distance back takes the profile's longer time.
    n_ratio = len(c.ratios)
    c.pub["trajectory_j/set_ratio"].publish(Float64(data=0.5))
    c.wait(lambda: c.ratios[n_ratio:] == [0.5], "trajectory_j/ratio 0.5")
    slow = c.move("move_jp", q0)
    assert slow == pytest.approx(planned_duration(0.3) * np.sqrt(2.0), rel=0.05)  # short move

    # Bad input, refused on error naming the field; nothing applied. The setpoint is read by
    # its own stamps after the move's done state: measured_cp's queue, and setpoint_js's,
    # trailed on a loaded machine (a move's last setpoints, 6e-6 rad short, read as "held").
    done = max(_stamp(s) for s in c.states if not s.is_busy)

    def setpoint_after(t: float) -> np.ndarray:
        c.wait(lambda: _stamp(c.last["setpoint_js"]) > t, f"a setpoint_js after {t:.3f} s", 30)
        return np.array(c.last["setpoint_js"].position)

    held = setpoint_after(done + 0.1)
    for send, words in (
        (lambda: c.pub["trajectory_j/set_ratio"].publish(Float64(data=1.5)), "data 1.5"),
        (lambda: c.joints("move_jr", [3.0, 0, 0, 0, 0, 0, 0]), "move_jr refused: outer_yaw"),
        (lambda: c.joints("servo_jr", [0.1] * 5), "5 joint values, expected 7"),
    ):
        n = len(c.errors)
        send()
        c.said(words, n, words)
    np.testing.assert_allclose(setpoint_after(_stamp(c.last["setpoint_js"]) + 0.3), held, atol=1e-6)
    assert c.ratios[-1] == 0.5 and len(c.ratios) == n_ratio + 1

    # servo_ci, 200 N/m along z and nothing in x/y: 2 N along z deflects 10 mm.
    T0 = c.cp()
    c.pub["servo_ci"].publish(servo_ci(T0, k=(0.0, 0.0, 200.0), d=(0.0, 0.0, 5.0)))
    c.run_for(0.3)
    c.push([0.0, 0.0, 2.0])
    c.run_for(2.5)
    dz = c.cp()[2, 3] - T0[2, 3]
    assert dz == pytest.approx(0.010, abs=0.5e-3), f"{dz * 1e3:.2f} mm"
    bad = servo_ci(T0, k=(0.0, 0.0, -200.0))  # a positive (pushing) stiffness
    n = len(c.errors)
    c.pub["servo_ci"].publish(bad)
    c.said("servo_ci refused: position_negative.p.z: 200 N/m is a positive stiffness", n, "bad")
    bad = servo_ci(T0, d=(float("nan"), 0.0, 0.0))
    c.pub["servo_ci"].publish(bad)
    c.said("position_negative.d.x: nan is not finite", n, "the non-finite damping")
    c.run_for(0.5)
    assert c.cp()[2, 3] - T0[2, 3] == pytest.approx(dz, abs=0.5e-3)  # the good one still holds
    # Along x: free, far past a spring's 10 mm (0.2 s in the arm's core, test_crtk_dvrk_core).
    assert c.moves_away(0, 0.03, [2.0, 0.0, 0.0]) < 0.6

    # A half-space wall below z0: a push into it stops within 1 mm (2 N on 2 kN/m), a pull
    # away from it goes freely.
    c.push([0.0, 0.0, 0.0])
    c.pub["hold"].publish(Empty())
    c.run_for(0.5)
    T0 = c.cp()
    c.pub["servo_ci"].publish(servo_ci(T0, k_neg=(0.0, 0.0, 2000.0), d=(0.0, 0.0, 10.0)))
    c.push([0.0, 0.0, -2.0])
    c.run_for(1.5)
    dz = c.cp()[2, 3] - T0[2, 3]
    assert -1.3e-3 < dz < -0.7e-3, f"{dz * 1e3:.2f} mm into the wall"
    assert c.moves_away(2, 0.02, [0.0, 0.0, 2.0]) < 0.6
    c.push([0.0, 0.0, 0.0])
    assert sim.running()


def test_psm_connects_as_dvrk_psm_and_its_jaw_opens_and_closes(start_node, peer):
    sim = start_node("dvrk-sim", robot="psm", arm="PSM1", use_sim_time=True, state_rate=STATE_RATE)
    assert check_connections(peer, "PSM1", "psm") == []
    c = DvrkClient(peer, "PSM1")
    c.connect(sim)
    c.wait(lambda: "measured_cp" in c.last, "measured_cp")
    c.enable_and_home()
    jaw = list(c.last["measured_js"].name).index("jaw")
    for angle in (1.0, 0.0):  # open, close
        took = c.move("jaw/move_jp", [angle])
        assert took > 0.2  # interpolated, not a step
        c.wait(lambda a=angle: abs(c.last["jaw/measured_js"].position[0] - a) < 0.01, "jaw", 10)
        assert c.q()[jaw] == pytest.approx(c.last["jaw/measured_js"].position[0], abs=0.01)
        c.wait(lambda a=angle: c.last["jaw/setpoint_js"].position[0] == a, "jaw/setpoint_js", 10)
    # A move of the dVRK PSM's six joints (the jaw apart) leaves the jaw where it is.
    six = np.delete(c.q(), jaw) + [0.0, 0.0, 0.02, 0.0, 0.0, 0.0]
    c.move("move_jp", six)
    c.wait(lambda: abs(np.delete(c.q(), jaw)[2] - six[2]) < 1e-3, "the insertion", 10)
    assert abs(c.last["jaw/measured_js"].position[0]) < 0.01
    # local/query_cp with the PSM's six kinematic joints (the dVRK's examples send six): the
    # pose MuJoCo measures at the tip; an inner link's frame (fewer joints) is refused.
    fk = peer.node.create_client(QueryForwardKinematics, "/PSM1/local/query_cp")
    c.wait(fk.service_is_ready, "local/query_cp")
    # At rest first: the query's joints and the compared pose are two samples (a CI run
    # compared them 1.1 mm apart while the insertion still settled within its 1 mm).
    c.wait(lambda: np.max(np.abs(c.last["measured_js"].velocity)) < 1e-4, "the PSM at rest", 10)
    answers = []
    for jp in (np.delete(c.q(), jaw), np.delete(c.q(), jaw)[:3]):
        future = fk.call_async(QueryForwardKinematics.Request(jp=[float(x) for x in jp]))
        c.wait(future.done, "the forward kinematics answer")
        answers.append(future.result())
    assert answers[0].result, answers[0].message
    np.testing.assert_allclose(pose_of(answers[0].cp), c.cp(), atol=1e-3)  # (two samples)
    assert not answers[1].result and "expected 6" in answers[1].message, answers[1].message
    n = len(c.errors)
    c.joints("jaw/servo_jp", [1.5])
    c.said("jaw/servo_jp refused: position 1.5 rad outside the jaw's commanded", n, "the limit")
    tool = peer.node.create_publisher(Bool, "/PSM1/emulate_tool_present", QOS)
    peer.spin_until(tool.get_subscription_count, 10, "emulate_tool_present")
    tool.publish(Bool(data=False))
    c.spin_for(0.5)  # (two topics: no order between them)
    c.joints("jaw/move_jp", [0.5])
    c.said("jaw/move_jp refused: the tool is absent", n, "the absent tool")
    c.run_for(0.3)
    assert abs(c.last["jaw/measured_js"].position[0]) < 0.01  # nothing applied
    assert sim.running()


def test_a_latched_state_command_sent_before_the_arm_is_there_is_taken(start_node, peer):
    """dvrk_python's client publishes state_command latched, at once, and waits for the state
    to change (its "failed to home PSM1 within 10.0 seconds" when the arm dropped it): the arm
    takes what a latched publisher sent before discovery, and nothing replays it later."""
    states = []
    node = peer.node
    node.create_subscription(OperatingState, "/PSM1/operating_state", states.append, LATCHED_ALL)
    latched = node.create_publisher(StringStamped, "/PSM1/state_command", LATCHED)
    latched.publish(StringStamped(string="enable"))  # no arm yet
    sim = start_node(
        "dvrk-sim", robot="psm", arm="PSM1", use_sim_time=True, state_rate=STATE_RATE
    )  # starts DISABLED
    peer.spin_until(
        lambda: states and states[-1].state == "ENABLED", 30.0, "ENABLED by the latched enable",
        (sim,),
    )  # fmt: skip
    volatile = node.create_publisher(StringStamped, "/PSM1/state_command", QOS)
    peer.spin_until(lambda: volatile.get_subscription_count() > 0, 30.0, "the arm", (sim,))
    volatile.publish(StringStamped(string="disable"))
    peer.spin_until(lambda: states[-1].state == "DISABLED", 30.0, "DISABLED", (sim,))
    n = len(states)
    end = time.monotonic() + 1.0
    peer.spin_until(lambda: time.monotonic() > end, 5.0, "a second", (sim,))
    assert all(s.state == "DISABLED" for s in states[n - 1 :]), [s.state for s in states]
    assert sim.running()


def test_the_controller_takes_servo_ci_as_its_seed_law_gains(start_node, peer):
    from rcl_interfaces.srv import GetParameters

    ctrl = start_node("dvrk-controller", robot="mtm", crtk_handshake=False)
    errors = []
    peer.node.create_subscription(String, "/MTMR/error", lambda m: errors.append(m.data), QOS)
    pub = peer.node.create_publisher(CartesianImpedance, "/MTMR/controller/servo_ci", QOS)
    peer.spin_until(lambda: pub.get_subscription_count(), 30, "controller/servo_ci", [ctrl])
    T = np.eye(4)
    T[:3, 3] = [0.0, -0.3, -0.2]
    pub.publish(servo_ci(T, k=(300.0, 250.0, 200.0), d=(20.0, 15.0, 10.0)))
    client = peer.node.create_client(GetParameters, "/dvrk_controller/get_parameters")
    peer.spin_until(client.service_is_ready, 30, "get_parameters", [ctrl])
    names = ["mode", "stiffness", "damping", "stiffness_negative", "damping_negative"]

    def values():
        future = client.call_async(GetParameters.Request(names=names))
        peer.spin_until(future.done, 10, "the parameters", [ctrl])
        mode, *gains = future.result().values
        return [mode.string_value, *(list(g.double_array_value)[:3] for g in gains)]

    peer.spin_until(lambda: values()[0] == "impedance", 10, "mode impedance", [ctrl])
    assert values()[1:] == [[300.0, 250.0, 200.0], [20.0, 15.0, 10.0], [], []]  # symmetric
    # Per side: the positive side's gains as stiffness/damping, the negative side's apart.
    pub.publish(servo_ci(T, k=(0.0, 0.0, 200.0), k_neg=(0.0, 0.0, 2000.0), d=(1.0, 2.0, 3.0)))
    peer.spin_until(lambda: values()[3] == [0.0, 0.0, 2000.0], 10, "the negative side", [ctrl])
    assert values()[1:] == [[0.0, 0.0, 200.0], [1.0, 2.0, 3.0], [0.0, 0.0, 2000.0], []]
    bad = servo_ci(T, k=(0.0, 0.0, 100.0))
    bad.position_negative.deadband.x = 0.001
    pub.publish(bad)
    peer.spin_until(lambda: errors, 10, "the refusal", [ctrl])
    assert "position_negative.deadband.x: deadband 0.001" in errors[0], errors
    assert values()[1][2] == 200.0  # nothing applied


def test_a_controller_servo_ci_wall_stops_a_push_one_way_only(start_node, peer):
    """dvrk-controller on dvrk-sim (lockstep): a servo_ci whose z is 2 kN/m on the negative
    side and 0 on the positive makes a floor under the tip; the arm's measured_cp against
    the push applied at its tip (sim/applied_wrench)."""
    sim = start_node("dvrk-sim", robot="mtm", mode="lockstep", start_enabled=True)
    ctrl = start_node("dvrk-controller", robot="mtm", use_sim_time=True)
    tips, orientation = [], []

    def tip(m):
        p = m.pose.position
        tips.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, p.x, p.y, p.z))
        orientation[:] = [m.pose.orientation]

    peer.node.create_subscription(PoseStamped, "/MTMR/measured_cp", tip, QOS)
    pub = peer.node.create_publisher(CartesianImpedance, "/MTMR/controller/servo_ci", QOS)
    push = peer.node.create_publisher(WrenchStamped, "/MTMR/sim/applied_wrench", QOS)
    peer.spin_until(lambda: pub.get_subscription_count() and tips, 60, "the pair", [sim, ctrl])

    def until(t):
        peer.spin_until(lambda: tips[-1][0] >= t, 60 + 10 * t, f"simulated {t} s", [sim, ctrl])

    def pushing(fz, seconds, from_motion=False):
        """The tip's z [m] from where it rested, `seconds` of simulated time on from the push
        (from_motion: from when the tip starts to move: this peer's latest pose lags the
        lockstep pair, by 0.2 s in a loaded CI run, so its stamp is not when the push lands)."""
        msg = WrenchStamped()
        msg.wrench.force.z = fz
        push.publish(msg)
        t0, z0 = tips[-1][0], tips[-1][3]
        if from_motion:
            peer.spin_until(lambda: abs(tips[-1][3] - z0) > 1e-4, 60, "the tip moving", [sim, ctrl])
            t0 = next(t for t, _x, _y, z in tips if t >= t0 and abs(z - z0) > 1e-4)
        until(t0 + seconds)
        return [(t - t0, z - z0) for t, _x, _y, z in tips if t >= t0]

    until(0.5)
    T0 = np.eye(4)
    T0[:3, 3] = tips[-1][1:]
    msg = servo_ci(T0, k=(200.0, 200.0, 0.0), k_neg=(200.0, 200.0, 2000.0),
                   d=(10.0, 10.0, 10.0))  # fmt: skip
    msg.torque_orientation = orientation[0]  # the wrist held softly where it is
    for side in ("positive", "negative"):
        gains = getattr(msg, f"orientation_{side}")
        gains.p.x = gains.p.y = gains.p.z = -0.2
        gains.d.x = gains.d.y = gains.d.z = -0.01
    pub.publish(msg)
    until(tips[-1][0] + 0.5)
    down = pushing(-2.0, 1.5)  # into the wall: 2 N on 2 kN/m
    dz = down[-1][1]
    assert -1.3e-3 < dz < -0.7e-3, f"{dz * 1e3:.2f} mm into the wall"
    up = pushing(2.0, 0.8, from_motion=True)  # away from it: nothing holds the tip
    assert up[-1][1] > 0.03, f"{up[-1][1] * 1e3:.1f} mm in 0.8 s along +z"
    pushing(0.0, 0.1)
    assert sim.running() and ctrl.running()


def test_dvrk_pedal_publishes_the_consoles_pedals(peer, ros_domain):
    presses: dict[str, list] = {"joy": [], "bool": []}
    peer.node.create_subscription(
        Joy, "/footpedals/clutch", lambda m: presses["joy"].append(list(m.buttons)), QOS
    )
    peer.node.create_subscription(
        Bool, "/console/clutch", lambda m: presses["bool"].append(m.data), QOS
    )
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    # (--wait: discovery on a loaded machine can take longer than the default)
    tap = subprocess.Popen(
        [*console_script("dvrk-pedal"), "clutch", "tap", "--wait", "30"], env=env
    )
    peer.spin_until(lambda: tap.poll() is not None, 30, "dvrk-pedal clutch tap")
    assert tap.returncode == 0
    peer.spin_until(lambda: len(presses["joy"]) >= 2, 5, "press and release")
    assert presses == {"joy": [[1], [0]], "bool": [True, False]}
    bad = subprocess.run(
        [*console_script("dvrk-pedal"), "brake", "press"], env=env, capture_output=True, text=True
    )
    assert bad.returncode == 2 and "pedal 'brake' unknown" in bad.stderr, bad.stderr
    # --serve holds every pedal's topic up (a dVRK script's connection check).
    serve = subprocess.Popen(
        [*console_script("dvrk-pedal"), "--serve"], env=env, start_new_session=True
    )
    try:
        subs = {
            n: peer.node.create_subscription(Joy, f"/footpedals/{n}", lambda _m: None, QOS)
            for n in ("clutch", "coag", "operatorpresent")
        }
        peer.spin_until(
            lambda: all(s.get_publisher_count() for s in subs.values()), 30, "--serve's pedals"
        )
    finally:
        os.killpg(serve.pid, signal.SIGINT)
        assert serve.wait(20) == 0
