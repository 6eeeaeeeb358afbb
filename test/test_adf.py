"""The ADF reader: geometry from meshes and shapes, and one clear error for each bad input."""

import copy
import math
import struct

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import yaml

from dvrk_impedance.model import mechanism
from dvrk_impedance.model.robot import DescriptionError, load


def four_bar(crank=0.1, rod=0.3):
    """A planar parallelogram on a yaw joint: base -> yaw -> arm -> (forearm | crank -> rod),
    the rod closing on the forearm's rear end."""

    def body(name, mass, **extra):
        return {
            "name": name,
            "mass": mass,
            "inertia": {"ix": 0.01, "iy": 0.01, "iz": 0.01},
            **extra,
        }

    def joint(name, parent, child, ppivot, cpivot=(0, 0, 0), passive=False, **extra):
        xyz = dict(zip("xyz", map(float, ppivot), strict=True))
        return {
            "name": name,
            "parent": f"BODY {parent}",
            "child": f"BODY {child}",
            "parent pivot": xyz,
            "parent axis": {"x": 0.0, "y": 0.0, "z": 1.0},
            "child pivot": dict(zip("xyz", map(float, cpivot), strict=True)),
            "child axis": {"x": 0.0, "y": 0.0, "z": 1.0},
            "type": "revolute",
            "passive": passive,
            **extra,
        }

    top = {
        "bodies": ["BODY base", "BODY arm", "BODY forearm", "BODY crank", "BODY rod"],
        "joints": [
            "JOINT shoulder",
            "JOINT elbow",
            "JOINT crank",
            "JOINT rod",
            "JOINT rod-forearm",
        ],
        "gravity": {"x": 0.0, "y": -9.81, "z": 0.0},
        "BODY base": {"name": "base", "mass": 0.0},
        "BODY arm": body("arm", 1.0),
        "BODY forearm": body("forearm", 0.5),
        "BODY crank": body("crank", 0.1),
        "BODY rod": body("rod", 0.2),
        "JOINT shoulder": joint("shoulder", "base", "arm", (0, 0, 0), joint_limits=None),
        "JOINT elbow": joint("elbow", "arm", "forearm", (0.3, 0, 0), (0, 0, 0)),
        "JOINT crank": joint("crank", "arm", "crank", (0, 0, 0), passive=True),
        "JOINT rod": joint("rod", "crank", "rod", (0, -crank, 0), passive=True),
        "JOINT rod-forearm": joint(
            "rod-forearm", "rod", "forearm", (rod, 0, 0), (0, -0.1, 0), passive=True
        ),
    }
    for k in list(top):
        if k.startswith("JOINT"):
            top[k].pop("joint_limits", None)
    return top


def write(tmp_path, top, name="robot.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(top, sort_keys=False))
    return path


def test_four_bar_closes_and_is_affine(tmp_path):
    robot = load(write(tmp_path, four_bar()))
    assert robot.joint_names == ["shoulder", "elbow"]
    assert [j.name for j in robot.description.loops] == ["rod-forearm"]
    assert robot._P is not None
    # The crank follows the elbow one for one in a parallelogram.
    q_full = robot.full_configuration([0.2, 0.3])
    assert np.isclose(q_full[2] - robot.full_configuration([0.2, 0.0])[2], 0.3)


def test_nonparallelogram_loop_is_solved_each_call(tmp_path):
    robot = load(write(tmp_path, four_bar(crank=0.1, rod=0.2995)))
    assert robot._P is None
    g = robot.gravity([0.1, 0.2])
    assert np.all(np.isfinite(g))


def mutate(top, block, key, value):
    top = copy.deepcopy(top)
    if value is KeyError:
        del top[block][key]
    else:
        top[block][key] = value
    return top


BAD = [
    ("missing parent", "JOINT elbow", "parent", "BODY nowhere", "parent", "not defined"),
    ("unknown type", "JOINT elbow", "type", "helical", "type", "unknown joint type"),
    ("non-numeric", "BODY arm", "mass", "heavy", "mass", "expected a number"),
    ("non-numeric pivot", "JOINT elbow", "parent pivot", {"x": "far", "y": 0, "z": 0},
     "parent pivot.x", "expected a number"),
    ("zero-mass moving body", "BODY forearm", "mass", 0.0, "mass", "moving body"),
    ("duplicate name", "BODY rod", "name", "crank", "name", "duplicate body name"),
    ("cannot close", "JOINT rod-forearm", "parent pivot", {"x": 0.7, "y": 0.0, "z": 0.0},
     "child pivot", "cannot close"),
    ("axes apart", "JOINT rod-forearm", "child axis", {"x": 0.0, "y": 0.5, "z": 1.0},
     "child axis", "cannot close"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("case", "block", "key", "value", "named_key", "message"), BAD, ids=[b[0] for b in BAD]
)
def test_bad_descriptions_name_file_block_and_key(
    tmp_path, case, block, key, value, named_key, message
):
    path = write(tmp_path, mutate(four_bar(), block, key, value))
    with pytest.raises(DescriptionError) as info:
        load(path)
    text = str(info.value)
    assert str(path) in text and message in text, text
    assert f"'{named_key}'" in text, text
    err = info.value
    assert err.path == str(path) and err.key == named_key
    assert err.block == block


def test_duplicate_yaml_block_is_an_error(tmp_path):
    text = write(tmp_path, four_bar()).read_text()
    text += "BODY arm:\n  name: arm2\n  mass: 1.0\n"
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    with pytest.raises(DescriptionError, match="duplicate key 'BODY arm'"):
        load(path)


def test_missing_file_and_unlisted_block(tmp_path):
    with pytest.raises(DescriptionError, match="no such file"):
        load(tmp_path / "absent.yaml")
    top = four_bar()
    top["bodies"].append("BODY ghost")
    with pytest.raises(DescriptionError, match="BODY ghost.*no 'BODY ghost:' block"):
        load(write(tmp_path, top))


def box_stl(path, size):
    """Binary STL of an axis-aligned box with one corner at the origin."""
    x, y, z = size
    v = np.array([[i * x, j * y, k * z] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    faces = [(0, 2, 3), (0, 3, 1), (4, 5, 7), (4, 7, 6), (0, 1, 5), (0, 5, 4),
             (2, 6, 7), (2, 7, 3), (0, 4, 6), (0, 6, 2), (1, 3, 7), (1, 7, 5)]  # fmt: skip
    data = bytearray(80) + struct.pack("<I", len(faces))
    for f in faces:
        data += struct.pack("<12fH", 0, 0, 0, *v[f[0]], *v[f[1]], *v[f[2]], 0)
    path.write_bytes(bytes(data))


def test_inertia_from_mesh_with_low_resolution_fallback(tmp_path):
    (tmp_path / "low").mkdir()
    box_stl(tmp_path / "low" / "arm.STL", (0.4, 0.1, 0.2))
    top = four_bar()
    top["high resolution path"] = "high/"  # absent: falls back to low resolution
    top["low resolution path"] = "low/"
    top["BODY arm"] = {"name": "arm", "mass": 2.0, "mesh": "arm.STL"}
    robot = load(write(tmp_path, top))
    arm = robot.description.bodies["arm"]
    assert arm.inertia_source == "mesh arm.STL"
    assert np.allclose(arm.com, [0.2, 0.05, 0.1])
    # A solid box: m/12 (b^2 + c^2, a^2 + c^2, a^2 + b^2) about its centre.
    a, b, c = 0.4, 0.1, 0.2
    box = 2.0 / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    np.testing.assert_allclose(arm.inertia, box, atol=1e-12)


def test_a_file_loaded_again_is_read_again_only_when_it_or_its_mesh_changed(tmp_path):
    """The same file loaded twice shares its parsed description, not its robot's state (the
    loop closure's warm start and Pinocchio data); a new text or a new mesh is read anew."""
    import os

    (tmp_path / "low").mkdir()
    mesh = tmp_path / "low" / "arm.STL"
    box_stl(mesh, (0.4, 0.1, 0.2))
    top = four_bar(crank=0.1, rod=0.2995)  # its loop solved each call, from the last solution
    top["low resolution path"] = "low/"
    top["BODY arm"] = {"name": "arm", "mass": 2.0, "mesh": "arm.STL"}
    path = write(tmp_path, top)
    a, b = load(path), load(path)
    assert a.description is b.description and a.closure is not b.closure
    g_b = b.gravity([0.1, 0.2])
    a.gravity([0.9, -0.7])  # a far-away solution in a's closure only
    np.testing.assert_array_equal(b.gravity([0.1, 0.2]), g_b)

    top["BODY forearm"]["mass"] = 0.75
    write(tmp_path, top)
    c = load(path)
    assert c.description is not a.description and c.description.bodies["forearm"].mass == 0.75

    box_stl(mesh, (0.2, 0.1, 0.2))  # the same text, another mesh: another inertia
    os.utime(mesh, ns=(mesh.stat().st_atime_ns, mesh.stat().st_mtime_ns + 1_000_000))
    np.testing.assert_allclose(load(path).description.bodies["arm"].com, [0.1, 0.05, 0.1])
    assert np.allclose(c.description.bodies["arm"].com, [0.2, 0.05, 0.1])  # c's unchanged
    mesh.unlink()
    with pytest.raises(DescriptionError, match="arm.STL"):
        load(path)


def test_inertia_from_shape_about_the_given_centre_of_mass(tmp_path):
    top = four_bar()
    top["BODY arm"] = {
        "name": "arm",
        "mass": 3.0,
        "shape": "cylinder",
        "geometry": {"radius": 0.05, "height": 0.3, "axis": "x"},
        "inertial offset": {"position": {"x": 0.1, "y": 0.0, "z": 0.0}},
    }
    arm = load(write(tmp_path, top)).description.bodies["arm"]
    assert arm.inertia_source == "shape cylinder"
    about_centre = np.diag(
        [0.5 * 3 * 0.05**2, 3 * (3 * 0.05**2 + 0.09) / 12, 3 * (3 * 0.05**2 + 0.09) / 12]
    )
    # The parallel-axis theorem, 0.1 m along x: I + m (|d|^2 1 - d d^T), i.e. + m d^2 on y, z.
    shifted = about_centre + np.diag([0.0, 3.0 * 0.1**2, 3.0 * 0.1**2])
    np.testing.assert_allclose(arm.inertia, shifted, atol=1e-12)


def test_joint_semantics_offset_and_axis_alignment():
    j = mechanism.Joint(
        name="j", key="JOINT j", parent="a", child="b", type="revolute",
        parent_pivot=np.array([0.1, 0, 0]), parent_axis=np.array([0, 0, 1.0]),
        child_pivot=np.array([0, 0.2, 0]), child_axis=np.array([1.0, 0, 0]),
        offset=0.3, limits=(-1, 1), damping=0, passive=False, effort_limit=np.inf, armature=0,
        home=0,
    )  # fmt: skip
    T = j.child_in_parent(0.2)
    # The child axis is turned onto the parent axis, and the pivots meet.
    assert np.allclose(T[:3, :3] @ j.child_axis, j.parent_axis)
    assert np.allclose(T[:3, :3] @ j.child_pivot + T[:3, 3], j.parent_pivot)
    # q adds to the offset about that axis.
    assert np.allclose(
        j.child_in_parent(0.5 - 0.3 + 0.3)[:3, :3],
        pin.exp3(j.parent_axis * (0.5 + 0.3))
        @ pin.Quaternion.FromTwoVectors(j.child_axis, j.parent_axis).toRotationMatrix(),
    )


# --- AMBF's other joint types, body damping, gravity, world root, missing meshes ------------


def single_joint(jtype="revolute", **joint):
    """A base and one 1 kg arm on one joint about z, its centre of mass 0.2 m out along x."""
    return {
        "bodies": ["BODY base", "BODY arm"],
        "joints": ["JOINT j"],
        "gravity": {"x": 0.0, "y": -9.81, "z": 0.0},
        "BODY base": {"name": "base", "mass": 0.0},
        "BODY arm": {
            "name": "arm",
            "mass": 1.0,
            "inertia": {"ix": 0.01, "iy": 0.012, "iz": 0.02},
            "inertial offset": {"position": {"x": 0.2, "y": 0.0, "z": 0.0}},
        },
        "JOINT j": {
            "name": "j",
            "parent": "BODY base",
            "child": "BODY arm",
            "parent axis": {"x": 0.0, "y": 0.0, "z": 1.0},
            "child axis": {"x": 0.0, "y": 0.0, "z": 1.0},
            "type": jtype,
            "joint limits": {"low": -1.0, "high": 2.0},
            **joint,
        },
    }


def compiled(robot):
    from dvrk_impedance.model import mujoco_model

    return mujoco_model.compile_model(robot.description)


def test_p2p_closes_the_loop_in_both_engines(tmp_path):
    top = four_bar()
    top["JOINT rod-forearm"]["type"] = "p2p"
    top["JOINT rod-forearm"]["parent axis"] = {"x": 1.0, "y": 0.0, "z": 0.0}  # free rotation
    robot = load(write(tmp_path, top))
    assert [j.type for j in robot.description.loops] == ["p2p"]
    assert robot.joint_names == ["shoulder", "elbow"] and robot._P is not None
    m = compiled(robot)
    assert m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_CONNECT
    # MuJoCo keeps the pivots together where Pinocchio's coupling puts the passive joints.
    d = mujoco.MjData(m)
    d.qpos[:] = robot.full_configuration([0.3, -0.4])
    mujoco.mj_forward(m, d)
    a, b = (d.site_xpos[m.site(f"loop0_{s}").id] for s in "ab")
    assert np.linalg.norm(a - b) < 1e-9


@pytest.mark.parametrize(
    ("alias", "kind"),
    [
        ("linear spring", "prismatic"),
        ("spring", "prismatic"),
        ("torsion spring", "revolute"),
        ("torsional spring", "revolute"),
        ("angular spring", "revolute"),
    ],
)
def test_spring_aliases_become_joint_springs(tmp_path, alias, kind):
    robot = load(write(tmp_path, single_joint(alias, stiffness=3.0, damping=0.2)))
    j = robot.description.joints[0]
    assert (j.type, j.stiffness, j.damping) == (kind, 3.0, 0.2)
    assert j.equilibrium == 0.5  # AMBF's default: the middle of the limits [-1, 2]
    m = compiled(robot)
    assert m.jnt_type[0] == (mujoco.mjtJoint.mjJNT_SLIDE if kind == "prismatic" else 3)
    assert m.jnt_stiffness[0] == 3.0 and m.qpos_spring[0] == 0.5 and m.dof_damping[0] == 0.2


def test_torsion_spring_holds_with_gravity_compensation_and_matches_mujoco(tmp_path):
    k, q_eq = 4.0, 0.3
    top = single_joint("torsion spring", stiffness=k, **{"equilibrium point": q_eq})
    top["JOINT j"]["parent axis"] = top["JOINT j"]["child axis"] = {"x": 0, "y": 0, "z": 1.0}
    off = load(write(tmp_path, top), gravity=(0, 0, 0))
    on = load(write(tmp_path, top), gravity=(0, -9.81, 0))
    for robot, q0 in ((off, q_eq), (off, 1.2), (on, -0.6), (on, 1.5)):
        m = compiled(robot)
        d = mujoco.MjData(m)
        d.qpos[0] = q0
        mujoco.mj_forward(m, d)
        # MuJoCo's own spring force against the model's spring term and the ADF's law.
        assert np.isclose(d.qfrc_spring[0], -k * (q0 - q_eq), rtol=1e-12)
        assert np.isclose(robot.spring_torque([q0])[0], d.qfrc_spring[0], rtol=1e-12)
        drift = 0.0
        for _ in range(1000):
            d.ctrl[:] = robot.gravity(d.qpos[:1])
            mujoco.mj_step(m, d)
            drift = max(drift, abs(d.qpos[0] - q0))
        assert drift < 1e-6, (q0, drift)
    # Without the spring term in the compensation the arm moves towards the equilibrium.
    m = compiled(off)
    d = mujoco.MjData(m)
    d.qpos[0] = 1.2
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert d.qpos[0] < 1.1


def test_continuous_joint_has_no_limits(tmp_path):
    robot = load(write(tmp_path, single_joint("continuous")))
    assert robot.description.joints[0].type == "continuous"
    assert np.all(np.isinf(robot.joint_limits))
    assert compiled(robot).jnt_limited[0] == 0


def test_body_damping_becomes_the_equivalent_joint_damping(tmp_path):
    top = single_joint("revolute", damping=0.05)
    top["BODY arm"]["damping"] = {"linear": 0.5, "angular": 0.9}
    robot = load(write(tmp_path, top))
    # Bullet: v <- v (1 - c)^dt, i.e. viscous -m k v and -I k w with k = -ln(1 - c); about
    # the joint: m r^2 k_lin + Izz k_ang.
    expected = 0.05 + 1.0 * 0.2**2 * -math.log(0.5) + 0.02 * -math.log(0.1)
    assert np.isclose(compiled(robot).dof_damping[0], expected, rtol=1e-9)


def test_gravity_zero_number_and_override_reach_mujoco(tmp_path):
    top = single_joint()
    top["gravity"] = 0
    path = write(tmp_path, top)
    robot = load(path)
    assert np.all(robot.description.gravity == 0) and np.all(compiled(robot).opt.gravity == 0)
    assert np.allclose(robot.gravity([0.4]), 0.0)
    heavy = load(path, gravity=(0.0, -9.81, 0.0))
    assert np.allclose(compiled(heavy).opt.gravity, (0.0, -9.81, 0.0))
    assert np.isclose(heavy.gravity([0.0])[0], 9.81 * 0.2)  # m g r, lever along x


def test_root_named_world_is_the_fixed_base(tmp_path):
    top = single_joint()
    top["bodies"][0] = "BODY world"
    top["BODY world"] = top.pop("BODY base") | {"name": "world"}
    top["JOINT j"]["parent"] = "BODY world"
    robot = load(write(tmp_path, top))
    assert robot.description.root == "world"
    m = compiled(robot)
    assert m.nbody == 2 and m.body_parentid[m.body("arm").id] == 0
    d = mujoco.MjData(m)
    d.qpos[0] = 0.7
    mujoco.mj_forward(m, d)
    assert np.isclose(d.qfrc_bias[0], robot.gravity([0.7])[0], rtol=1e-12)


def test_missing_mesh_is_reported_with_its_path(tmp_path):
    top = single_joint()
    top["low resolution path"] = "meshes/"
    top["BODY arm"]["mesh"] = "arm.STL"
    path = write(tmp_path, top)
    with pytest.raises(DescriptionError) as info:
        load(path)
    err = info.value
    assert (err.path, err.block, err.key) == (str(path), "BODY arm", "mesh")
    assert str(tmp_path / "meshes" / "arm.STL") in str(err)


BAD_NEW = [
    ("unknown type", "JOINT rod-forearm", "type", "cone twist", "type", "unknown joint type"),
    ("p2p apart", "JOINT rod-forearm", "type", "p2p", "child pivot", "do not coincide"),
    ("spring not a number", "JOINT elbow", "stiffness", "stiff", "stiffness",
     "expected a number"),
    ("spring equilibrium not a number", "JOINT elbow", "equilibrium point", [1],
     "equilibrium point", "expected a number"),
    ("body damping out of range", "BODY arm", "damping", {"linear": 1.5}, "damping.linear",
     "must be in [0, 1)"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("case", "block", "key", "value", "named_key", "message"), BAD_NEW, ids=[b[0] for b in BAD_NEW]
)
def test_bad_ambf_joint_and_body_values(tmp_path, case, block, key, value, named_key, message):
    top = mutate(four_bar(), block, key, value)
    if key in ("stiffness", "equilibrium point"):
        top["JOINT elbow"]["type"] = "torsion spring"
    if case == "p2p apart":  # the rod's end misses the forearm's pivot by 5 cm at q = 0
        top["JOINT rod-forearm"]["child pivot"] = {"x": 0.0, "y": -0.15, "z": 0.0}
    path = write(tmp_path, top)
    with pytest.raises(DescriptionError) as info:
        load(path)
    err = info.value
    assert (err.path, err.block, err.key) == (str(path), block, named_key), str(err)
    assert message in str(err) and str(path) in str(err)


def test_mujoco_errors_name_the_file_and_block(tmp_path):
    top = single_joint()
    # Pinocchio takes it; MuJoCo refuses an inertia this small.
    top["BODY arm"] = {"name": "arm", "mass": 1e-3, "shape": "sphere", "geometry": {"radius": 1e-7}}
    path = write(tmp_path, top)
    robot = load(path)
    with pytest.raises(DescriptionError) as info:
        compiled(robot)
    err = info.value
    assert (err.path, err.block) == (str(path), "BODY arm") and "MuJoCo" in str(err)
