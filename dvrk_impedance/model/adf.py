"""Reader of AMBF description files (ADF YAML) into a validated, engine-neutral description.

Semantics follow AMBF: each `BODY x` block is a rigid body, each `JOINT a-b` block connects a
parent body to a child body. Pivots and axes are given in each body's own frame; the child is
placed so that its pivot meets the parent pivot and its axis is turned onto the parent axis by
the shortest rotation, then rotated by `offset + q` about that axis. A joint whose child already
has a parent closes a kinematic loop (the MTM parallelogram). A body of zero mass is static.

Extensions of ours (ignored by AMBF): joint `max effort` [N m or N], joint `armature`
[kg m^2], joint `home` [rad or m], top-level `end effector {body, position, orientation}`.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
SHAPES = ("box", "sphere", "cylinder", "capsule", "cone")


class DescriptionError(ValueError):
    """A robot description that cannot be used: names the file, the block and the key."""

    def __init__(self, path, block, key, problem):
        self.path, self.block, self.key = str(path), block, key
        where = f"{self.path}: {block}" + (f": '{key}'" if key else "")
        super().__init__(f"{where}: {problem}")


@dataclass
class Shape:
    """A collision primitive in the body frame. size: box full extents (3,) [m];
    sphere (radius,); cylinder/capsule/cone (radius, height) along the local z axis."""

    kind: str
    size: np.ndarray
    pose: np.ndarray  # (4,4) shape frame in the body frame


@dataclass
class Body:
    name: str
    key: str  # the block name, e.g. "BODY Top Panel"
    mass: float  # [kg]; 0 means static
    com: np.ndarray  # (3,) centre of mass in the body frame [m]
    inertia: np.ndarray  # (3,3) inertia about the com, body axes [kg m^2]
    inertia_source: str  # "given", "mesh <file>", "mesh AABB <file>", "shape <kind>", "none"
    location: np.ndarray  # (4,4) designed pose in the world (used for the root)
    shapes: list[Shape] = field(default_factory=list)
    mesh: Path | None = None
    friction: float = 0.5
    restitution: float = 0.0


@dataclass
class Joint:
    name: str
    key: str
    parent: str  # body name
    child: str
    type: str  # one of JOINT_TYPES
    parent_pivot: np.ndarray  # (3,) in the parent frame [m]
    parent_axis: np.ndarray  # (3,) unit, parent frame
    child_pivot: np.ndarray  # (3,) in the child frame [m]
    child_axis: np.ndarray  # (3,) unit, child frame
    offset: float  # [rad]
    limits: tuple[float, float]  # [low, high] rad or m (-inf, inf when unlimited)
    damping: float  # [N m s/rad]
    passive: bool
    effort_limit: float  # [N m]; inf when not given
    armature: float  # [kg m^2]
    home: float
    role: str = ""  # "actuated", "passive", "fixed", "loop"
    controller: tuple[float, float, float] | None = None  # AMBF's joint PID (P, I, D) if given

    # Derived at parse time; `axis` may be re-aligned for loops (see align_loop_axes).
    placement: np.ndarray = field(default=None, repr=False)  # (4,4) child in parent at q = 0
    axis: np.ndarray = field(default=None, repr=False)  # (3,) unit joint axis, child frame
    axis_correction: float = 0.0  # [rad] how far align_loop_axes turned the axis

    def __post_init__(self):
        R = rotation_between(self.child_axis, self.parent_axis)
        if self.type != "fixed":
            R = axis_angle(self.parent_axis, self.offset) @ R
        self.placement = transform(R, self.parent_pivot - R @ self.child_pivot)
        self.axis = self.child_axis.copy()

    @property
    def movable(self) -> bool:
        return self.type != "fixed"

    def child_in_parent(self, q: float) -> np.ndarray:
        """(4,4) pose of the child frame in the parent frame at joint position q: a rotation
        (or translation) by q about `axis` through the child pivot, after `placement`."""
        if not self.movable or q == 0.0:
            return self.placement.copy()
        if self.type == "prismatic":
            motion = transform(np.eye(3), self.axis * q)
        else:
            R = axis_angle(self.axis, q)
            motion = transform(R, self.child_pivot - R @ self.child_pivot)
        return self.placement @ motion


@dataclass
class Description:
    """A parsed ADF file: bodies, the spanning tree of joints and the loop-closing joints."""

    path: Path
    name: str
    namespace: str
    gravity: np.ndarray  # (3,) in the world frame [m/s^2]
    bodies: dict[str, Body]
    joints: list[Joint]  # tree joints, parents before children (depth first)
    loops: list[Joint]  # loop-closing joints
    root: str
    ee_body: str
    ee_offset: np.ndarray  # (4,4) end-effector frame in the ee body frame
    ignored_bodies: list[str] = field(default_factory=list)  # not connected to the robot

    @property
    def actuated(self) -> list[Joint]:
        return [j for j in self.joints if j.role == "actuated"]

    def parent_joint(self, body: str) -> Joint | None:
        return next((j for j in self.joints if j.child == body), None)


# --- small rotation helpers (numpy only) ---------------------------------------------------


def transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """R = Rz(y) Ry(p) Rx(r), the fixed-axis roll-pitch-yaw AMBF uses."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Opposite vectors: half a turn about any axis normal to a.
        n = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(n) < 1e-6:
            n = np.cross(a, [0.0, 1.0, 0.0])
        return axis_angle(n / np.linalg.norm(n), math.pi)
    return axis_angle(v / s, math.atan2(s, c))


# --- inertia from geometry ----------------------------------------------------------------


def read_stl(path: Path) -> np.ndarray:
    """Triangles of an STL file (binary or ASCII) as (n, 3, 3) [file units]."""
    data = path.read_bytes()
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * n:
            rec = np.frombuffer(
                data,
                dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                count=n,
                offset=84,
            )
            return rec["v"].astype(float)
    text = data.decode("ascii", errors="replace")
    verts = [
        [float(x) for x in line.split()[1:4]]
        for line in text.splitlines()
        if line.strip().startswith("vertex")
    ]
    if not verts or len(verts) % 3:
        raise ValueError(f"{path}: not a readable STL file")
    return np.asarray(verts, dtype=float).reshape(-1, 3, 3)


def mesh_inertia(triangles: np.ndarray, mass: float):
    """Solid-body (uniform density) centroid (3,) and inertia about it (3,3) of a closed mesh,
    by signed tetrahedra; None when the mesh is not closed enough to have a volume."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))  # 6 x signed tetra volumes
    volume = vol6.sum() / 6.0
    if volume < 0:  # inward-facing normals throughout: same solid, opposite winding
        vol6, volume = -vol6, -volume
    extent = np.ptp(triangles.reshape(-1, 3), axis=0)
    if volume <= 1e-3 * float(np.prod(np.maximum(extent, 1e-9))):
        return None
    centroid = (vol6[:, None] * (a + b + c)).sum(axis=0) / (24.0 * volume)
    # Second moments of each tetra (origin, a, b, c): sum over vertex pairs.
    s = a + b + c
    second = np.einsum("i,ij,ik->jk", vol6, s, s) + np.einsum("i,ij,ik->jk", vol6, a, a)
    second += np.einsum("i,ij,ik->jk", vol6, b, b) + np.einsum("i,ij,ik->jk", vol6, c, c)
    second /= 120.0  # = integral of r r^T dV
    density = mass / volume
    C = density * second - mass * np.outer(centroid, centroid)
    inertia = np.trace(C) * np.eye(3) - C
    return centroid, inertia


def box_inertia(mass: float, extents) -> np.ndarray:
    x, y, z = extents
    return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


def shape_inertia(shape: Shape, mass: float) -> np.ndarray:
    """Inertia (3,3) about the shape's own centre, in the shape frame."""
    if shape.kind == "box":
        return box_inertia(mass, shape.size)
    if shape.kind == "sphere":
        return 0.4 * mass * shape.size[0] ** 2 * np.eye(3)
    r, h = shape.size
    if shape.kind == "cylinder":
        ixx = mass * (3 * r * r + h * h) / 12.0
        return np.diag([ixx, ixx, 0.5 * mass * r * r])
    if shape.kind == "cone":  # about its centroid, h/4 above the base
        ixx = mass * (3.0 / 20.0 * r * r + 3.0 / 80.0 * h * h)
        return np.diag([ixx, ixx, 0.3 * mass * r * r])
    # capsule: cylinder plus two hemispheres, mass shared by volume
    vc, vs = math.pi * r * r * h, 4.0 / 3.0 * math.pi * r**3
    mc, ms = mass * vc / (vc + vs), mass * vs / (vc + vs)
    ixx = mc * (3 * r * r + h * h) / 12.0 + ms * (0.4 * r * r + h * h / 4.0 + 3.0 * h * r / 8.0)
    return np.diag([ixx, ixx, 0.5 * mc * r * r + 0.4 * ms * r * r])


def shift_inertia(inertia: np.ndarray, mass: float, d: np.ndarray) -> np.ndarray:
    """Parallel-axis theorem: inertia about a point displaced by d from the centre of mass."""
    return inertia + mass * (float(d @ d) * np.eye(3) - np.outer(d, d))


# --- YAML reading -------------------------------------------------------------------------


_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


class _Reader:
    """Typed access to one block, every error naming the file, the block and the key."""

    def __init__(self, path: Path, block: str, node):
        if not isinstance(node, dict):
            raise DescriptionError(
                path, block, None, f"expected a mapping, got {type(node).__name__}"
            )
        self.path, self.block, self.node = path, block, node

    def error(self, key, problem):
        return DescriptionError(self.path, self.block, key, problem)

    def has(self, key):
        return self.node.get(key) is not None

    def number(self, key, default=None, *, node=None, label=None):
        node = self.node if node is None else node
        label = label or key
        value = node.get(key, default) if isinstance(node, dict) else None
        if value is None:
            if default is None:
                raise self.error(label, "missing (a number is required)")
            value = default
        if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
            value = float(value)  # YAML 1.1 reads "4e-05" as a string; yaml-cpp (AMBF) does not
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(label, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.error(label, f"expected a finite number, got {value!r}")
        return float(value)

    def vector(self, key, names=("x", "y", "z"), default=None):
        node = self.node.get(key)
        if node is None:
            if default is None:
                raise self.error(key, f"missing (expected {{{', '.join(names)}}})")
            return np.array(default, dtype=float)
        if not isinstance(node, dict):
            raise self.error(key, f"expected a mapping {{{', '.join(names)}}}, got {node!r}")
        return np.array([self.number(n, 0.0, node=node, label=f"{key}.{n}") for n in names])

    def axis(self, key):
        a = self.vector(key)
        n = np.linalg.norm(a)
        if n < 1e-9:
            raise self.error(key, f"axis has zero length: {a.tolist()}")
        return a / n

    def pose(self, key):
        """(4,4) from a {position, orientation {r, p, y}} block; identity when absent."""
        node = self.node.get(key)
        if node is None:
            return np.eye(4)
        sub = _Reader(self.path, f"{self.block}: {key}", node)
        p = sub.vector("position", default=(0.0, 0.0, 0.0))
        rpy = sub.vector("orientation", names=("r", "p", "y"), default=(0.0, 0.0, 0.0))
        return transform(rpy_matrix(*rpy), p)

    def body_ref(self, key):
        ref = self.node.get(key)
        if not isinstance(ref, str) or not ref.strip():
            raise self.error(key, f"expected a body reference 'BODY <name>', got {ref!r}")
        return ref.strip()


def _block_key(kind: str, ref: str) -> str:
    ref = ref.strip()
    return ref if ref.startswith(kind + " ") else f"{kind} {ref}"


def _resolve_mesh(path: Path, top: dict, mesh: str) -> Path | None:
    """High-resolution mesh if present, else the low-resolution one, else None."""
    for key in ("high resolution path", "low resolution path"):
        folder = top.get(key)
        if isinstance(folder, str):
            candidate = (path.parent / folder / mesh).resolve()
            if candidate.is_file():
                return candidate
    candidate = (path.parent / mesh).resolve()
    return candidate if candidate.is_file() else None


def _read_body(path: Path, top: dict, key: str, node) -> Body:
    r = _Reader(path, key, node)
    name = node.get("name", key[len("BODY ") :]) if isinstance(node, dict) else None
    if not isinstance(name, str) or not name.strip():
        raise r.error("name", f"expected a non-empty string, got {name!r}")
    mass = r.number("mass")
    if mass < 0:
        raise r.error("mass", f"must be >= 0, got {mass}")
    scale = r.number("scale", 1.0)
    location = r.pose("location")
    inertial = r.pose("inertial offset")

    shapes = []
    if r.has("shape"):
        kind = str(node["shape"]).lower()
        if kind not in SHAPES:
            raise r.error("shape", f"unknown shape {node['shape']!r}; expected one of {SHAPES}")
        geom = _Reader(path, f"{key}: geometry", node.get("geometry") or {})
        if kind == "box":
            size = np.array([geom.number(n) for n in ("x", "y", "z")]) * scale
        elif kind == "sphere":
            size = np.array([geom.number("radius")]) * scale
        else:
            size = np.array([geom.number("radius"), geom.number("height")]) * scale
            axis = str((node.get("geometry") or {}).get("axis", "z")).lower()
            if axis not in ("x", "y", "z"):
                raise geom.error("axis", f"expected x, y or z, got {axis!r}")
        if np.any(size <= 0):
            raise r.error("geometry", f"sizes must be > 0, got {size.tolist()}")
        pose = r.pose("shape offset")
        if kind in ("cylinder", "capsule", "cone"):
            turn = {
                "x": rpy_matrix(0, math.pi / 2, 0),
                "y": rpy_matrix(-math.pi / 2, 0, 0),
                "z": np.eye(3),
            }
            pose = pose @ transform(turn[axis], np.zeros(3))
        shapes.append(Shape(kind, size, pose))

    mesh = None
    if isinstance(node.get("mesh"), str):
        mesh = _resolve_mesh(path, top, node["mesh"])

    com = inertial[:3, 3].copy() if r.has("inertial offset") else None
    inertia, source = None, "none"
    if r.has("inertia"):
        sub = _Reader(path, f"{key}: inertia", node["inertia"])
        principal = np.array([sub.number(n) for n in ("ix", "iy", "iz")])
        if np.any(principal < 0):
            raise r.error("inertia", f"principal moments must be >= 0, got {principal.tolist()}")
        if np.any(principal > 0):  # AMBF treats an all-zero inertia as "estimate it"
            a, b, c = principal
            if a > b + c + 1e-12 or b > a + c + 1e-12 or c > a + b + 1e-12:
                raise r.error(
                    "inertia", f"moments {principal.tolist()} violate the triangle inequality"
                )
            Ri = inertial[:3, :3]
            inertia, source = Ri @ np.diag(principal) @ Ri.T, "given"
    if inertia is None and mass > 0:
        if mesh is not None:
            tri = read_stl(mesh) * scale
            solid = mesh_inertia(tri, mass)
            if solid is not None:
                centroid, inertia = solid
                source = f"mesh {mesh.name}"
            else:  # open mesh: Bullet's own approximation, the bounding box
                lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
                centroid, inertia = (lo + hi) / 2, box_inertia(mass, hi - lo)
                source = f"mesh AABB {mesh.name}"
        elif shapes:
            s = shapes[0]
            centroid = s.pose[:3, 3].copy()
            if s.kind == "cone":
                centroid = centroid + s.pose[:3, 2] * (s.size[1] / 4.0 - s.size[1] / 2.0)
            inertia = s.pose[:3, :3] @ shape_inertia(s, mass) @ s.pose[:3, :3].T
            source = f"shape {s.kind}"
        else:
            raise r.error("inertia", "missing, and there is no mesh or shape to compute it from")
        if com is None:
            com = centroid
        else:  # the given centre of mass wins; the inertia is taken about it
            inertia = shift_inertia(inertia, mass, com - centroid)
    if com is None:
        com = np.zeros(3)
    if inertia is None:
        inertia = np.zeros((3, 3))

    friction = node.get("friction") or {}
    mu = r.number("static", 0.5, node=friction, label="friction.static") if friction else 0.5
    return Body(
        name=name.strip(),
        key=key,
        mass=mass,
        com=com,
        inertia=inertia,
        inertia_source=source,
        location=location,
        shapes=shapes,
        mesh=mesh,
        friction=mu,
        restitution=r.number("restitution", 0.0),
    )


def _read_joint(path: Path, key: str, node, bodies_by_key: dict[str, Body]) -> Joint:
    r = _Reader(path, key, node)
    name = node.get("name", key[len("JOINT ") :])
    if not isinstance(name, str) or not name.strip():
        raise r.error("name", f"expected a non-empty string, got {name!r}")
    ends = []
    for end in ("parent", "child"):
        ref = _block_key("BODY", r.body_ref(end))
        if ref not in bodies_by_key:
            raise r.error(
                end, f"body {ref!r} is not defined (no '{ref}:' block listed in 'bodies')"
            )
        ends.append(bodies_by_key[ref])
    parent, child = ends
    if parent is child:
        raise r.error("child", f"joint connects {parent.key!r} to itself")
    jtype = str(node.get("type", "revolute")).lower()
    if jtype not in JOINT_TYPES:
        raise r.error(
            "type", f"unknown joint type {node.get('type')!r}; expected one of {JOINT_TYPES}"
        )
    limits = (-math.inf, math.inf)
    if r.has("joint limits") and jtype in ("revolute", "prismatic"):
        sub = _Reader(path, f"{key}: joint limits", node["joint limits"])
        limits = (sub.number("low"), sub.number("high"))
        if limits[0] >= limits[1]:
            raise r.error("joint limits", f"low {limits[0]} must be below high {limits[1]}")
    effort = r.number("max effort", math.inf) if r.has("max effort") else math.inf
    if effort <= 0:
        raise r.error("max effort", f"must be > 0, got {effort}")
    armature = r.number("armature", 0.0)
    if armature < 0:
        raise r.error("armature", f"must be >= 0, got {armature}")
    damping = r.number("damping", 0.0)
    if damping < 0:
        raise r.error("damping", f"must be >= 0, got {damping}")
    passive = node.get("passive", False)
    if not isinstance(passive, bool):
        raise r.error("passive", f"expected true or false, got {passive!r}")
    return Joint(
        name=name.strip(),
        key=key,
        parent=parent.name,
        child=child.name,
        type=jtype,
        parent_pivot=r.vector("parent pivot", default=(0, 0, 0)) * 1.0,
        parent_axis=r.axis("parent axis") if r.has("parent axis") else np.array([0.0, 0.0, 1.0]),
        child_pivot=r.vector("child pivot", default=(0, 0, 0)),
        child_axis=r.axis("child axis") if r.has("child axis") else np.array([0.0, 0.0, 1.0]),
        offset=r.number("offset", 0.0),
        limits=limits,
        damping=damping,
        passive=passive,
        effort_limit=effort,
        armature=armature,
        home=r.number("home", 0.0),
        controller=_read_controller(path, key, node),
    )


def _read_controller(path: Path, key: str, node) -> tuple[float, float, float] | None:
    """A joint's `controller {P, I, D}` (the gains AMBF's position/velocity commands use)."""
    if "controller" not in node:
        return None
    sub = _Reader(path, f"{key}: controller", node["controller"])
    gains = tuple(sub.number(k, 0.0) for k in ("P", "I", "D"))
    for k, g in zip("PID", gains, strict=True):
        if g < 0:
            raise sub.error(k, f"must be >= 0, got {g}")
    return gains


def _listed(path: Path, top: dict, kind: str) -> list[str]:
    """Block keys listed under `bodies:` or `joints:`, each checked to have its block."""
    plural = {"BODY": "bodies", "JOINT": "joints"}[kind]
    items = top.get(plural)
    if items is None:
        if kind == "JOINT":
            return []
        raise DescriptionError(path, "top level", plural, "missing")
    if not isinstance(items, list):
        raise DescriptionError(path, "top level", plural, f"expected a list, got {items!r}")
    keys = []
    for item in items:
        if not isinstance(item, str):
            raise DescriptionError(
                path, "top level", plural, f"expected '{kind} <name>', got {item!r}"
            )
        k = _block_key(kind, item)
        if k in keys:
            raise DescriptionError(path, "top level", plural, f"duplicate entry {k!r}")
        if k not in top:
            raise DescriptionError(
                path, k, None, f"listed in '{plural}' but there is no '{k}:' block"
            )
        keys.append(k)
    return keys


def parse(path, *, gravity=None) -> Description:
    """Read and validate an ADF file. gravity: (3,) [m/s^2] overrides the file's `gravity`."""
    path = Path(path)
    if not path.is_file():
        raise DescriptionError(path, "file", None, "no such file")
    try:
        top = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
    except yaml.YAMLError as exc:
        raise DescriptionError(path, "YAML", None, str(exc).replace("\n", " ")) from None
    if not isinstance(top, dict):
        raise DescriptionError(
            path, "top level", None, "expected a mapping with 'bodies' and 'joints'"
        )
    reader = _Reader(path, "top level", top)

    bodies_by_key = {k: _read_body(path, top, k, top[k]) for k in _listed(path, top, "BODY")}
    bodies: dict[str, Body] = {}
    for b in bodies_by_key.values():
        if b.name in bodies:
            raise DescriptionError(
                path, b.key, "name", f"duplicate body name {b.name!r} (also {bodies[b.name].key!r})"
            )
        bodies[b.name] = b
    joints = [_read_joint(path, k, top[k], bodies_by_key) for k in _listed(path, top, "JOINT")]
    names = {}
    for j in joints:
        if j.name in names:
            raise DescriptionError(
                path, j.key, "name", f"duplicate joint name {j.name!r} (also {names[j.name]!r})"
            )
        names[j.name] = j.key

    tree, loops, root, ignored = _spanning_tree(path, bodies, joints)
    for j in tree:
        j.role = "fixed" if not j.movable else ("passive" if j.passive else "actuated")
        if j.movable and bodies[j.child].mass <= 0:
            raise DescriptionError(
                path,
                bodies[j.child].key,
                "mass",
                f"moving body (child of {j.key!r}) has mass {bodies[j.child].mass}; "
                "AMBF would make it static",
            )
    for j in loops:
        j.role = "loop"
        if j.type not in ("revolute", "continuous"):
            raise DescriptionError(
                path, j.key, "type", f"a loop-closing joint must be revolute, got {j.type!r}"
            )
    if not any(j.role == "actuated" for j in tree):
        raise DescriptionError(path, "joints", None, "no actuated (non-passive, movable) joint")

    _align_loop_axes(path, root, tree, loops)

    g = (
        np.asarray(gravity, dtype=float)
        if gravity is not None
        else reader.vector("gravity", default=(0, 0, -9.81))
    )
    namespace = top.get("namespace", "")
    ee_body, ee_offset = _end_effector(path, top, bodies, tree, root)
    return Description(
        path=path,
        name=path.stem,
        namespace=namespace if isinstance(namespace, str) else "",
        gravity=g,
        bodies={n: bodies[n] for n in _tree_order(root, tree)},
        joints=tree,
        loops=loops,
        root=root,
        ee_body=ee_body,
        ee_offset=ee_offset,
        ignored_bodies=ignored,
    )


LOOP_AXIS_TOLERANCE = math.radians(5.0)


def _align_loop_axes(path, root, tree, loops):
    """Make the passive joint axes of each loop exactly parallel to its actuated joint's.

    ADF exporters round axes to 4 decimals, so a planar parallelogram arrives with axes a few
    milliradians apart: as a spatial mechanism it could then only close at one pose. Axes
    further apart than LOOP_AXIS_TOLERANCE mean the loop cannot close at all.
    """
    R = {root: np.eye(3)}
    for j in tree:
        R[j.child] = R[j.parent] @ j.placement[:3, :3]
    parent_of = {j.child: j for j in tree}

    def chain(body):
        joints = []
        while body in parent_of:
            joints.append(parent_of[body])
            body = parent_of[body].parent
        return joints

    for loop in loops:
        a, b = chain(loop.parent), chain(loop.child)
        shared = {id(j) for j in a} & {id(j) for j in b}
        inside = [j for j in a + b if id(j) not in shared and j.movable]
        if not any(j.passive for j in inside):
            raise DescriptionError(
                path, loop.key, "parent", "the loop cannot close: it has no passive joint to move"
            )
        ref_joint = next((j for j in inside if not j.passive), inside[0])
        ref = R[ref_joint.child] @ ref_joint.axis
        axes = [(j, R[j.child] @ j.axis, "child axis") for j in inside]
        axes += [
            (loop, R[loop.parent] @ loop.parent_axis, "parent axis"),
            (loop, R[loop.child] @ loop.child_axis, "child axis"),
        ]
        for j, w, key in axes:
            c = float(w @ ref)
            angle = math.acos(min(1.0, abs(c)))
            if angle > LOOP_AXIS_TOLERANCE:
                raise DescriptionError(
                    path,
                    j.key,
                    key,
                    f"the loop closed by {loop.key!r} cannot close: this axis is "
                    f"{math.degrees(angle):.1f} deg "
                    f"from the axis of {ref_joint.key!r} (a planar loop needs parallel axes)",
                )
            if j.passive and j is not loop:
                j.axis = R[j.child].T @ (ref if c > 0 else -ref)
                j.axis_correction = angle


def _tree_order(root: str, tree: list[Joint]) -> list[str]:
    order, stack = [], [root]
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(reversed([j.child for j in tree if j.parent == b]))
    return order


def _spanning_tree(path, bodies, joints):
    """Split joints into a spanning tree and loop-closing joints.

    Actuated joints are placed first so that a loop is always closed by a passive joint, as in
    AMBF's MTM where the parallelogram's passive joints follow the actuated elbow.
    """
    parent_of: dict[str, Joint] = {}
    tree, loops = [], []

    def ancestors(body):
        seen = []
        while body in parent_of:
            body = parent_of[body].parent
            seen.append(body)
        return seen

    for j in sorted(joints, key=lambda j: j.passive or not j.movable):
        if j.child in parent_of or j.child in ancestors(j.parent) or j.child == j.parent:
            loops.append(j)
        else:
            parent_of[j.child] = j
            tree.append(j)
    roots = [b for b in bodies if b not in parent_of]

    # The robot is the connected component with the most joints; the rest is scenery.
    def component(root):
        return _tree_order(root, tree)

    sizes = {r: len(component(r)) for r in roots}
    root = max(roots, key=lambda r: (sizes[r], -roots.index(r)))
    members = set(component(root))
    tree = [j for j in tree if j.child in members]
    for j in loops:
        for end in (j.parent, j.child):
            if end not in members:
                raise DescriptionError(
                    path,
                    j.key,
                    "parent" if end == j.parent else "child",
                    f"closes a loop to body {end!r}, which is not connected to {root!r}",
                )
    ordered = []
    for b in _tree_order(root, tree):
        if b in parent_of and b != root:
            ordered.append(parent_of[b])
    return ordered, loops, root, [b for b in bodies if b not in members]


def _end_effector(path, top, bodies, tree, root):
    node = top.get("end effector")
    if node is not None:
        r = _Reader(path, "end effector", node)
        ref = node.get("body")
        name = ref[len("BODY ") :] if isinstance(ref, str) and ref.startswith("BODY ") else ref
        if name not in bodies:
            raise r.error("body", f"unknown body {ref!r}")
        return name, r.pose("offset") if r.has("offset") else transform(
            rpy_matrix(*r.vector("orientation", ("r", "p", "y"), (0, 0, 0))),
            r.vector("position", default=(0, 0, 0)),
        )

    # Default: the body at the end of the chain with the most actuated joints.
    def depth(body):
        n = 0
        while True:
            j = next((j for j in tree if j.child == body), None)
            if j is None:
                return n
            n += j.role == "actuated" or (j.movable and not j.passive)
            body = j.parent

    order = _tree_order(root, tree)
    best = max(order, key=lambda b: (depth(b), -order.index(b)))
    return best, np.eye(4)
