"""Three properties of AMBF's own arm files that the loader once refused, each in a small ADF file
of our own: a p2p loop whose pivots are a few millimetres apart at the zero pose (AMBF's ECM), a
root body `world` with an empty mesh (AMBF's URDF-converted PSM), and a parallelogram made of
spring joints (AMBF's springy MTM). Each loads, closes, and holds in MuJoCo under Pinocchio's
gravity torques, as AMBF's other files do."""

import mujoco
import numpy as np
import pytest
from test_adf import four_bar, write
from test_description import MuJoCoArm, random_configurations

from dvrk_impedance.model.mechanism import LOOP_GAP_LIMIT
from dvrk_impedance.model.robot import DescriptionError, load
from dvrk_impedance.model.summary import describe


def loop_gap(arm: MuJoCoArm, q) -> float:
    """[m] distance between the two connect sites of loop 0 in MuJoCo at actuated q, the passive
    joints where Pinocchio's coupling puts them."""
    arm.set(q)
    a, b = (arm.d.site_xpos[arm.m.site(f"loop0_{s}").id] for s in "ab")
    return float(np.linalg.norm(a - b))


def holds(robot, seed):
    """Max drift [rad] over 1 s with Pinocchio's gravity torque applied in MuJoCo at 5 poses,
    and the smallest fall without it."""
    arm = MuJoCoArm(robot)
    poses = random_configurations(robot, 5, seed=seed, margin=0.1)
    drift = max(arm.hold_drift(q, 1.0) for q in poses)
    fall = min(arm.hold_drift(q, 1.0, compensate=False) for q in poses[:2])
    return arm, poses, drift, fall


def limited(top, low=-0.8, high=0.8):
    for key in ("JOINT shoulder", "JOINT elbow"):
        top[key]["joint limits"] = {"low": low, "high": high}
    return top


def p2p_apart(gap):
    """The four-bar closed by a p2p whose forearm pivot sits `gap` [m] below the rod's end at
    the zero pose (the rod's end is at (0.3, -0.1, 0), the forearm's pivot at (0.3, -0.1 - gap,
    0), both in the base frame: the file's own numbers)."""
    top = limited(four_bar())
    loop = top["JOINT rod-forearm"]
    loop["type"] = "p2p"
    loop["child pivot"] = {"x": 0.0, "y": -0.1 - gap, "z": 0.0}
    return top


def test_p2p_pivots_millimetres_apart_are_closed_and_the_arm_holds(tmp_path):
    robot = load(write(tmp_path, p2p_apart(0.0023)))
    d = robot.description
    (loop,) = d.loops
    assert loop.type == "p2p" and loop.role == "loop"
    assert np.isclose(loop.gap, 0.0023, atol=1e-12)  # reported, as the file's numbers say
    assert "2.30 mm apart at the zero pose" in describe(robot)
    # Closed by the passive joints: the rod turns by about gap / its length (0.3 m) at home.
    q_full = robot.full_configuration(robot.home)
    assert np.isclose(abs(q_full[robot.closure.ip]).max(), 0.0023 / 0.3, rtol=0.02)
    arm, poses, drift, fall = holds(robot, seed=21)
    for q in poses:  # MuJoCo's connect sites meet where Pinocchio's coupling puts the joints
        assert loop_gap(arm, q) < 1e-9
    assert drift < 1e-4 and fall > 0.05, (drift, fall)


def test_p2p_pivots_beyond_the_bound_are_refused(tmp_path):
    path = write(tmp_path, p2p_apart(LOOP_GAP_LIMIT * 1.5))
    with pytest.raises(DescriptionError) as info:
        load(path)
    err = info.value
    assert (err.block, err.key) == ("JOINT rod-forearm", "child pivot")
    assert "15.0 mm apart" in str(err) and f"{LOOP_GAP_LIMIT * 1e3:g} mm" in str(err)


def world_root(**world):
    """The four-bar hanging from a root body `world` with an empty mesh."""
    top = limited(four_bar())
    top["bodies"][0] = "BODY world"
    top.pop("BODY base")
    top["BODY world"] = {"name": "world", "mesh": "", **world}
    top["JOINT shoulder"]["parent"] = "BODY world"
    return top


@pytest.mark.parametrize("mass", [0.0, 2.0], ids=["static", "mass without inertia"])
def test_world_root_with_an_empty_mesh_is_the_fixed_anchor(tmp_path, mass):
    robot = load(write(tmp_path, world_root(mass=mass)))
    d = robot.description
    assert d.root == "world" and d.bodies["world"].mesh is None
    arm, _, drift, fall = holds(robot, seed=22)
    # The arm hangs from MuJoCo's own world body.
    assert arm.m.body_parentid[arm.m.body("arm").id] == 0
    assert drift < 1e-4 and fall > 0.05, (drift, fall)


def test_a_moving_body_with_an_empty_mesh_and_no_inertia_is_refused(tmp_path):
    top = world_root(mass=0.0)
    top["BODY arm"] = {"name": "arm", "mass": 1.0, "mesh": ""}
    path = write(tmp_path, top)
    with pytest.raises(DescriptionError) as info:
        load(path)
    assert (info.value.block, info.value.key) == ("BODY arm", "inertia")


SPRINGS = ("crank", "rod", "rod-forearm")
K = 0.5  # [N m/rad]


def spring_loop(stiffness=K):
    """The four-bar with its parallelogram's joints springs (none marked passive)."""
    top = limited(four_bar())
    for name in SPRINGS:
        joint = top[f"JOINT {name}"]
        joint.update({"type": "torsion spring", "passive": False, "damping": 0.01})
        joint.update({"stiffness": stiffness, "equilibrium point": 0.0})
    return top


def test_a_loop_of_spring_joints_closes_and_holds(tmp_path):
    robot = load(write(tmp_path, spring_loop()))
    d = robot.description
    assert robot.joint_names == ["shoulder", "elbow"]  # the springs are the passive joints
    roles = {j.name: (j.role, j.demoted) for j in d.joints}
    assert roles["crank"] == roles["rod"] == ("passive", True)
    assert [j.name for j in d.loops] == ["rod-forearm"]
    arm, poses, drift, fall = holds(robot, seed=23)
    for q in poses:
        assert loop_gap(arm, q) < 1e-9
    assert drift < 1e-4 and fall > 0.05, (drift, fall)
    # The springs are part of the holding torque: MuJoCo's own spring force on the tree,
    # through the loop's velocity map, against Pinocchio's spring term.
    q = poses[0]
    arm.set(q)
    S = robot.closure.velocity_map(robot.full_configuration(q))
    assert np.allclose(S.T @ arm.d.qfrc_spring, robot.spring_torque(q), atol=1e-9)
    assert np.max(np.abs(robot.spring_torque(q))) > 0.05


def test_a_loop_of_rigid_active_joints_is_still_refused(tmp_path):
    top = spring_loop()
    for name in SPRINGS:
        top[f"JOINT {name}"]["type"] = "revolute"
    path = write(tmp_path, top)
    with pytest.raises(DescriptionError, match="no passive"):
        load(path)


def test_the_loops_springs_are_in_mujoco(tmp_path):
    robot = load(write(tmp_path, spring_loop()))
    m = MuJoCoArm(robot).m
    stiff = {m.joint(j).name: m.jnt_stiffness[m.joint(j).id] for j in ("crank", "rod")}
    assert stiff == {"crank": K, "rod": K}
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "crank") == -1
