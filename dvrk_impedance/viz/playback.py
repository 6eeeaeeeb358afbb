"""A recorded run, replayed through the robot's MuJoCo model (no GL, no ROS).

`open_run` reads a bag and finds what was run: the robot (the bag's `dvrk_impedance` metadata
record, else the shipped robot whose joint names match `measured_js`), the arm namespace (the
bag's `<arm>/measured_js` topic) and the scene (metadata, else the shipped scene holding
exactly the objects the bag has `/sim/<object>/measured_cp` for). `Playback.pose(t)` puts the
model in the recorded state at time t: the joints from `measured_js` (passive loop joints
closed by the description's coupling), the scene objects from their recorded poses.

The drawing model is the simulator's (`Robot.mujoco_spec`) with what only the eye needs: the
description's meshes as visual geoms where it has them (collision boxes hidden), a floor under
everything, lights.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dvrk_impedance.bags import BagError, read_bag
from dvrk_impedance.model import mujoco_model
from dvrk_impedance.model.mujoco_model import EE_SITE
from dvrk_impedance.topics import desired_pose

__all__ = [
    "RunError",
    "Run",
    "Playback",
    "open_run",
    "drawing_spec",
    "add_floor",
    "METADATA",
    "EE_SITE",
]

METADATA = "dvrk_impedance"  # MCAP metadata record: robot, scene, arm of the run
VISUAL_GROUP, HIDDEN_GROUP = 0, 3  # mjvOption.geomgroup: 0-2 drawn by default, 3 not
MOVING_RGBA, STATIC_RGBA = [0.95, 0.7, 0.1, 1.0], [0.45, 0.33, 0.25, 1.0]
FLOOR_MARGIN = 0.05  # [m] below the lowest point the arm or the scene reaches


class RunError(ValueError):
    """The bag cannot be replayed (no joint states, unknown robot or scene); says how to fix."""


@dataclass
class Run:
    """What a bag holds for drawing. Times are the bag's log times [s] (simulated time for the
    simulator's own recordings). Arrays (N, ...) are in time order."""

    path: Path
    arm: str
    robot: object  # dvrk_impedance.model.robot.Robot
    scene: list[dict]
    t: np.ndarray  # (N,) measured_js times
    q: np.ndarray  # (N, n) joint positions, robot.joint_names order
    objects: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    setpoint: tuple[np.ndarray, np.ndarray] | None = None  # (t, (M, 3) positions), base frame
    tip: tuple[np.ndarray, np.ndarray] | None = None  # measured_cp: (t, (M, 3))
    applied: tuple[np.ndarray, np.ndarray] | None = None  # applied wrench: (t, (M, 3) force)
    contact: tuple[np.ndarray, np.ndarray] | None = None  # spatial/measured_cf: (t, (M, 3))

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def end(self) -> float:
        return float(self.t[-1])


def _arm_of(bag, arm: str | None) -> str:
    arms = sorted(n[1:].rsplit("/", 1)[0] for n in bag.topics if n.endswith("/measured_js"))
    arms = [a for a in arms if a and "/" not in a]
    if arm:
        if arm not in arms:
            raise RunError(f"{bag.path}: no topic /{arm}/measured_js (arms in the bag: {arms})")
        return arm
    if len(arms) != 1:
        raise RunError(
            f"{bag.path}: {'no' if not arms else 'several'} /<arm>/measured_js topics "
            f"({arms}); pass --arm"
        )
    return arms[0]


def _shipped(kind: str) -> list[Path]:
    from dvrk_impedance.model.robot import config_dir

    return sorted((config_dir() / kind).glob("*.yaml"))


def _robot_of(bag, names: list[str], robot):
    from dvrk_impedance.model.robot import load

    meta = bag.metadata.get(METADATA, {})
    if robot is None and meta.get("robot"):
        robot = meta["robot"]
    if robot is not None:
        loaded = robot if hasattr(robot, "joint_names") else load(robot)
        if sorted(loaded.joint_names) != sorted(names):
            raise RunError(
                f"{bag.path}: robot {loaded.name} has joints {loaded.joint_names}, the bag's "
                f"measured_js has {names}"
            )
        return loaded
    for path in _shipped("robots"):
        loaded = load(path)
        if sorted(loaded.joint_names) == sorted(names):
            return loaded
    raise RunError(
        f"{bag.path}: no shipped robot has the joints {names}; pass --robot (a name or an ADF file)"
    )


def _scene_of(bag, objects: list[str], scene) -> list[dict]:
    from dvrk_impedance.model.mujoco_model import load_scene

    meta = bag.metadata.get(METADATA, {})
    if scene is None and "scene" in meta:
        scene = meta["scene"]
    if scene == "":  # recorded as run without a scene
        return []
    if isinstance(scene, str | Path):
        path = Path(scene)
        shipped = [p for p in _shipped("scenes") if p.name in (path.name, f"{path.name}.yaml")]
        if not path.is_file() and shipped:
            path = shipped[0]  # a shipped scene by name, as scenario files give it
        return load_scene(str(path))
    if scene is not None:
        return list(scene)
    if not objects:
        return []
    for path in _shipped("scenes"):
        found = load_scene(str(path))
        if sorted(o["name"] for o in found) == sorted(objects):
            return found
    raise RunError(
        f"{bag.path}: the bag has scene objects {objects} but no shipped scene holds exactly "
        "those; pass --scene (the scene YAML of the run)"
    )


def _stamped(bag, topic: str, key: str):
    if topic not in bag or not bag.topics[topic].count:
        return None
    data = bag.topic(topic)
    return data.t, np.asarray(data[key], dtype=float)


def open_run(path, *, robot=None, scene=None, arm: str | None = None) -> Run:
    """The run recorded in a bag (see module docstring); RunError if it cannot be drawn.

    robot: a shipped name, an ADF path or a loaded Robot; scene: a scene YAML path or its
    object list; both default to what the bag names.
    """
    try:
        bag = read_bag(path)
    except BagError as exc:
        raise RunError(str(exc)) from None
    arm = _arm_of(bag, arm)
    js = bag.topic(f"/{arm}/measured_js")
    if not js.count:
        raise RunError(f"{bag.path}: /{arm}/measured_js has no messages")
    names = list(js.names)
    loaded = _robot_of(bag, names, robot)
    order = [names.index(n) for n in loaded.joint_names]
    q = np.asarray(js.position, dtype=float)[:, order]
    if not np.all(np.isfinite(q)):
        raise RunError(f"{bag.path}: /{arm}/measured_js holds non-finite positions")
    object_topics = {
        n.split("/")[2]: n
        for n in bag.topics
        if n.startswith("/sim/") and n.endswith("/measured_cp")
    }
    scene_objects = _scene_of(bag, sorted(object_topics), scene)
    objects = {}
    for obj in scene_objects:
        topic = object_topics.get(obj["name"])
        if topic and bag.topics[topic].count:
            data = bag.topic(topic)
            objects[obj["name"]] = (data.t, data.position, data.orientation)
    return Run(
        path=bag.path,
        arm=arm,
        robot=loaded,
        scene=scene_objects,
        t=js.t,
        q=q,
        objects=objects,
        setpoint=_stamped(bag, desired_pose(bag.topics, arm) or "", "position"),
        tip=_stamped(bag, f"/{arm}/measured_cp", "position"),
        applied=_stamped(bag, f"/{arm}/sim/applied_wrench", "force"),
        contact=_stamped(bag, f"/{arm}/spatial/measured_cf", "force"),
    )


def drawing_spec(robot, scene=None) -> mujoco.MjSpec:
    """The simulator's MjSpec of the robot and scene, with meshes, lights and a floor."""
    from dvrk_impedance.model.geometry import read_stl

    spec = mujoco_model.build(robot.description, scene=scene or [])
    d = robot.description
    for body in spec.bodies:
        b = d.bodies.get(body.name)
        if b is None or b.mesh is None:
            continue
        for geom in body.geoms:  # the simulator's collision box of the mesh: not drawn
            geom.group = HIDDEN_GROUP
        mesh_name = f"{body.name}_visual"
        # Vertices as the file has them (the body frame): no re-centring, no inertia from it.
        mesh = spec.add_mesh(name=mesh_name, uservert=read_stl(b.mesh).reshape(-1).tolist())
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        body.add_geom(
            name=f"{body.name}_visual",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh_name,
            contype=0,
            conaffinity=0,
            group=VISUAL_GROUP,
            mass=0.0,
            rgba=[0.78, 0.78, 0.82, 1.0],
        )
    for obj in scene or []:  # uncoloured objects: what moves stands out from what stays
        if "rgba" not in obj:
            moves = float(obj.get("mass", 0.0)) > 0
            spec.geom(f"{obj['name']}_geom").rgba = MOVING_RGBA if moves else STATIC_RGBA
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    # Software GL (Mesa's llvmpipe) pays per pixel: shadow maps cost ten times the rest of a
    # frame and a skybox half; the camera looks down on a floor that fills the view instead.
    spec.visual.quality.shadowsize = 0
    spec.add_texture(
        name="floor",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.84, 0.86],
        rgb2=[0.72, 0.74, 0.77],
        width=256,
        height=256,
    )
    material = spec.add_material(name="floor", emission=0.4)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor"
    return spec


def add_floor(spec: mujoco.MjSpec, z: float, extent: float, square: float = 0.1) -> None:
    """A checker floor at height z [m] (world frame), `extent` [m] half size, squares of
    `square` [m]."""
    material = spec.material("floor")
    material.texuniform = True  # texrepeat per metre, whatever the floor's size
    material.texrepeat = [0.5 / square, 0.5 / square]  # the checker texture holds 2x2 squares
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[extent, extent, extent / 8.0],  # the third: render grid spacing
        pos=[0.0, 0.0, z],
        material="floor",
        contype=0,
        conaffinity=0,
    )


class Playback:
    """A run's model and data: `pose(t)` sets the recorded state at time t [s] (the last
    sample at or before t), kinematics computed."""

    def __init__(self, run: Run, spec: mujoco.MjSpec | None = None):
        self.run = run
        self.spec = spec or drawing_spec(run.robot, run.scene)
        self.model = m = self.spec.compile()
        self.data = mujoco.MjData(m)
        robot = run.robot
        tree = [robot.model.names[i] for i in range(1, robot.model.njoints)]
        self._tree_qadr = np.array([m.joint(n).qposadr[0] for n in tree], dtype=int)
        self._free = {}
        for name in run.objects:
            jnt = m.body(name).jntadr[0]
            if jnt >= 0:
                self._free[name] = int(m.jnt_qposadr[jnt])
        root = m.body(robot.description.root).id
        mujoco.mj_kinematics(m, self.data)
        self.R_wb = self.data.xmat[root].reshape(3, 3).copy()
        self.p_wb = self.data.xpos[root].copy()

    def to_world(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) base-frame points in MuJoCo's world frame."""
        return np.asarray(p) @ self.R_wb.T + self.p_wb

    def index(self, t: float) -> int:
        """Row of the last measured_js sample at or before t (the first before the start)."""
        return max(int(np.searchsorted(self.run.t, t, side="right")) - 1, 0)

    def pose(self, t: float) -> None:
        m, d, run = self.model, self.data, self.run
        d.qpos[self._tree_qadr] = run.robot.full_configuration(run.q[self.index(t)])
        for name, adr in self._free.items():
            ts, pos, quat = run.objects[name]
            k = max(int(np.searchsorted(ts, t, side="right")) - 1, 0)
            d.qpos[adr : adr + 3] = self.to_world(pos[k])
            qx, qy, qz, qw = quat[k]
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, np.array([qw, qx, qy, qz]))
            mujoco.mju_mat2Quat(d.qpos[adr + 3 : adr + 7], (self.R_wb @ R.reshape(3, 3)).ravel())
        mujoco.mj_kinematics(m, d)
