"""The dVRK API's semantics in the simulated arm's core (sim_bridge.arm on the World, no ROS):
relative moves, the trajectory ratio, servo_ci's half-space impedance, the PSM's jaw device,
and the controller's seed law set from a servo_ci. Physical claims use independent
quantities: the push the world applies against the deflection it measures, the joints
measured against the relative amount sent, a move's time against the profile's closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_crtk_arm import run  # step the arm's own torques, the measured joints

from dvrk_impedance.control.core import Controller
from dvrk_impedance.model.robot import load
from dvrk_impedance.servo_ci import ImpedanceGoal, seed_law
from sim_bridge.arm import Arm, Refused, State
from sim_bridge.parameters import apply_dynamic
from sim_bridge.world import World

MOVE_VELOCITY, MOVE_ACCELERATION = 1.0, 2.0  # [rad/s, rad/s^2] the Arm's defaults


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


@pytest.fixture(scope="module")
def psm():
    return load("psm")


def rig(robot, **kw):
    world = World(robot)
    return world, Arm(robot.copy(), control_period=world.control_period, **kw)


def run_until_reached(world, arm, limit: float = 10.0) -> float:
    """Step until the arm says goal_reached; simulated seconds it took."""
    arm.outbox.clear()
    for k in range(round(limit / world.control_period)):
        run(world, arm, 1)
        if ("goal_reached", True) in arm.outbox:
            return (k + 1) * world.control_period
    raise AssertionError(f"no goal_reached within {limit} s")


def planned_duration(distance: float, ratio: float = 1.0) -> float:
    """The rest-to-rest profile's closed form (smoothstep ramps, peak acceleration 1.5 V/T_b)
    at the ratio's fraction of the velocity and acceleration limits."""
    V, A = MOVE_VELOCITY * ratio, MOVE_ACCELERATION * ratio
    V = min(V, math.sqrt(distance * A / 1.5))
    return distance / V + 1.5 * V / A


def impedance(T, *, k=(0.0, 0.0, 0.0), k_neg=None, d=(0.0, 0.0, 0.0)) -> ImpedanceGoal:
    """A servo_ci about the tip pose T in base axes: restoring stiffness k [N/m] per axis
    (k_neg on the negative side, else k), damping d [N s/m]; the dVRK writes both negative."""
    g = np.zeros((2, 4, 3))
    g[1, 0], g[0, 0] = -np.array(k), -np.array(k if k_neg is None else k_neg)
    g[:, 1] = -np.array(d)
    return ImpedanceGoal(np.eye(3), T[:3, 3], T[:3, :3], g, np.zeros((2, 4, 3)))


def homed_mtm(mtm):
    world, arm = rig(mtm, start_enabled=True)
    arm.hold()
    run(world, arm, 300)
    return world, arm


def test_servo_ci_200_n_per_m_along_z_deflects_10_mm_under_2_n_and_x_is_free(mtm):
    world, arm = homed_mtm(mtm)
    T0 = world.measured_cp().copy()
    arm.servo_ci(impedance(T0, k=(0.0, 0.0, 200.0), d=(0.0, 0.0, 5.0)))
    run(world, arm, 300)
    assert np.linalg.norm(world.measured_cp()[:3, 3] - T0[:3, 3]) < 1e-4  # gravity held
    world.set_applied_wrench(np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]))
    run(world, arm, 2500)
    dz = world.measured_cp()[2, 3] - T0[2, 3]
    assert dz == pytest.approx(2.0 / 200.0, abs=0.3e-3), f"deflection {dz * 1e3:.2f} mm"
    # Along x nothing holds the tip: the same 2 N moves it far past a spring's 10 mm.
    world.set_applied_wrench(np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    x0 = world.measured_cp()[0, 3]
    run(world, arm, 300)
    assert world.measured_cp()[0, 3] - x0 > 0.03


def test_a_half_space_wall_stops_motion_on_one_side_only(mtm):
    world, arm = homed_mtm(mtm)
    T0 = world.measured_cp().copy()
    # Below the plane z = z0 a 2000 N/m wall, above it nothing.
    arm.servo_ci(impedance(T0, k=(0.0, 0.0, 0.0), k_neg=(0.0, 0.0, 2000.0), d=(0, 0, 10.0)))
    world.set_applied_wrench(np.array([0.0, 0.0, -2.0, 0.0, 0.0, 0.0]))
    run(world, arm, 1500)
    dz = world.measured_cp()[2, 3] - T0[2, 3]
    assert -1.3e-3 < dz < -0.7e-3, f"pushed into the wall: {dz * 1e3:.2f} mm (2 N / 2 kN/m)"
    world.set_applied_wrench(np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]))
    run(world, arm, 300)
    assert world.measured_cp()[2, 3] - T0[2, 3] > 0.02  # away from it: free


def test_servo_ci_gains_are_refused_naming_the_field():
    T = np.eye(4)
    with pytest.raises(ValueError, match=r"position_positive\.p\.z: 200 N/m is a positive"):
        impedance(T, k=(0.0, 0.0, -200.0), k_neg=(0.0, 0.0, 0.0))
    g = np.zeros((2, 4, 3))
    g[0, 1, 1] = np.nan
    with pytest.raises(ValueError, match=r"position_negative\.d\.y: nan is not finite"):
        ImpedanceGoal(np.eye(3), np.zeros(3), np.eye(3), g, np.zeros((2, 4, 3)))
    with pytest.raises(ValueError, match=r"orientation_positive\.d\.x: 1 N m s/rad"):
        g = np.zeros((2, 4, 3))
        g[1, 1, 0] = 1.0
        ImpedanceGoal(np.eye(3), np.zeros(3), np.eye(3), np.zeros((2, 4, 3)), g)


def test_move_jr_and_servo_jr_go_by_the_relative_amount_and_refuse_past_the_limits(mtm):
    world, arm = homed_mtm(mtm)
    q0 = arm.setpoint_js()[0]
    dq = np.array([0.2, -0.1, 0.15, 0.0, 0.0, 0.0, 0.0])
    arm.move_jr(dq)
    took = run_until_reached(world, arm)
    assert took == pytest.approx(planned_duration(0.2), abs=2e-3)
    run(world, arm, 1500)
    np.testing.assert_allclose(world.measured_js()[0][:3], (q0 + dq)[:3], atol=0.01)
    arm.servo_jr(-dq)  # back by the same amount, from the setpoint
    np.testing.assert_allclose(arm.setpoint_js()[0], q0, atol=1e-12)
    lo, hi = mtm.joint_limits[0]
    arm.outbox.clear()
    before = arm.setpoint_js()[0]
    for send in (arm.move_jr, arm.servo_jr):
        with pytest.raises(Refused, match=r"outer_yaw = .* outside"):
            send(np.array([hi - lo, 0, 0, 0, 0, 0, 0]))
    np.testing.assert_array_equal(arm.setpoint_js()[0], before)  # nothing applied


def test_a_ratio_of_one_half_makes_move_jp_take_longer_as_the_profile_says(mtm):
    world, arm = homed_mtm(mtm)
    q0 = arm.setpoint_js()[0]
    goal = q0 + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    arm.move_jp(goal)
    full = run_until_reached(world, arm)
    arm.trajectory_j_set_ratio(0.5)
    assert ("ratio", 0.5) in arm.outbox
    arm.move_jp(q0)
    half = run_until_reached(world, arm)
    assert full == pytest.approx(planned_duration(0.6), abs=2e-3)
    assert half == pytest.approx(planned_duration(0.6, 0.5), abs=2e-3)
    assert half > 1.4 * full  # a short move: sqrt(2) longer (a long one: 2x the cruise)
    for bad in (0.0, 1.5, -0.2, float("nan")):
        with pytest.raises(Refused, match=r"trajectory_j/set_ratio refused: data .* \(0, 1\]"):
            arm.trajectory_j_set_ratio(bad)
    assert arm.ratio == 0.5  # nothing applied
    # The parameters set the two ratios apart: trajectory_j/ratio says 0, as the dVRK's.
    arm.outbox.clear()
    apply_dynamic(arm, {"move_velocity_ratio": 0.25})
    assert arm.outbox == [("ratio", 0.0)]


def test_psm_jaw_moves_closes_takes_an_effort_and_is_refused_without_a_tool(psm):
    world, arm = rig(psm, start_enabled=True)
    k = psm.joint_names.index("jaw")
    arm.hold()
    run(world, arm, 200)
    arm.jaw_move_jp([1.0])  # open
    assert arm.is_busy
    took = run_until_reached(world, arm)
    start = arm.q_brake[k]  # (where the arm started: the brake pose, its home)
    assert took == pytest.approx(planned_duration(abs(1.0 - start)), abs=2e-3)
    assert not arm.is_busy
    run(world, arm, 500)
    assert world.measured_js()[0][k] == pytest.approx(1.0, abs=0.01)
    q_d, v_d, _ = arm.jaw_setpoint_js()
    assert q_d[0] == pytest.approx(1.0) and v_d[0] == 0.0
    arm.jaw_move_jp([0.0])  # close
    run_until_reached(world, arm)
    run(world, arm, 500)
    assert world.measured_js()[0][k] == pytest.approx(0.0, abs=0.01)
    # dvrk_python's jaw.close(): -20 deg, below the stop at 0: the jaw ends closed, at its
    # stop, and squeezes (its PID presses on, measured effort), no tracking fault.
    arm.jaw_move_jp([np.radians(-20.0)])
    assert run_until_reached(world, arm) > 0.2  # reached: the move, not the stop
    run(world, arm, 500)
    q, _, effort = world.measured_js()
    assert q[k] == pytest.approx(0.0, abs=0.02)  # on the stop (its soft contact: -0.017)
    assert effort[k] < -0.05, effort[k]  # [N m] closing, against the stop (-0.084)
    assert arm.state is State.ENABLED
    # An effort opens the jaw, then holds it on its stop (no limit fault, as an effort mode).
    arm.jaw_servo_jf([0.05])
    Q = run(world, arm, 300)
    assert Q[20, k] > 0.05 and Q[-1, k] > 1.0 and arm.state is State.ENABLED
    assert arm.jaw_setpoint_js()[2][0] == 0.05
    arm.jaw_servo_jf([-0.05])  # and closes it
    assert run(world, arm, 300)[-1, k] < 0.05
    arm.emulate_tool_present(False)
    for send, verb in (
        (arm.jaw_servo_jp, "jaw/servo_jp"),
        (arm.jaw_move_jp, "jaw/move_jp"),
        (arm.jaw_servo_jf, "jaw/servo_jf"),
    ):
        with pytest.raises(Refused, match=f"{verb} refused: the tool is absent"):
            send([0.2])
    arm.emulate_tool_present(True)
    for beyond in (1.5, np.radians(-21.0)):  # past open; past the dVRK's squeeze
        with pytest.raises(Refused, match=r"position -?\d.* rad outside the jaw's commanded"):
            arm.jaw_move_jp([beyond])
    assert arm.state is State.ENABLED


def test_psm_joint_commands_of_the_dvrks_six_joints_leave_the_jaw_where_it_is(psm):
    world, arm = rig(psm, start_enabled=True)
    k = psm.joint_names.index("jaw")
    arm.hold()
    arm.jaw_move_jp([0.8])
    run_until_reached(world, arm)
    q0 = arm.setpoint_js()[0]
    six = np.delete(q0, k) + [0.1, -0.05, 0.02, 0.2, 0.0, 0.0]  # the dVRK PSM's joint space
    arm.move_jp(six)
    run_until_reached(world, arm)
    arm.servo_jr([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
    run(world, arm, 1000)
    q = world.measured_js()[0]
    np.testing.assert_allclose(np.delete(q, k), six + [0, 0, 0.01, 0, 0, 0], atol=0.01)
    assert q[k] == pytest.approx(0.8, abs=0.01)
    with pytest.raises(Refused, match="5 joint values, expected 7"):
        arm.move_jp(six[:5])


def test_the_controller_seed_law_from_a_servo_ci_holds_200_n_per_m(mtm):
    world = World(mtm)
    c = Controller(mtm, {"mode": "gravity"})
    T0 = world.measured_cp().copy()
    changes, target, bias = seed_law(impedance(T0, k=(200.0, 200.0, 200.0), d=(30, 30, 30)))
    assert changes["mode"] == "impedance"
    assert changes["stiffness"][:3] == [200.0, 200.0, 200.0]
    c.configure(changes)
    c.servo_cp(target)
    c.servo_cf(bias)
    world.set_applied_wrench(np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]))
    for k in range(3000):
        q, v, _ = world.measured_js()
        world.set_effort(c.update(k * 1e-3, q, v))
        world.step()
    dz = world.measured_cp()[2, 3] - T0[2, 3]
    assert dz == pytest.approx(0.010, abs=0.5e-3), f"{dz * 1e3:.2f} mm"
    # Per side: the positive side's gains as stiffness, the negative's as stiffness_negative.
    changes = seed_law(impedance(T0, k=(0, 0, 200.0), k_neg=(0, 0, 2000.0)))[0]
    assert changes["stiffness"][2] == 200.0 and changes["stiffness_negative"][2] == 2000.0
    biased = impedance(T0, k=(0, 0, 200.0)).gains["position"]
    biased[1, 2, 2] = 1.0  # position_positive.bias.z: the law has one feed-forward
    for goal, words in (
        (
            ImpedanceGoal(np.eye(3), T0[:3, 3], np.eye(3), biased, np.zeros((2, 4, 3))),
            "position_negative.bias.z = 0 and position_positive.bias.z = 1 differ",
        ),
        (
            ImpedanceGoal(
                np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]),
                T0[:3, 3],
                np.eye(3),
                impedance(T0, k=(0, 0, 200.0)).gains["position"],
                np.zeros((2, 4, 3)),
            ),
            "force_orientation: a rotated frame",
        ),
    ):
        with pytest.raises(ValueError, match=words):
            seed_law(goal)
