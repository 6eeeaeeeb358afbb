"""World (sim_bridge.world): the simulator's physics, no ROS."""

from __future__ import annotations

import numpy as np
import pytest

from dvrk_impedance.model.robot import load
from sim_bridge.compiled_world import CompiledWorld
from sim_bridge.world import CommandError, World

DT = 0.001
# KUKA bent so that gravity acts on it (home is upright, an equilibrium); tool points down.
KUKA_BENT = [0.0, 0.6, 0.0, -1.6, 0.0, 0.95, 0.0]
MTM_POSE = [0.1, 0.3, -0.2, 0.5, 0.3, 0.2, 0.1]


@pytest.fixture(scope="module")
def mtm():
    return load("mtm")


@pytest.fixture(scope="module")
def kuka():
    return load("kuka")


@pytest.fixture(params=["mtm", "kuka"])
def arm(request, mtm, kuka):
    """(robot, initial q) for both arms, each in a pose where gravity acts."""
    return (mtm, None) if request.param == "mtm" else (kuka, KUKA_BENT)


def run(world, robot, steps, law=None):
    """Step with effort law(q, v) (default gravity compensation); returns (Q, V) (steps+1, n)."""
    law = law or (lambda q, v: robot.gravity(q))
    Q, V = [], []
    for _ in range(steps):
        q, v, _ = world.measured_js()
        Q.append(q)
        V.append(v)
        world.set_effort(law(q, v))
        world.step()
    q, v, _ = world.measured_js()
    return np.array(Q + [q]), np.array(V + [v])


# --- construction -----------------------------------------------------------------------


def test_substeps_and_exact_time(mtm):
    w = World(mtm, physics_dt=0.0005, control_period=0.002)
    assert w.n_substeps == 4
    for _ in range(500):
        w.step()
    assert w.time_ns == 1_000_000_000 and w.time == pytest.approx(1.0)
    assert w.data.time == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"control_period": 0.0015}, "whole multiple"),
        ({"physics_dt": 0.0}, "physics_dt"),
        ({"initial_joint_positions": [0.0] * 6}, "6 values, expected 7"),
        ({"initial_joint_positions": [0, 5.0, 0, 0, 0, 0, 0]}, "shoulder_pitch"),
        ({"initial_joint_positions": [np.nan] * 7}, "non-finite"),
        ({"scene": [{"name": "b", "size": [1, 1]}]}, "'b': 'size'"),
    ],
)
def test_bad_construction_names_the_problem(mtm, kwargs, words):
    with pytest.raises(ValueError, match=words):
        World(mtm, **kwargs)


def test_initial_state_matches_kinematics(arm):
    robot, q0 = arm
    q0 = robot.home if q0 is None else np.array(q0)
    w = World(robot, initial_joint_positions=q0)
    q, v, effort = w.measured_js()
    np.testing.assert_array_equal(q, q0)
    assert not v.any() and not effort.any()
    np.testing.assert_allclose(w.measured_cp(), robot.forward_kinematics(q0), atol=1e-12)


def test_mtm_loop_starts_closed(mtm):
    """full_configuration seeds the passive joints: nothing jumps at the first step."""
    w = World(mtm, initial_joint_positions=MTM_POSE)
    Q, _ = run(w, mtm, 10)
    assert np.abs(Q[-1] - MTM_POSE).max() < 1e-6
    np.testing.assert_allclose(w.measured_cp(), mtm.forward_kinematics(Q[-1]), atol=1e-6)


# --- dynamics ---------------------------------------------------------------------------


def test_gravity_compensation_holds_and_zero_effort_falls(arm):
    robot, q0 = arm
    w = World(robot, initial_joint_positions=q0)
    Q, _ = run(w, robot, 2000)
    assert np.abs(Q - Q[0]).max() < 1e-6
    w.reset()
    Q, _ = run(w, robot, 500, lambda q, v: np.zeros(len(q)))
    assert np.abs(Q[-1] - Q[0]).max() > 0.1


def test_velocity_is_mujocos_and_consistent_with_position(arm):
    robot, q0 = arm
    w = World(robot, initial_joint_positions=q0)
    Q, V = run(w, robot, 400, lambda q, v: np.zeros(len(q)))
    # Semi-implicit Euler: q[k+1] = q[k] + dt v[k+1], so the backward difference is exact.
    np.testing.assert_allclose((Q[1:] - Q[:-1]) / DT, V[1:], atol=1e-9)
    central = (Q[2:] - Q[:-2]) / (2 * DT)
    err = np.linalg.norm(central - V[1:-1], axis=1) / np.linalg.norm(V[1:-1], axis=1)
    assert err[100:].max() < 0.01


def test_measured_cv_is_jacobian_times_velocity(arm):
    robot, q0 = arm
    w = World(robot, initial_joint_positions=q0)
    run(w, robot, 200, lambda q, v: np.zeros(len(q)))
    q, v, _ = w.measured_js()
    np.testing.assert_allclose(w.measured_cv(), robot.jacobian(q) @ v, atol=1e-9)


def test_applied_wrench_acts_like_jacobian_transpose(arm):
    """A tip wrench w and joint torques J^T w are the same thing: same next state."""
    robot, q0 = arm
    wrench = np.array([1.0, -2.0, 0.5, 0.05, 0.02, -0.03])
    a = World(robot, initial_joint_positions=q0)
    b = World(robot, initial_joint_positions=q0)
    run(a, robot, 50)
    run(b, robot, 50)
    q, _, _ = a.measured_js()
    a.set_applied_wrench(wrench)
    a.set_effort(robot.gravity(q))
    b.set_effort(robot.gravity(q) + robot.jacobian(q).T @ wrench)
    a.step()  # one step: J^T w is only exact at the q it was computed for
    b.step()
    va, vb = a.measured_js()[1], b.measured_js()[1]
    assert np.abs(va).max() > 1e-4  # the wrench did act (the arm was held still)
    np.testing.assert_allclose(va, vb, rtol=1e-6, atol=1e-10)


def test_push_along_x_moves_tip_along_x_and_zero_clears(mtm):
    w = World(mtm)
    p0 = w.measured_cp()[:3, 3]
    w.set_applied_wrench([1.0, 0, 0, 0, 0, 0])
    run(w, mtm, 300)
    dp = w.measured_cp()[:3, 3] - p0
    assert dp[0] > 0.01 and dp[0] > 5 * np.abs(dp[1:]).max()
    w.set_applied_wrench(np.zeros(6))
    assert not w.data.xfrc_applied.any() and not w.applied_wrench.any()


def test_contact_wrench_balances_a_push_into_a_block(kuka):
    tip = kuka.forward_kinematics(KUKA_BENT)[:3, 3]
    block = {
        "name": "block",
        "type": "box",
        "size": [0.3, 0.3, 0.1],
        "mass": 0.0,
        "position": [tip[0], tip[1], tip[2] - 0.15],  # top 10 cm below the tip
        "orientation": [0, 0, 0],
    }
    w = World(kuka, scene=[block], initial_joint_positions=KUKA_BENT)
    assert not w.measured_cf().any()
    w.set_applied_wrench([0, 0, -20.0, 0, 0, 0])
    run(w, kuka, 1500, lambda q, v: kuka.gravity(q) - 2.0 * v)
    cf = w.measured_cf()
    np.testing.assert_allclose(cf[:3], [0, 0, 20.0], atol=0.2)  # the block pushes back
    assert np.abs(cf[3:]).max() < 0.1  # contact at the tip: no moment about it
    np.testing.assert_allclose(w.object_poses()["block"][:3, 3], block["position"])


def test_without_a_scene_collision_detection_is_skipped_with_the_same_steps(mtm):
    """Robot geoms never touch each other: without a scene the world skips MuJoCo's collision
    detection and island search, and its steps are, bit for bit, those of the same world that
    runs them (the arm driven into a joint limit, its loop closed); with a scene they stay
    on."""
    import mujoco

    skips = int(mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_ISLAND)
    skipped, detected = World(mtm), World(mtm)
    assert skipped.model.opt.disableflags & skips == skips
    detected.model.opt.disableflags &= ~skips
    tau = 0.3 * np.asarray(mtm.effort_limits)  # into a joint limit within the 400 steps
    Q, V = run(skipped, mtm, 400, lambda q, v: tau)
    assert skipped.data.nefc > 3  # the loop's 3 rows and a limit
    Q_ref, V_ref = run(detected, mtm, 400, lambda q, v: tau)
    np.testing.assert_array_equal(Q, Q_ref)
    np.testing.assert_array_equal(V, V_ref)
    box = {"name": "box", "size": [0.05] * 3, "position": [1.0, 1.0, 0.0]}
    assert not World(mtm, scene=[box]).model.opt.disableflags & skips


def test_dynamic_object_pose(mtm):
    cube = {"name": "cube", "size": [0.05] * 3, "mass": 0.1, "position": [1.0, 1.0, 0.0]}
    w = World(mtm, scene=[cube])
    assert w.objects == ["cube"]
    for _ in range(100):
        w.step()
    z = w.object_poses()["cube"][2, 3]
    assert z == pytest.approx(-0.5 * 9.81 * 0.1**2, rel=0.05)  # free fall (no floor)
    w.reset()
    np.testing.assert_allclose(w.object_poses()["cube"][:3, 3], cube["position"])


# --- commands ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "tau, kind",
    [
        ([0.0] * 6, "length"),
        ([0.0] * 6 + [np.nan], "non-finite"),
        ([np.inf] + [0.0] * 6, "non-finite"),
        (["a"] * 7, "type"),
    ],
)
def test_bad_effort_rejected_whole(mtm, tau, kind):
    w = World(mtm)
    w.set_effort(np.full(7, 0.01))
    with pytest.raises(CommandError) as info:
        w.set_effort(tau)
    assert info.value.kind == kind
    np.testing.assert_array_equal(w.data.ctrl, np.full(7, 0.01))  # the last one stays


def test_effort_clamped_to_limits(mtm):
    w = World(mtm)
    tau = np.zeros(7)
    tau[1], tau[6] = 10.0, -1.0
    assert w.set_effort(tau) == ("shoulder_pitch", "wrist_roll")
    w.step()
    effort = w.measured_js()[2]
    assert effort[1] == mtm.effort_limits[1] and effort[6] == -mtm.effort_limits[6]
    assert w.set_effort(0.5 * mtm.effort_limits) == ()


def test_by_name(mtm):
    w = World(mtm)
    names = list(reversed(mtm.joint_names))
    np.testing.assert_array_equal(w.by_name(names, np.arange(7.0)), np.arange(7.0)[::-1])
    np.testing.assert_array_equal(w.by_name([], [1.0] * 7), [1.0] * 7)
    for names, values, kind in [
        (["nope"] + mtm.joint_names[1:], [0.0] * 7, "unknown joint"),
        (mtm.joint_names[:6], [0.0] * 6, "missing joint"),
        (mtm.joint_names[:6] + ["outer_yaw"], [0.0] * 7, "duplicate joint"),
        (mtm.joint_names, [0.0] * 6, "length"),
    ]:
        with pytest.raises(CommandError) as info:
            w.by_name(names, values)
        assert info.value.kind == kind


def test_bad_wrench_rejected(mtm):
    w = World(mtm)
    w.set_applied_wrench([1.0, 0, 0, 0, 0, 0])
    for bad in ([np.nan] * 6, [1.0] * 5):
        with pytest.raises(CommandError):
            w.set_applied_wrench(bad)
    np.testing.assert_array_equal(w.applied_wrench, [1.0, 0, 0, 0, 0, 0])


# --- reset, instability, speed ----------------------------------------------------------


def test_reset_restores_initial_state(mtm):
    w = World(mtm, initial_joint_positions=MTM_POSE)
    cp0 = w.measured_cp()
    w.set_applied_wrench([0, 0, 5.0, 0, 0, 0])
    w.set_effort(np.full(7, 0.05))
    for _ in range(300):
        w.step()
    w.reset()
    q, v, effort = w.measured_js()
    np.testing.assert_array_equal(q, MTM_POSE)
    assert not v.any() and not effort.any() and w.time_ns == 0
    assert not w.applied_wrench.any() and not w.data.ctrl.any()
    np.testing.assert_allclose(w.measured_cp(), cp0, atol=1e-15)


def test_instability_resets_and_reports(mtm):
    w = World(mtm, initial_joint_positions=MTM_POSE)
    for _ in range(10):
        assert w.step()
    w.set_applied_wrench([1e30, 0, 0, 0, 0, 0])  # finite, absurd: the state blows up
    assert not w.step()
    assert "unstable" in w.instability and "reset" in w.instability
    q, v, _ = w.measured_js()
    np.testing.assert_array_equal(q, MTM_POSE)
    assert w.time_ns == 0 and not w.applied_wrench.any()
    w.data.qvel[0] = np.nan
    assert not w.step() and np.isfinite(w.data.qvel).all()
    assert w.step()


def test_the_compiled_world_steps_as_the_reference(kuka):
    """The simulator's `engine: compiled` world against `World.step`, step for step: a push
    down onto a block (contact from about step 100), the push changed and cleared, a reset, an
    absurd push that blows the state up (reset and said), and steps after it."""
    tip = kuka.forward_kinematics(KUKA_BENT)[:3, 3]
    block = {"name": "block", "type": "box", "size": [0.3, 0.3, 0.1], "mass": 0.0}
    block["position"] = [tip[0], tip[1], tip[2] - 0.12]
    worlds = [
        cls(kuka, scene=[block], initial_joint_positions=KUKA_BENT)
        for cls in (World, CompiledWorld)
    ]
    pushes = {0: [0, 0, -20.0, 0, 0, 0], 300: [5.0, 0, -10.0, 0, 0.5, 0], 500: [0.0] * 6}
    touched = 0
    for k in range(700):
        if k == 600:
            for w in worlds:
                w.reset()
        for w in worlds:
            if k in pushes:
                w.set_applied_wrench(pushes[k])
            q, v, _ = w.measured_js()
            w.set_effort(kuka.gravity(q) - 2.0 * v)
            assert w.step()
        ref, compiled = (w.measured_js() + (w.measured_cf(), w.measured_cp()) for w in worlds)
        for a, b in zip(ref, compiled, strict=True):
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-15, err_msg=f"step {k}")
        assert worlds[0].time_ns == worlds[1].time_ns
        touched += bool(np.abs(ref[3]).max() > 1.0)
    assert touched > 200, touched  # the contact was there, not only free motion
    for w in worlds:
        w.set_applied_wrench([1e30, 0, 0, 0, 0, 0])
        assert not w.step()
    assert worlds[1].instability == worlds[0].instability
    assert worlds[1].time_ns == 0 and not worlds[1].applied_wrench.any()
    for w in worlds:
        assert w.step()
    np.testing.assert_array_equal(worlds[1].measured_js()[0], worlds[0].measured_js()[0])
