"""MuJoCo model of a robot description, built with `mujoco.MjSpec` (no XML templating).

Every tree joint becomes a MuJoCo joint (actuated ones get a motor named after the joint),
every loop-closing joint a `connect` equality between two sites placed where the loop is
closed at the home pose, and the end effector a site named "ee". Body inertias are explicit
(the same numbers Pinocchio gets), collision geoms never collide with each other, only with the
scene.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import yaml

from dvrk_impedance.model import geometry, loops
from dvrk_impedance.model.mechanism import Description, DescriptionError
from dvrk_impedance.model.rotations import quaternion_wxyz

# Robot geoms collide with the scene, never with each other (AMBF's "ignore inter-collision").
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 1, 0
SCENE_CONTYPE, SCENE_CONAFFINITY = 1, 1
EE_SITE = "ee"
# Loop closures are hard: a soft closure would let the parallelogram sag under load.
LOOP_SOLREF = (0.002, 1.0)
LOOP_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


def _full_inertia(inertia: np.ndarray) -> list[float]:
    """MjSpec's `fullinertia` (ixx, iyy, izz, ixy, ixz, iyz); MuJoCo diagonalises it."""
    return [
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]


def _add_shape(body, shape, friction, name):
    if shape.kind == "box":
        size = np.asarray(shape.size) / 2.0
    elif shape.kind == "sphere":
        size = [shape.size[0], 0, 0]
    else:  # radius, half length (MuJoCo has no cone: a cylinder stands in)
        size = [shape.size[0], shape.size[1] / 2.0, 0]
    kind = {
        "box": mujoco.mjtGeom.mjGEOM_BOX,
        "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
        "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
        "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
        "cone": mujoco.mjtGeom.mjGEOM_CYLINDER,
    }[shape.kind]
    return body.add_geom(
        name=name,
        type=kind,
        size=size,
        pos=shape.pose[:3, 3],
        quat=quaternion_wxyz(shape.pose[:3, :3]),
        contype=ROBOT_CONTYPE,
        conaffinity=ROBOT_CONAFFINITY,
        friction=[friction, 0.005, 0.0001],
        rgba=[0.7, 0.7, 0.75, 1.0],
    )


def _mesh_box(body, path, friction, name):
    """Collision box of a mesh's bounding box (meshes are visual detail here)."""
    lo, hi = geometry.mesh_bounds(geometry.read_stl(path))
    return body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=np.maximum((hi - lo) / 2.0, 1e-4),
        pos=(hi + lo) / 2.0,
        contype=ROBOT_CONTYPE,
        conaffinity=ROBOT_CONAFFINITY,
        friction=[friction, 0.005, 0.0001],
        rgba=[0.7, 0.7, 0.75, 1.0],
    )


def _add_joint(body, j):
    limited = j.role == "actuated" and all(map(math.isfinite, j.limits))
    body.add_joint(
        name=j.name,
        type=mujoco.mjtJoint.mjJNT_SLIDE if j.type == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE,
        axis=j.axis,
        pos=j.child_pivot,
        damping=j.damping,
        stiffness=j.stiffness,
        springref=j.equilibrium,
        armature=j.armature,
        limited=mujoco.mjtLimited.mjLIMITED_TRUE if limited else mujoco.mjtLimited.mjLIMITED_FALSE,
        range=list(j.limits) if limited else [0.0, 0.0],
    )


def _add_bodies(spec: mujoco.MjSpec, d: Description) -> dict:
    """The tree: {body name: MjsBody}. A root named `world` is MuJoCo's world body itself (the
    base frame is then MuJoCo's world frame)."""
    root = d.bodies[d.root]
    if d.root == "world":
        bodies = {d.root: spec.worldbody}
    else:
        T = root.location
        bodies = {
            d.root: spec.worldbody.add_body(
                name=d.root, pos=T[:3, 3], quat=quaternion_wxyz(T[:3, :3])
            )
        }
    for j in d.joints:
        T = j.child_in_parent(0.0)
        b = d.bodies[j.child]
        body = bodies[j.parent].add_body(name=b.name, pos=T[:3, 3], quat=quaternion_wxyz(T[:3, :3]))
        bodies[b.name] = body
        if b.mass > 0:
            body.explicitinertial = True
            body.mass, body.ipos = b.mass, b.com
            body.fullinertia = _full_inertia(b.inertia)
        if j.movable:
            _add_joint(body, j)
    for name, b in d.bodies.items():
        for k, shape in enumerate(b.shapes):
            _add_shape(bodies[name], shape, b.friction, f"{name}_shape{k}")
        if not b.shapes and b.mesh is not None:
            _mesh_box(bodies[name], b.mesh, b.friction, f"{name}_mesh")
    return bodies


def build(d: Description, *, scene=None, timestep: float = 0.001) -> mujoco.MjSpec:
    """MjSpec of a robot description plus optional scene objects (see add_scene); `compile`
    gives the `mujoco.MjModel`."""
    spec = mujoco.MjSpec()
    spec.modelname = d.name
    spec.compiler.degree = False
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = timestep
    R_world_base = d.bodies[d.root].location[:3, :3]
    spec.option.gravity = R_world_base.T @ d.gravity if d.root == "world" else d.gravity
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    bodies = _add_bodies(spec, d)
    ee = d.ee_offset
    bodies[d.ee_body].add_site(
        name=EE_SITE, pos=ee[:3, 3], quat=quaternion_wxyz(ee[:3, :3]), size=[0.005, 0, 0]
    )
    # Loops: connect constraints at the home anchors. A redundant loop (one the others already
    # close, see mechanism.settle_loops) is left out: with an ADF file's rounded pivots it is
    # inconsistent with them by millimetres away from home, and would fight them.
    closure = loops.closure(d)
    anchors = closure.anchors if closure is not None else []
    for k, (body1, point1, body2, point2) in enumerate(anchors):
        if d.loops[k].role == "redundant":
            continue
        s1 = bodies[body1].add_site(name=f"loop{k}_a", pos=point1, size=[0.003, 0, 0])
        s2 = bodies[body2].add_site(name=f"loop{k}_b", pos=point2, size=[0.003, 0, 0])
        spec.add_equality(
            name=d.loops[k].name,
            type=mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=s1.name,
            name2=s2.name,
            solref=LOOP_SOLREF,
            solimp=LOOP_SOLIMP,
        )
    for j in d.actuated:
        spec.add_actuator(
            name=j.name,
            target=j.name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gainprm=[1.0] + [0.0] * 9,
        )
    if scene:
        add_scene(spec, scene)
    _add_body_damping(spec, d)
    return spec


def compile_model(d: Description, *, scene=None, timestep: float = 0.001) -> mujoco.MjModel:
    """`build(...).compile()`, MuJoCo's errors raised as DescriptionError naming the block."""
    return _compiled(build(d, scene=scene, timestep=timestep), d)


def _compiled(spec: mujoco.MjSpec, d: Description) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        message = " ".join(str(exc).split())
        named = [x for x in [*d.bodies.values(), *d.joints, *d.loops] if f"'{x.name}'" in message]
        block = named[0].key if named else "MuJoCo model"
        raise DescriptionError(d.path, block, None, f"MuJoCo: {message}") from None


def _add_body_damping(spec: mujoco.MjSpec, d: Description) -> None:
    """Bullet's body damping as joint damping: MuJoCo has no body damping.

    Bullet scales a body's velocity by (1 - c)^dt each step: a viscous force -m k v and
    torque -I k w with k = -ln(1 - c) [1/s]. Their joint-space damping matrix is
    sum_b m_b k_lin Jv_b^T Jv_b + k_ang Jw_b^T I_b Jw_b (Jacobians at each body's centre of
    mass); MuJoCo gets its diagonal at the home pose, added to the joints' own damping.
    """
    k = {
        b.name: (-math.log1p(-b.linear_damping), -math.log1p(-b.angular_damping))
        for b in d.bodies.values()
    }
    if not any(a or w for a, w in k.values()):
        return
    m = _compiled(spec, d)
    data = mujoco.MjData(m)
    closure = loops.closure(d)
    home = closure.q_full0 if closure is not None else np.array([j.home for j in d.actuated])
    tree = [j.name for j in d.joints if j.movable]
    for name, q in zip(tree, home, strict=True):
        data.qpos[m.joint(name).qposadr[0]] = q
    mujoco.mj_forward(m, data)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    extra = np.zeros(m.nv)
    for name, (k_lin, k_ang) in k.items():
        if (k_lin or k_ang) and d.bodies[name].mass > 0:
            b = m.body(name).id
            mujoco.mj_jacBodyCom(m, data, jacp, jacr, b)
            R = data.ximat[b].reshape(3, 3)
            inertia = R @ np.diag(m.body_inertia[b]) @ R.T
            extra += k_lin * m.body_mass[b] * np.sum(jacp**2, axis=0)
            extra += k_ang * np.einsum("ij,ik,kj->j", jacr, inertia, jacr)
    for name in tree:
        joint = spec.joint(name)
        damping = np.array(joint.damping, dtype=float)  # MuJoCo 4: [linear, ...]
        damping[0] += extra[m.joint(name).dofadr[0]]
        joint.damping = damping


def load_scene(path: str) -> list[dict]:
    """Objects of a scene YAML file (`objects:` list of dicts); [] for an empty path."""
    if not path:
        return []
    try:
        with open(path) as f:
            doc = yaml.safe_load(f) or {}
    except OSError as exc:
        raise ValueError(f"scene {path}: {exc.strerror or exc}") from None
    objects = doc.get("objects", []) if isinstance(doc, dict) else None
    if not isinstance(objects, list) or not all(isinstance(o, dict) for o in objects):
        raise ValueError(f"{path}: 'objects' must be a list of object dicts")
    return objects


def add_scene(spec: mujoco.MjSpec, objects) -> None:
    """Add scene objects: each a dict with `name`, `type` (box), `size` (3,) full extents [m],
    `mass` [kg] (0: static), `position` (3,), `orientation` (r, p, y) [rad], `friction`."""
    for obj in objects:
        pos = np.asarray(obj.get("position", (0, 0, 0)), dtype=float)
        R = pin.rpy.rpyToMatrix(*obj.get("orientation", (0, 0, 0)))
        mass = float(obj.get("mass", 0.0))
        body = spec.worldbody.add_body(name=obj["name"], pos=pos, quat=quaternion_wxyz(R))
        if mass > 0:
            body.add_freejoint(name=f"{obj['name']}_free")
        half = np.asarray(obj["size"], dtype=float) / 2.0
        geom = body.add_geom(
            name=f"{obj['name']}_geom",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=half,
            contype=SCENE_CONTYPE,
            conaffinity=SCENE_CONAFFINITY,
            friction=[float(obj.get("friction", 0.5)), 0.005, 0.0001],
            rgba=list(obj.get("rgba", (0.6, 0.4, 0.3, 1.0))),
        )
        if mass > 0:
            geom.mass = mass
            body.explicitinertial = True
            body.mass = mass
            # Explicit centre: unset, MjSpec compiles it to the body position (an offset COM).
            body.ipos, body.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
            body.inertia = np.diag(geometry.box_inertia(mass, 2 * half))
