"""Bags Foxglove shows in 3D: /tf from the simulator's state agrees with Pinocchio, the URDF
is the description, and independent readers (mcap_ros2, rosbags) decode every new topic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import AMBF_ROBOTS
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from world_bags import record

from dvrk_impedance.bags import read_bag
from dvrk_impedance.model import mujoco_model
from dvrk_impedance.model.robot import load
from dvrk_impedance.viz import foxglove, playback, urdf
from dvrk_impedance.viz.tf import LinkFrames
from sim_bridge.sim_node import load_scene

TOL = 1e-5  # [m] and [rad]
SCENE = Path(__file__).resolve().parents[1] / "config/scenes/table_box.yaml"


def _robot(name):
    if name == "ambf-mtm":
        path = AMBF_ROBOTS / "blender-mtm.yaml"
        if not path.is_file():
            pytest.skip(f"AMBF models not found at {path} (set DVRK_SHARED)")
        return load(path, gravity=(0.0, 0.0, -9.81))
    return load(name)


def _matrix(translation, rotation_xyzw) -> np.ndarray:
    x, y, z, w = rotation_xyzw
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
    T[:3, 3] = translation
    return T


def _pinocchio_links(robot, q) -> dict[str, np.ndarray]:
    """Link frames in the base frame by Pinocchio's forward kinematics of the full model."""
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, robot.full_configuration(q))
    pin.updateFramePlacements(model, data)
    out = {}
    for link in urdf.links(robot.description):
        T = data.oMf[model.getFrameId(link.body)].homogeneous.copy()
        T[:3, 3] += T[:3, :3] @ link.offset
        out[link.name] = T
    return out


def _compose(transforms: list, base: str) -> dict[str, np.ndarray]:
    """Link frames in `base` from one TFMessage's parent -> child transforms."""
    edges = {t.child_frame_id: t for t in transforms}
    poses = {base: np.eye(4)}

    def pose(frame):
        if frame not in poses:
            t = edges[frame]
            tr, r = t.transform.translation, t.transform.rotation
            poses[frame] = pose(t.header.frame_id) @ _matrix(
                (tr.x, tr.y, tr.z), (r.x, r.y, r.z, r.w)
            )
        return poses[frame]

    return {frame: pose(frame) for frame in edges}


def _angle(R: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(R)))


@pytest.mark.parametrize("name", ["mtm", "kuka", "ambf-mtm"])
def test_tf_from_the_simulator_agrees_with_pinocchio(tmp_path, name):
    robot = _robot(name)
    bag_path = tmp_path / "run.mcap"
    # Every joint moves through the whole run, so each instant is a different pose.
    record(bag_path, robot, arm="ARM", duration=0.6, move_until=0.6, foxglove_rate=50.0)
    bag = read_bag(bag_path)
    js = bag.topic("/ARM/measured_js")
    tf = bag.topic("/tf")
    assert tf.count == 31  # 0.6 s at 50 Hz, both ends included
    by_time = {int(t): k for k, t in enumerate(js.t_ns)}
    checked, moved = 0, []
    for k in range(0, tf.count, 6):
        msg = tf.messages[k]
        assert len(msg.transforms) == len(robot.description.bodies)
        q = js.position[by_time[int(tf.t_ns[k])]]
        expected = _pinocchio_links(robot, q)
        got = _compose(msg.transforms, "ARM_base")
        assert set(got) == set(expected)
        for frame, T in expected.items():
            assert np.abs(got[frame][:3, 3] - T[:3, 3]).max() < TOL, (frame, k)
            assert _angle(got[frame][:3, :3].T @ T[:3, :3]) < TOL, (frame, k)
        moved.append(q)
        checked += 1
    assert checked >= 5
    assert np.ptp(np.array(moved), axis=0).max() > 0.1  # the instants are different poses


def test_mcap_ros2_and_rosbags_decode_tf_description_and_markers(tmp_path):
    robot = load("mtm")
    scene = load_scene(str(SCENE))
    bag_path = tmp_path / "scene.mcap"
    world = record(bag_path, robot, arm="MTMR", scene=scene, duration=0.2, move_until=0.2,
                   foxglove_rate=20.0)  # fmt: skip
    by_topic: dict[str, list] = {}
    for m in read_ros2_messages(str(bag_path)):
        by_topic.setdefault(m.channel.topic, []).append(m.ros_msg)
    assert len(by_topic["/tf"]) == 5 and len(by_topic["/sim/markers"]) == 5
    assert len(by_topic["/robot_description"]) == 1
    assert by_topic["/robot_description"][0].data == urdf.urdf(robot)
    last = by_topic["/sim/markers"][-1].markers
    assert [m.text for m in last] == ["table", "box"]
    box = last[1]
    np.testing.assert_allclose((box.scale.x, box.scale.y, box.scale.z), [0.04] * 3)
    p = box.pose.position
    np.testing.assert_allclose((p.x, p.y, p.z), world.object_poses()["box"][:3, 3], atol=1e-4)
    assert box.header.frame_id == "MTMR_base"

    with AnyReader([bag_path]) as reader:
        seen: dict[str, list] = {}
        for connection, _t, raw in reader.messages():
            seen.setdefault(connection.topic, []).append(
                reader.deserialize(raw, connection.msgtype)
            )
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
    assert qos["/robot_description"].durability.name == "TRANSIENT_LOCAL"
    assert seen["/robot_description"][0].data.startswith("<?xml")
    for a, b in zip(seen["/tf"], by_topic["/tf"], strict=True):
        assert [t.child_frame_id for t in a.transforms] == [t.child_frame_id for t in b.transforms]
        assert [t.transform.rotation.w for t in a.transforms] == [
            t.transform.rotation.w for t in b.transforms
        ]
    assert seen["/sim/markers"][-1].markers[1].scale.z == pytest.approx(0.04)


@pytest.mark.parametrize("name", ["mtm", "ambf-mtm"])
def test_urdf_is_the_description(name):
    """The exported URDF, parsed by Pinocchio, puts every link where the MuJoCo model does."""
    import mujoco

    robot = _robot(name)
    text = urdf.urdf(robot)
    model = pin.buildModelFromXML(text)
    data = model.createData()
    mj = mujoco_model.compile_model(robot.description)
    mjd = mujoco.MjData(mj)
    frames = LinkFrames(robot, mj, base_frame="base")
    tree = [robot.model.names[i] for i in range(1, robot.model.njoints)]
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_limits.T
    for _ in range(5):
        q = rng.uniform(lo + 0.05, hi - 0.05)
        q_full = robot.full_configuration(q)
        mjd.qpos[[mj.joint(n).qposadr[0] for n in tree]] = q_full
        mujoco.mj_kinematics(mj, mjd)
        p_w, quat_w = frames.world_poses(mjd)
        q_urdf = pin.neutral(model)
        for jname, value in zip(tree, q_full, strict=True):
            j = model.joints[model.getJointId(jname)]
            if j.nq == 2:  # continuous joints: (cos, sin)
                q_urdf[j.idx_q : j.idx_q + 2] = np.cos(value), np.sin(value)
            else:
                q_urdf[j.idx_q] = value
        pin.forwardKinematics(model, data, q_urdf)
        pin.updateFramePlacements(model, data)
        # MuJoCo's world -> the base (root link) frame, URDF's root.
        R_wb = pin.Quaternion(*quat_w[0]).toRotationMatrix()  # (w, x, y, z)
        for k, link in enumerate(frames.links):
            T = data.oMf[model.getFrameId(link.name, pin.FrameType.BODY)]
            R_b = R_wb.T @ pin.Quaternion(*quat_w[k]).toRotationMatrix()
            assert np.abs(T.translation - R_wb.T @ (p_w[k] - p_w[0])).max() < 1e-9, link.name
            assert _angle(T.rotation.T @ R_b) < 1e-9, link.name
    if name == "ambf-mtm":
        meshes = [line for line in text.splitlines() if "<mesh " in line]
        assert meshes and all('filename="file:///' in line for line in meshes)
        for line in meshes:
            uri = line.split('filename="')[1].split('"')[0]
            assert Path(uri.removeprefix("file://").replace("%20", " ")).is_file(), uri


def test_convert_adds_the_topics_to_a_recorded_bag(tmp_path):
    robot = load("mtm")
    src = tmp_path / "plain.mcap"
    record(src, robot, arm="MTMR", duration=0.3, move_until=0.3, js_every=10)
    run = playback.open_run(src)
    out = foxglove.convert(run, tmp_path / "foxglove.mcap", rate=20.0)
    bag = read_bag(out)
    assert bag.topics["/MTMR/measured_js"].count == read_bag(src).topics["/MTMR/measured_js"].count
    tf = bag.topic("/tf")
    assert tf.count == 7 and bag.topics["/robot_description"].count == 1
    js = bag.topic("/MTMR/measured_js")
    last = _compose(tf.messages[-1].transforms, "MTMR_base")
    expected = _pinocchio_links(robot, js.position[-1])
    for frame, T in expected.items():
        assert np.abs(last[frame][:3, 3] - T[:3, 3]).max() < TOL, frame


def test_fast_tf_bytes_equal_the_generic_cdr_writer():
    """LinkFrames.cdr fills a laid-out template; bags.cdr writes field by field."""
    from dvrk_impedance.bags import cdr
    from sim_bridge.world import World

    for name in ("mtm", "kuka"):
        world = World(load(name))
        for _ in range(50):
            world.set_effort(np.full(world.n, 0.05))
            world.step()
        frames = LinkFrames(world.robot, world.model, base_frame="B")
        t_ns = 12_345_678_901
        generic = cdr.serialize(frames.message(world.data, t_ns), "tf2_msgs/msg/TFMessage")
        assert frames.cdr(world.data, t_ns) == generic
