"""AMBF's multibody semantics on the world core (no ROS): step throttling, joint commands
through the joint PID, body wrenches, body states, the ADF's joint controller gains."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import AMBF_MODELS

from dvrk_impedance.model import load
from dvrk_impedance.model.adf import parse
from sim_bridge.multibody import (
    WATCHDOG_TIMEOUT,
    JointCommandType,
    JointServo,
    StepThrottle,
    apply_body_wrenches,
    body_states,
    joint_gains,
    topic_name,
)
from sim_bridge.world import CommandError, World

F, P, V = (int(t) for t in JointCommandType)


def shared_models() -> Path:
    if not AMBF_MODELS.is_dir():
        pytest.skip(f"AMBF reference models not found at {AMBF_MODELS} (set DVRK_SHARED)")
    return AMBF_MODELS


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


# --- step throttling ----------------------------------------------------------------------


def test_throttle_grants_n_skip_steps_per_toggle_and_absorbs_toggles_while_owed():
    s = StepThrottle()
    assert not s.throttled(0.0)
    s.command(True, False, 5, 0.0)
    assert s.throttled(0.0) and s.take() == 0  # throttling starts held
    s.command(True, False, 5, 0.01)
    assert s.take() == 0  # same step_clock: no step
    s.command(True, True, 5, 0.02)
    s.command(True, False, 5, 0.03)  # toggled again before the steps were taken: absorbed
    assert s.take() == 5 and s.take() == 0
    s.command(True, True, 3, 0.04)
    assert s.take() == 3
    s.command(False, True, 3, 0.05)
    assert not s.throttled(0.05)


def test_silent_world_client_releases_the_throttle_after_half_a_second_of_wall_time():
    s = StepThrottle()
    s.command(True, False, 1, 10.0)
    assert s.throttled(10.0 + WATCHDOG_TIMEOUT - 0.01)
    assert not s.throttled(10.0 + WATCHDOG_TIMEOUT + 0.01)
    assert not s.throttled(10.0 + 2 * WATCHDOG_TIMEOUT)  # and stays free until commanded


# --- joint commands -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "types, cmds, field, kind",
    [
        ([], [0.0] * 8, "joint_cmds", "length"),
        ([F, F], [0.0, float("nan")], "joint_cmds", "non-finite"),
        ([F, 7], [0.0, 0.1], "joint_cmds_types", "type"),
        ([F], [0.0, 0.1], "joint_cmds_types", "length"),
    ],
)
def test_bad_joint_commands_are_refused_naming_the_field(mtm, types, cmds, field, kind):
    servo = JointServo(mtm.joint_names, joint_gains(mtm), 0.001)
    with pytest.raises(CommandError) as info:
        servo.check(types, cmds)
    assert info.value.kind == kind and str(info.value).startswith(field)
    assert servo.expired and not servo.effort(np.zeros(7), np.zeros(7)).any()


def test_force_commands_pass_through_shorter_lists_zero_the_rest(mtm):
    servo = JointServo(mtm.joint_names, joint_gains(mtm), 0.001)
    servo.command(*servo.check([F, F], [0.3, -0.2]), np.zeros(7), now=1.0)
    tau = servo.effort(np.zeros(7), np.zeros(7))
    np.testing.assert_array_equal(tau, [0.3, -0.2, 0, 0, 0, 0, 0])
    assert not servo.watchdog(1.0 + WATCHDOG_TIMEOUT)
    assert servo.watchdog(1.0 + WATCHDOG_TIMEOUT + 1e-3)
    assert not servo.effort(np.zeros(7), np.zeros(7)).any()


def _run(world, servo, steps, extra=None):
    for _ in range(steps):
        q, v, _ = world.measured_js()
        tau = servo.effort(q.copy(), v.copy())
        world.set_effort(tau + (0 if extra is None else extra(q)))
        assert world.step()


def test_position_command_through_the_pid_reaches_the_target(mtm):
    world = World(mtm)
    servo = JointServo(world.joint_names, joint_gains(mtm), world.control_period)
    target = mtm.home + np.array([0.1, -0.1, 0.1, 0.2, -0.2, 0.2, 0.3])
    servo.command(*servo.check([P] * 7, target), world.measured_js()[0], now=0.0)
    _run(world, servo, 3000, extra=lambda q: mtm.gravity(q))  # gravity compensated
    q = world.measured_js()[0]
    assert np.abs(q - target).max() < 2e-3, q - target


def test_velocity_command_moves_the_joint_at_that_velocity(mtm):
    world = World(mtm)
    servo = JointServo(world.joint_names, joint_gains(mtm), world.control_period)
    rate = np.array([0.2, 0, 0, 0, 0, 0, 0])
    servo.command(*servo.check([V, P, P, P, P, P, P], [0.2, *mtm.home[1:]]), mtm.home, 0.0)
    _run(world, servo, 500, extra=lambda q: mtm.gravity(q))
    q0 = world.measured_js()[0].copy()
    _run(world, servo, 500, extra=lambda q: mtm.gravity(q))
    moved = (world.measured_js()[0] - q0) / 0.5
    assert abs(moved[0] - rate[0]) < 0.01 * rate[0], moved


# --- gains, states, wrenches -----------------------------------------------------------------


def test_joint_gains_come_from_the_adf_controller_else_the_default(mtm):
    kuka = parse(shared_models() / "descriptions/multi-bodies/robots/blender-kuka.yaml")
    given = [j.controller for j in kuka.actuated]
    assert given[0] == (1000.0, 0.0, 2.0) and given[1] == (2000.0, 0.0, 4.0)
    gains = joint_gains(mtm)  # no controller in our MTM file: critically damped at 5 Hz
    J = np.diag(mtm.mass_matrix(mtm.home))
    w = 2 * np.pi * 5.0
    np.testing.assert_allclose(gains.P, J * w * w)
    np.testing.assert_allclose(gains.D, 2 * J * w)
    assert gains.source == ["default"] * 7


def test_body_states_agree_with_pinocchio_forward_kinematics(mtm):
    world = World(mtm, initial_joint_positions=mtm.home + 0.1)
    d = mtm.description
    (state,) = body_states(world.model, world.data, [world.model.body(d.ee_body).id])
    T = mtm.forward_kinematics(mtm.home + 0.1)  # ee frame = ee body frame for the MTM
    np.testing.assert_allclose(state.position, T[:3, 3], atol=1e-9)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, state.quaternion)
    np.testing.assert_allclose(R.reshape(3, 3), T[:3, :3], atol=1e-9)
    assert state.mass == pytest.approx(d.bodies[d.ee_body].mass)
    assert topic_name("Top Panel") == "TopPanel"


def test_body_wrench_enters_as_the_body_jacobian_transpose(mtm):
    world = World(mtm)
    m, d = world.model, world.data
    b = m.body("forearm").id
    w = np.array([1.0, -2.0, 0.5, 0.1, 0.0, -0.2])
    apply_body_wrenches(m, d, {b: w})
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jacp, jacr, d.xipos[b], b)
    np.testing.assert_allclose(d.qfrc_applied, jacp.T @ w[:3] + jacr.T @ w[3:], atol=1e-12)
    apply_body_wrenches(m, d, {})
    assert not d.qfrc_applied.any()
