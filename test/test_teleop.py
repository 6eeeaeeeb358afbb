"""Teleoperation over real DDS: two realtime simulators (/MTMR, /PSM1) and dvrk-teleop as
separate processes. Measured: what each simulator reports of its own arm.

Tolerances hold on a loaded 2-core machine: positions are compared once settled, rates are
not asserted."""

from __future__ import annotations

import time

import numpy as np
from ros_testing import said

from dvrk_impedance.ros import conversions as cv
from dvrk_impedance.teleop import DVRK_REGISTRATION

R_REG = np.array(DVRK_REGISTRATION)
SCALE = 0.2
SIM = {"mode": "realtime", "state_rate": 200.0}


class Rig:
    """The test's view of both arms and the teleop: latest messages, commands, histories."""

    def __init__(self, peer, procs):
        from crtk_msgs.msg import OperatingState, StringStamped
        from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64, String

        self.peer, self.procs = peer, procs
        node = peer.node
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.last: dict[str, object] = {}
        self.history: dict[str, list] = {}
        self.errors: list[str] = []

        def keep(topic, msg_type, qos=10):
            def store(msg):
                self.last[topic] = msg
                self.history.setdefault(topic, []).append((time.monotonic(), msg))

            node.create_subscription(msg_type, topic, store, qos)

        for arm in ("MTMR", "PSM1"):
            keep(f"/{arm}/measured_cp", PoseStamped)
            keep(f"/{arm}/measured_cv", TwistStamped)
            keep(f"/{arm}/operating_state", OperatingState, latched)
        keep("/PSM1/spatial/measured_cf", WrenchStamped)
        keep("/PSM1/jaw/measured_js", JointState)
        keep("/MTMR/spatial/servo_cf", WrenchStamped)
        keep("/PSM1/servo_cp", PoseStamped)
        keep("/MTMR_PSM1/current_state", String, latched)
        node.create_subscription(
            String, "/MTMR_PSM1/error", lambda m: self.errors.append(m.data), 10
        )
        self.state_cmd = {
            a: node.create_publisher(StringStamped, f"/{a}/state_command", 10)
            for a in ("MTMR", "PSM1")
        }
        self.operator = node.create_publisher(Bool, "/console/operator_present", 10)
        self.clutch = node.create_publisher(Bool, "/console/clutch", 10)
        self.mtm_servo_cp = node.create_publisher(PoseStamped, "/MTMR/servo_cp", 10)
        self.psm_servo_cp = node.create_publisher(PoseStamped, "/PSM1/servo_cp", 10)
        self.push = node.create_publisher(WrenchStamped, "/MTMR/sim/applied_wrench", 10)
        self.fake_cf = node.create_publisher(WrenchStamped, "/PSM1/spatial/measured_cf", 10)
        self.gripper = node.create_publisher(Float64, "/MTMR/sim/gripper", 10)
        self._Float64 = Float64
        self._Bool, self._StringStamped = Bool, StringStamped
        self._PoseStamped, self._WrenchStamped = PoseStamped, WrenchStamped

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.peer.executor.spin_once(timeout_sec=0.005)

    def until(self, condition, timeout: float, what: str) -> None:
        self.peer.spin_until(condition, timeout, what, self.procs)

    def teleop_state(self) -> str:
        msg = self.last.get("/MTMR_PSM1/current_state")
        return msg.data if msg else ""

    def tip(self, arm: str) -> np.ndarray:
        return cv.pose_matrix(self.last[f"/{arm}/measured_cp"].pose)

    def home_both(self) -> None:
        """Home both arms: `home` to an idle, unhomed arm once its state_command subscription
        has matched, again every second until it says busy (the simulator's side of a new
        match can take a few seconds to accept what this side sends)."""
        arms = ("MTMR", "PSM1")
        deadline = time.monotonic() + 45.0

        def states():
            return [self.last.get(f"/{a}/operating_state") for a in arms]

        def homed() -> bool:
            return all(s is not None and s.is_homed and not s.is_busy for s in states())

        while not homed():
            if time.monotonic() > deadline:
                raise AssertionError(f"arms not homed: {states()}{said(self.procs)}")
            for arm, state in zip(arms, states(), strict=True):
                command = self.state_cmd[arm]
                idle = state is not None and not state.is_homed and not state.is_busy
                if idle and command.get_subscription_count() > 0:
                    command.publish(self._StringStamped(string="home"))
            resend = time.monotonic() + 1.0
            while time.monotonic() < resend and not homed():
                self.spin(0.02)

    def pedals(self, *, operator: bool, clutch: bool = False) -> None:
        self.operator.publish(self._Bool(data=operator))
        self.clutch.publish(self._Bool(data=clutch))

    def servo_mtm(self, T: np.ndarray) -> None:
        msg = self._PoseStamped()
        msg.header.frame_id = "MTMR_base"
        cv.fill_pose(msg.pose, T)
        self.mtm_servo_cp.publish(msg)

    def line(self, start: np.ndarray, delta, seconds: float, rate: float = 100.0) -> None:
        """Drive the MTM by servo_cp from `start` along delta (3,) [m], smoothly."""
        n = int(seconds * rate)
        for k in range(1, n + 1):
            s = k / n
            T = start.copy()
            T[:3, 3] = start[:3, 3] + np.asarray(delta) * (3 * s**2 - 2 * s**3)
            self.servo_mtm(T)
            self.spin(1.0 / rate)

    def reaches(self, arm: str, goal: np.ndarray, tol: float, timeout: float = 10.0) -> np.ndarray:
        """Wait (up to timeout, however loaded the machine) until the tip is within tol [m] of
        goal and settled there; its position. Fails naming the distance left."""
        deadline = time.monotonic() + timeout
        while True:
            p = self.settled(arm)
            if np.linalg.norm(p - goal) < tol:
                return p
            state = self.teleop_state()
            assert time.monotonic() < deadline, (
                f"{arm} settled {np.linalg.norm(p - goal) * 1e3:.2f} mm from where the teleop "
                f"should take it (teleop {state}; its errors: {self.errors})"
            )

    def settled(self, arm: str, seconds: float = 0.3, band: float = 1e-4) -> np.ndarray:
        """Wait until the tip stays within band [m] for `seconds` of the simulator's time (its
        stamps: a loaded simulator runs slower than the wall clock, and a stall of it is no
        rest); its position."""
        deadline = time.monotonic() + 20.0
        while True:
            self.spin(0.1)
            history = [
                (cv.stamp_ns(m.header.stamp) * 1e-9, cv.pose_matrix(m.pose)[:3, 3])
                for _, m in self.history.get(f"/{arm}/measured_cp", [])[-400:]
            ]
            if history and history[0][0] <= history[-1][0] - seconds:
                recent = np.array([p for t, p in history if t >= history[-1][0] - seconds])
                if np.ptp(recent, axis=0).max() < band:
                    return recent[-1]
            assert time.monotonic() < deadline, f"{arm} did not settle{said(self.procs)}"


def start_rig(
    start_node, peer, *, scene: str = "", state_rate: float = 200.0, mtm_robot="mtm",
    realtime_priority: int = 0, **teleop
):  # fmt: skip
    """Both simulators and dvrk-teleop; mtm_robot the MTM's description (a path: as /MTMR);
    realtime_priority: the three nodes' (SCHED_FIFO)."""
    sim = dict(SIM, state_rate=state_rate, realtime_priority=realtime_priority)
    teleop["realtime_priority"] = realtime_priority
    mtm = start_node("dvrk-sim", robot=str(mtm_robot), arm="MTMR", **sim)
    psm = start_node("dvrk-sim", robot="psm", **sim, **({"scene": scene} if scene else {}))
    # Stalls of 0.5 s and more were seen on a loaded 2-core machine: a stall past the stale
    # timeout stops following and re-anchors it, and the PSM then lags by what the MTM moved
    # meanwhile (0.54 mm once in a full run). 3 s keeps that apart from the lost-stream check.
    tele = start_node("dvrk-teleop", stale_timeout=3.0, **teleop)
    return Rig(peer, [mtm, psm, tele]), (mtm, psm, tele)


# Realtime, yet not judged on the wall clock: positions once settled, states, and a stale
# timeout of 3 s asked for within 5 s; it runs beside the other worker's tests (stalls of a
# loaded machine are what stale_timeout's 3 s keeps apart from a lost stream, above).
def test_teleop_waits_follows_at_scale_clutch_freezes_stale_stops(start_node, peer):
    rig, (mtm, psm, tele) = start_rig(start_node, peer, force_feedback=False)
    # Both arms start DISABLED: the teleop waits and says why.
    rig.until(lambda: "is DISABLED" in rig.teleop_state(), 30.0, "the teleop waiting")
    assert rig.teleop_state().startswith("WAITING")
    rig.home_both()
    # Aligned by the teleop's own move_cp on the MTM's wrist, then ready.
    rig.until(lambda: rig.teleop_state().startswith("READY"), 30.0, "the teleop ready")
    rig.pedals(operator=True)
    rig.until(lambda: rig.teleop_state() == "FOLLOWING", 10.0, "the teleop following")
    m0, p0 = rig.settled("MTMR"), rig.settled("PSM1")
    start = rig.tip("MTMR")
    delta = 0.05 * np.array([1.0, -1.0, -0.9]) / np.linalg.norm([1.0, -1.0, -0.9])  # 5 cm
    rig.line(start, delta, 1.5)
    m1 = rig.settled("MTMR")
    expected = SCALE * R_REG @ (m1 - m0)
    assert np.linalg.norm(m1 - m0) > 0.045
    p1 = rig.reaches("PSM1", p0 + expected, 5e-4)
    error = np.linalg.norm((p1 - p0) - expected)
    print(
        f"PSM displacement {(p1 - p0) * 1e3} mm, expected {expected * 1e3} mm, "
        f"error {error * 1e3:.3f} mm"
    )
    assert error < 5e-4

    # The MTM's gripper closes the PSM's jaw, one to one within the jaw's limits (what the PSM
    # simulator measures of its jaw joint).
    for angle in (0.5, 0.2):
        rig.gripper.publish(rig._Float64(data=angle))

        def jaw_at(angle=angle):
            msg = rig.last.get("/PSM1/jaw/measured_js")
            return msg is not None and abs(msg.position[0] - angle) < 0.01

        rig.until(jaw_at, 10.0, f"the PSM jaw at {angle} rad")

    # Clutch: the MTM moves, the PSM stays; released, it follows again from there.
    rig.pedals(operator=True, clutch=True)
    rig.until(lambda: rig.teleop_state() == "CLUTCHED", 5.0, "clutched")
    start = rig.tip("MTMR")
    rig.line(start, [0.0, 0.0, 0.03], 0.8)
    m2, p2 = rig.settled("MTMR"), rig.settled("PSM1")
    assert np.linalg.norm(m2 - m1) > 0.025
    assert np.linalg.norm(p2 - p1) < 5e-4  # it would have moved 6 mm
    rig.pedals(operator=True, clutch=False)
    rig.until(lambda: rig.teleop_state() == "FOLLOWING", 5.0, "following after the clutch")
    rig.line(rig.tip("MTMR"), [0.0, 0.02, 0.0], 0.8)
    m3 = rig.settled("MTMR")
    rig.reaches("PSM1", p2 + SCALE * R_REG @ (m3 - m2), 5e-4)

    # The stock CRTK client (master measured_cp -> puppet servo_cp at 500 Hz) drives the PSM
    # too, once the teleop lets go.
    rig.pedals(operator=False)
    rig.until(lambda: rig.teleop_state().startswith("READY"), 5.0, "the operator gone")
    stock_client(rig, seconds=2.0)

    # A non-finite PSM contact wrench is dropped and reported (never fed back).
    bad = rig._WrenchStamped()
    bad.wrench.force.z = float("inf")
    for _ in range(10):  # among the simulator's 200 Hz samples (keep-last 10 queues)
        rig.fake_cf.publish(bad)
        rig.spin(0.02)
    rig.until(lambda: any("feedback dropped" in e for e in rig.errors), 5.0, "the drop")
    assert "inf" in next(e for e in rig.errors if "feedback dropped" in e)

    # A lost MTM stream stops the PSM, and the teleop says so.
    rig.pedals(operator=True)
    rig.until(lambda: rig.teleop_state() == "FOLLOWING", 10.0, "following again")
    assert mtm.stop() == 0
    rig.procs.remove(mtm)
    rig.until(lambda: rig.teleop_state().startswith("STALE"), 5.0, "the stale state")
    rig.until(lambda: any("MTMR measured_cp stale" in e for e in rig.errors), 5.0, "the error")
    held = rig.settled("PSM1")
    rig.spin(0.5)
    assert np.linalg.norm(rig.tip("PSM1")[:3, 3] - held) < 1e-4


def stock_client(rig: Rig, seconds: float) -> None:
    """What the CRTK teleoperation examples do, with only rclpy and the message packages: at
    500 Hz, the master's measured_cp increment, scaled and registered, onto the puppet's
    servo_cp (orientation kept). The master is moved meanwhile by servo_cp."""
    from geometry_msgs.msg import PoseStamped

    master0, puppet0 = rig.tip("MTMR"), rig.tip("PSM1")
    p_m0, p_p0 = rig.settled("MTMR"), rig.settled("PSM1")
    out = PoseStamped()
    out.header.frame_id = "PSM1_base"
    delta = np.array([-0.02, 0.02, 0.0])
    t0 = time.monotonic()
    last_master_cmd = 0.0
    # The client runs on until the master is still (a loaded machine lags it): the puppet's
    # last goal is then the master's final pose.
    settled_since = None
    while (
        (now := time.monotonic()) - t0 < seconds
        or settled_since is None
        or (now - settled_since < 0.3)
    ):
        assert now - t0 < seconds + 15.0, "the master never came to rest"
        s = min(1.0, (now - t0) / (0.6 * seconds))
        if now - last_master_cmd > 0.01:  # the hand on the master
            T = master0.copy()
            T[:3, 3] += delta * (3 * s**2 - 2 * s**3)
            rig.servo_mtm(T)
            last_master_cmd = now
        m = rig.last["/MTMR/measured_cp"].pose.position
        v = rig.last["/MTMR/measured_cv"].twist.linear
        moving = np.linalg.norm([v.x, v.y, v.z]) > 1e-4
        settled_since = None if moving or s < 1.0 else (settled_since or now)
        goal = puppet0.copy()
        goal[:3, 3] += SCALE * R_REG @ (np.array([m.x, m.y, m.z]) - master0[:3, 3])
        cv.fill_pose(out.pose, goal)
        rig.psm_servo_cp.publish(out)
        rig.spin(0.002)
    p_m1 = rig.settled("MTMR")
    # The master's own servo_cp ends a few mm short under gravity: the claim is the puppet's.
    assert np.linalg.norm(p_m1 - p_m0) > 0.8 * np.linalg.norm(delta)
    rig.reaches("PSM1", p_p0 + SCALE * R_REG @ (p_m1 - p_m0), 1e-3)


def test_bad_delay_and_damping_bound_are_refused_at_start_naming_them(ros_domain):
    import os
    import subprocess

    from ros_testing import console_script

    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain)}
    for assignment, reason in (
        ("delay:=-0.1", "delay: expected >= 0 s, got -0.1"),
        ("delay:=2.5", "delay: expected <= 2 s (upper bound), got 2.5"),
        ("delay:=.nan", "delay: expected a finite number, got nan"),
        ("passivity_max_damping:=-1.0", "passivity_max_damping: expected >= 0 N s/m"),
        # The contact damper beyond the damping bound (100 N s/m by default).
        ("passivity_contact_damping:=150.0", "passivity_contact_damping must be in [0, "),
    ):
        out = subprocess.run(
            [*console_script("dvrk-teleop"), "--ros-args", "-p", assignment],
            capture_output=True, text=True, timeout=60, env=env,
        )  # fmt: skip
        assert out.returncode == 2 and reason in out.stderr, (assignment, out.stderr[-2000:])
        assert "Traceback" not in out.stderr
