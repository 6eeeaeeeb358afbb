"""The ADF reader: geometry from meshes and shapes, and one clear error for each bad input."""

import copy
import struct

import numpy as np
import pinocchio as pin
import pytest
import yaml

from dvrk_impedance.model import geometry, mechanism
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
    assert np.allclose(arm.inertia, geometry.box_inertia(2.0, (0.4, 0.1, 0.2)), atol=1e-12)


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
    assert np.allclose(
        arm.inertia, geometry.shift_inertia(about_centre, 3.0, np.array([0.1, 0, 0]))
    )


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
