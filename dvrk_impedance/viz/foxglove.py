"""The topics that let Foxglove (and RViz) show a bag in 3D, written through `BagWriter`.

- `/tf` (tf2_msgs/TFMessage): every link frame (`viz.tf.LinkFrames`) at a chosen rate;
- `/robot_description` (std_msgs/String, transient local like robot_state_publisher's): the
  URDF of `viz.urdf`, written once at the start;
- `/sim/markers` (visualization_msgs/MarkerArray): the scene's boxes where they are.

`Recorder` does it for a live `sim_bridge.world.World` (the simulator's recording calls
`record(t_ns)` every period); `convert` adds the same topics to a recorded bag by replaying its
joint states through the model (`viz.playback`).
"""

from __future__ import annotations

from types import SimpleNamespace as Msg

import numpy as np

from dvrk_impedance.bags import BagWriter, cdr
from dvrk_impedance.model.rotations import quaternion_xyzw
from dvrk_impedance.viz.tf import TF_TYPE, LinkFrames, stamp
from dvrk_impedance.viz.urdf import urdf

__all__ = ["TOPICS", "LATCHED_QOS", "Recorder", "add_topics", "scene_markers", "convert"]

TF_TOPIC, DESCRIPTION_TOPIC, MARKERS_TOPIC = "/tf", "/robot_description", "/sim/markers"
MARKER_TYPE = "visualization_msgs/msg/MarkerArray"
TOPICS = {
    TF_TOPIC: TF_TYPE,
    DESCRIPTION_TOPIC: "std_msgs/msg/String",
    MARKERS_TOPIC: MARKER_TYPE,
}
LATCHED_QOS = {"history": "keep_last", "depth": 1, "durability": "transient_local"}
DEFAULT_RATE = 100.0  # [Hz] of /tf and markers: the dVRK's state topic rate
CUBE, ADD = 1, 0  # visualization_msgs/Marker type and action


def add_topics(writer: BagWriter, *, markers: bool = True) -> None:
    """Register /tf, /robot_description (latched) and (with markers) /sim/markers."""
    writer.add_topic(TF_TOPIC, TF_TYPE)
    writer.add_topic(DESCRIPTION_TOPIC, TOPICS[DESCRIPTION_TOPIC], LATCHED_QOS)
    if markers:
        writer.add_topic(MARKERS_TOPIC, MARKER_TYPE)


def _empty_image():
    return Msg(header=Msg(stamp=stamp(0), frame_id=""), format="", data=b"")


def scene_markers(scene, poses: dict, t_ns: int, base_frame: str) -> Msg:
    """MarkerArray of the scene's boxes: scene the object dicts (name, size, rgba), poses
    {name: (4,4) pose in the base frame} (objects without a pose are left out)."""
    markers = []
    for k, obj in enumerate(scene):
        T = poses.get(obj["name"])
        if T is None:
            continue
        qx, qy, qz, qw = quaternion_xyzw(T[:3, :3])
        sx, sy, sz = (float(x) for x in obj["size"])
        r, g, b, a = (float(x) for x in obj.get("rgba", (0.6, 0.4, 0.3, 1.0)))
        markers.append(
            Msg(
                header=Msg(stamp=stamp(t_ns), frame_id=base_frame),
                ns="scene",
                id=k,
                type=CUBE,
                action=ADD,
                pose=Msg(
                    position=Msg(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                    orientation=Msg(x=qx, y=qy, z=qz, w=qw),
                ),
                scale=Msg(x=sx, y=sy, z=sz),
                color=Msg(r=r, g=g, b=b, a=a),
                lifetime=Msg(sec=0, nanosec=0),
                frame_locked=False,
                points=[],
                colors=[],
                texture_resource="",
                texture=_empty_image(),
                uv_coordinates=[],
                text=obj["name"],
                mesh_resource="",
                mesh_file=Msg(filename="", data=b""),
                mesh_use_embedded_materials=False,
            )  # fmt: skip
        )
    return Msg(markers=markers)


class Recorder:
    """Writes the Foxglove topics of a live World into `writer` (topics added here).

    world: a `sim_bridge.world.World`; base_frame: the arm's base frame id ("MTMR_base");
    rate: /tf and marker messages per simulated second. `record(t_ns)` after each step:
    it writes the description at its first call and the frames whenever one is due."""

    def __init__(self, writer: BagWriter, world, *, base_frame: str, rate=DEFAULT_RATE):
        if not rate > 0:
            raise ValueError(f"Foxglove topic rate must be > 0 Hz, got {rate}")
        self.writer, self.world, self.base_frame = writer, world, base_frame
        self.frames = LinkFrames(world.robot, world.model, base_frame=base_frame)
        self.period_ns = round(1e9 / rate)
        self.next_ns: int | None = None
        add_topics(writer, markers=bool(world.scene))

    def record(self, t_ns: int) -> None:
        if self.next_ns is None:
            text = urdf(self.world.robot)
            self.writer.write(
                DESCRIPTION_TOPIC, cdr.serialize(Msg(data=text), TOPICS[DESCRIPTION_TOPIC]), t_ns
            )
            self.next_ns = t_ns
        if t_ns < self.next_ns:
            return
        self.next_ns += self.period_ns * max(1, (t_ns - self.next_ns) // self.period_ns + 1)
        self.writer.write(TF_TOPIC, self.frames.cdr(self.world.data, t_ns), t_ns)
        if self.world.scene:
            markers = scene_markers(
                self.world.scene, self.world.object_poses(), t_ns, self.base_frame
            )
            self.writer.write(MARKERS_TOPIC, cdr.serialize(markers, MARKER_TYPE), t_ns)


def convert(run, out_path, *, rate: float = DEFAULT_RATE, overwrite: bool = True):
    """Copy of the run's bag with the Foxglove topics added, the frames from its joint states
    replayed through the model at `rate` [Hz]; returns the output path."""
    from dvrk_impedance.bags import read_bag
    from dvrk_impedance.viz.playback import Playback

    source = read_bag(run.path)
    play = Playback(run)
    base_frame = f"{run.arm}_base"
    frames = LinkFrames(run.robot, play.model, base_frame=base_frame)
    t0_ns = round(run.start * 1e9)
    with BagWriter(out_path, overwrite=overwrite) as out:
        for name, info in source.topics.items():
            if name in TOPICS:
                continue  # replaced below
            out.add_topic(name, info.msg_type, info.qos or None, definition=info.schema_text)
            for m in source.raw_messages(name):
                out.write(name, m.data, m.log_time, m.publish_time)
        add_topics(out, markers=bool(run.scene))
        text = urdf(run.robot)
        out.write(
            DESCRIPTION_TOPIC, cdr.serialize(Msg(data=text), TOPICS[DESCRIPTION_TOPIC]), t0_ns
        )
        base = play.R_wb, play.p_wb
        for t in np.arange(run.start, run.end + 0.5 / rate, 1.0 / rate):
            play.pose(float(t))
            t_ns = round(float(t) * 1e9)
            out.write(TF_TOPIC, frames.cdr(play.data, t_ns), t_ns)
            if run.scene:
                poses = _object_poses(play, base)
                markers = scene_markers(run.scene, poses, t_ns, base_frame)
                out.write(MARKERS_TOPIC, cdr.serialize(markers, MARKER_TYPE), t_ns)
    return out_path


def _object_poses(play, base) -> dict:
    R_wb, p_wb = base
    poses = {}
    for obj in play.run.scene:
        b = play.model.body(obj["name"]).id
        T = np.eye(4)
        T[:3, :3] = R_wb.T @ play.data.xmat[b].reshape(3, 3)
        T[:3, 3] = R_wb.T @ (play.data.xpos[b] - p_wb)
        poses[obj["name"]] = T
    return poses
