"""The arm's own controller (sim_bridge.arm) on the World, no ROS: the state machine, the
refusals, the servo loops and the moves, checked against the simulator's measurements."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dvrk_impedance.model.robot import load
from sim_bridge.arm import HOME_SETTLE, HOME_SPEED, HOME_TOLERANCE, Arm, Mode, Refused, State
from sim_bridge.motion import Unreachable, inverse_kinematics
from sim_bridge.world import World


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


@pytest.fixture
def rig(mtm):
    world = World(mtm)
    return world, Arm(mtm.copy(), control_period=world.control_period)


def run(world, arm, steps: int) -> np.ndarray:
    """Step the arm's torques; returns the measured q (steps, n)."""
    Q = []
    for _ in range(steps):
        q, v, _ = world.measured_js()
        world.set_effort(arm.update(q, v))
        world.step()
        Q.append(world.measured_js()[0])
    return np.array(Q)


def test_starts_disabled_refuses_then_enables_and_homes(rig, mtm):
    world, arm = rig
    assert arm.state is State.DISABLED and not arm.is_homed
    for send in (
        lambda: arm.servo_jp(mtm.home),
        lambda: arm.servo_jf(np.zeros(7)),
        lambda: arm.move_jp(mtm.home),
    ):
        with pytest.raises(Refused, match="DISABLED"):
            send()
    arm.state_command("enable")
    with pytest.raises(Refused, match="not homed"):
        arm.servo_jp(mtm.home)
    arm.servo_jf(np.zeros(7))  # effort needs no homing
    with pytest.raises(Refused, match="unknown"):
        arm.state_command("jump")
    assert ("state", None) in arm.outbox  # even a refused command answers with the state


def test_home_then_move_jp_reaches_goal_on_time(rig, mtm):
    world, arm = rig
    world.data.qpos[world._qadr[0]] = 0.2  # not at home
    arm.state_command("home")
    assert arm.is_busy and arm.state is State.ENABLED
    steps = int(np.ceil(arm.move.duration / world.control_period)) + 1
    run(world, arm, steps)
    # Homed means at home: past the move's time it holds home until every joint is close.
    settle, q_end = 0, world.measured_js()[0]
    while arm.is_busy and settle < HOME_SETTLE / world.control_period:
        q_end = run(world, arm, 1)[-1]
        settle += 1
    assert arm.is_homed and not arm.is_busy, f"still busy after {settle} settling steps"
    assert np.abs(q_end - mtm.home).max() <= HOME_TOLERANCE
    assert np.abs(world.measured_js()[1]).max() <= HOME_SPEED  # at rest, not passing through
    # Homed stays home: held, the arm swings no further out (a controller takes over here).
    Q = run(world, arm, round(0.5 / world.control_period))
    assert np.abs(Q - mtm.home).max() <= HOME_TOLERANCE
    goal = mtm.home + [0.3, 0.2, -0.2, 0.0, 0.0, 0.0, 0.0]
    arm.outbox.clear()
    arm.move_jp(goal)
    duration = arm.move.duration
    # Closed form of the profile: distance / V + 1.5 V / A, A = 2 rad/s^2 and V = 1 rad/s
    # or, for a short move, the peak speed that fits: sqrt(distance A / 1.5).
    peak = min(1.0, np.sqrt(0.3 * 2.0 / 1.5))
    assert duration == pytest.approx(0.3 / peak + 1.5 * peak / 2.0)
    with pytest.raises(Refused, match="a move is running"):
        arm.move_jp(mtm.home)
    Q = run(world, arm, round(duration / world.control_period) + 1)
    assert ("goal_reached", True) in arm.outbox and not arm.is_busy
    assert np.abs(Q[-1] - goal).max() < 5e-3  # the PID a few mrad behind at the end


def test_home_held_off_by_a_push_faults_not_homed_saying_how_far(rig, mtm):
    world, arm = rig
    world.data.qpos[world._qadr[0]] = 0.2  # not at home
    # A torque at the tip: the wrist's soft dVRK gains give way ~0.065 rad (0.3 faults).
    world.set_applied_wrench(world.check_wrench([0.0, 0.0, 0.0, 0.01, 0.01, 0.01]))
    arm.state_command("home")
    run(world, arm, int(np.ceil((arm.move.duration + HOME_SETTLE) / world.control_period)) + 2)
    assert arm.state is State.FAULT and not arm.is_homed and not arm.is_busy  # as the dVRK
    errors = [text for kind, text in arm.outbox if kind == "error"]
    assert errors and "unable to reach home position" in errors[-1], arm.outbox
    off = float(errors[-1].split("still ")[1].split(" ")[0])
    assert off > HOME_TOLERANCE
    assert np.abs(world.measured_js()[0] - mtm.home).max() == pytest.approx(off, abs=2e-3)


def test_servo_cp_holds_pose_and_unreachable_is_refused(rig, mtm):
    world, arm = rig
    arm.state_command("home")
    run(world, arm, 10)
    T = world.measured_cp()
    T[:3, 3] += [0.02, -0.01, 0.015]
    T[:3, :3] = T[:3, :3] @ pin.rpy.rpyToMatrix(0.1, 0.0, -0.1)
    arm.servo_cp(T)
    run(world, arm, 1500)
    M = world.measured_cp()
    assert np.linalg.norm(M[:3, 3] - T[:3, 3]) < 1e-3
    assert np.degrees(np.linalg.norm(pin.log3(M[:3, :3].T @ T[:3, :3]))) < 1.0
    far = T.copy()
    far[0, 3] += 5.0
    with pytest.raises(Refused, match="unreachable"):
        arm.servo_cp(far)
    with pytest.raises(Unreachable):
        inverse_kinematics(mtm, far, mtm.home)


def test_servo_cf_exerts_the_wrench_at_the_tip(rig, mtm):
    """servo_cf w (spatial or body axes) over the arm's gravity compensation: MuJoCo pushing
    -w at the tip (its own lever, its own tip axes) is balanced, the arm stays at rest; the
    same push with no command sets it moving."""
    world, arm = rig
    arm.state_command("enable")
    arm.use_gravity_compensation = True
    w = np.array([1.0, -2.0, 0.5, 0.01, 0.0, -0.02])

    def speed_after_push(command, body, push_in_tip_axes):
        world.reset()
        R = world.measured_cp()[:3, :3]  # MuJoCo's tip site
        push = -w if not push_in_tip_axes else -np.concatenate((R @ w[:3], R @ w[3:]))
        arm.servo_cf(command, body=body)
        world.set_applied_wrench(push)
        run(world, arm, 20)
        return np.abs(world.measured_js()[1]).max()

    for body in (False, True):
        balanced = speed_after_push(w, body, body)
        free = speed_after_push(np.zeros(6), body, body)
        assert free > 1e-2, free  # the push alone moves the arm
        assert balanced < 1e-3 * free, (body, balanced, free)


def test_disable_brakes_and_tracking_error_faults(rig, mtm):
    world, arm = rig
    arm.state_command("home")
    run(world, arm, 10)
    arm.free()
    world.set_applied_wrench([2.0, 0, 0, 0, 0, 0])
    run(world, arm, 100)  # pushed while free: it moves
    assert np.abs(world.measured_js()[1]).max() > 1e-3
    arm.state_command("disable")
    Q = run(world, arm, 600)
    assert arm.mode is Mode.BRAKE
    assert np.abs(Q[-100:] - Q[-1]).max() < 1e-4 and np.abs(world.measured_js()[1]).max() < 1e-2
    world.set_applied_wrench(np.zeros(6))
    arm.state_command("enable")
    arm.state_command("home")
    run(world, arm, int(arm.move.duration * 1000) + 5)
    arm.outbox.clear()
    world.set_applied_wrench([0, 0, -60.0, 0, 0, 0])  # far beyond what the PID holds
    run(world, arm, 1000)
    assert arm.state is State.FAULT
    assert any(kind == "error" and "FAULT" in text for kind, text in arm.outbox)
    with pytest.raises(Refused, match="FAULT"):
        arm.servo_jf(np.zeros(7))
    arm.state_command("enable")
    assert arm.state is State.ENABLED


def test_servo_jp_sine_at_200_hz_tracks_within_one_degree(rig, mtm):
    """The stock CRTK example without the middleware: +-10 deg on joints 1 and 2, one period
    over 10 s, commands at 200 Hz; the measured joints against the latest command."""
    world, arm = rig
    arm.state_command("home")
    run(world, arm, 10)
    q0, errors = world.measured_js()[0], []
    for k in range(10_000):
        if k % 5 == 0:  # 200 Hz
            q_cmd = q0.copy()
            q_cmd[:2] += np.radians(10.0) * np.sin(2 * np.pi * k * world.control_period / 10.0)
            arm.servo_jp(q_cmd)
        q, v, _ = world.measured_js()
        world.set_effort(arm.update(q, v))
        world.step()
        errors.append(world.measured_js()[0][:2] - q_cmd[:2])
    rms = np.degrees(np.sqrt(np.mean(np.square(errors), axis=0)))
    assert np.all(rms < 1.0) and np.all(rms > 0.01), rms


def test_psm_jaw_servo_jp_closes_the_jaw_and_cartesian_commands_keep_it():
    psm = load("psm")
    world = World(psm)
    arm = Arm(psm.copy(), control_period=world.control_period, start_enabled=True)
    arm.use_gravity_compensation = True
    jaw = psm.joint_names.index("jaw")
    arm.hold()
    run(world, arm, 200)
    arm.jaw_servo_jp(0.6)
    run(world, arm, 1000)
    assert world.measured_js()[0][jaw] == pytest.approx(0.6, abs=0.01)  # the world's jaw
    T = world.measured_cp()
    T[:3, 3] += [0.0, 0.0, -0.01]
    arm.servo_cp(T)  # the tip moves, the jaw stays
    Q = run(world, arm, 1000)
    assert np.linalg.norm(world.measured_cp()[:3, 3] - T[:3, 3]) < 1e-3
    assert np.abs(Q[:, jaw] - 0.6).max() < 0.02
    lo, hi = psm.joint_limits[jaw]
    for bad in (hi + 0.1, float("nan")):
        with pytest.raises(Refused, match="jaw/servo_jp refused"):
            arm.jaw_servo_jp(bad)
    q = world.measured_js()[0].copy()
    q[jaw] = 0.4  # (a step within the tracking limit)
    arm.servo_jp(q)  # a whole-arm joint command replaces the jaw's goal
    run(world, arm, 1000)
    assert world.measured_js()[0][jaw] == pytest.approx(0.4, abs=0.01)
    with pytest.raises(Refused, match="no joint named 'jaw'"):
        Arm(load("mtm"), control_period=world.control_period, start_enabled=True).jaw_servo_jp(0.1)
