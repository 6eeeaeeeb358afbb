"""Reader of AMBF description files (ADF YAML) into a validated, engine-neutral description
(`mechanism.Description`): every error names the file, the block and the key.

Joint types: revolute (hinge), continuous, prismatic (slider), fixed, p2p (a point constraint
closing a loop), linear spring (spring) and torsion spring (torsional / angular spring): a
prismatic or revolute joint with `stiffness` (default 0), `damping` and `equilibrium point`
(default the middle of the joint limits). Body `damping {linear, angular}` is Bullet's fraction
of velocity lost per second. `gravity` is {x, y, z} or a number g meaning (0, 0, -g).

Extensions of ours (ignored by AMBF): joint `max effort` [N m or N], joint `armature`
[kg m^2], joint `home` [rad or m], top-level `end effector {body, position, orientation}`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

from dvrk_impedance.model import geometry
from dvrk_impedance.model.blocks import Reader, UniqueKeyLoader
from dvrk_impedance.model.loops import closure
from dvrk_impedance.model.mechanism import (
    SHAPES,
    TYPE_NAMES,
    Body,
    Description,
    DescriptionError,
    Joint,
    Shape,
    default_end_effector,
    settle_loops,
    spanning_tree,
    transform,
    tree_order,
)

__all__ = ["parse", "Description", "DescriptionError", "Body", "Joint", "Shape"]


def _block_key(kind: str, ref: str) -> str:
    ref = ref.strip()
    return ref if ref.startswith(kind + " ") else f"{kind} {ref}"


def _resolve_mesh(r: Reader, top: dict, mesh: str) -> Path:
    """High-resolution mesh if present, else the low-resolution one, else beside the file."""
    tried = []
    for key in ("high resolution path", "low resolution path"):
        folder = top.get(key)
        if isinstance(folder, str):
            tried.append((r.path.parent / folder / mesh).resolve())
    tried.append((r.path.parent / mesh).resolve())
    for candidate in tried:
        if candidate.is_file():
            return candidate
    raise r.error("mesh", f"mesh file {mesh!r} not found; looked for {[str(t) for t in tried]}")


def _read_shapes(r: Reader, node: dict, scale: float) -> list[Shape]:
    if not r.has("shape"):
        return []
    kind = str(node["shape"]).lower()
    if kind not in SHAPES:
        raise r.error("shape", f"unknown shape {node['shape']!r}; expected one of {SHAPES}")
    geom = Reader(r.path, f"{r.block}: geometry", node.get("geometry") or {})
    axis = "z"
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
            "x": pin.rpy.rpyToMatrix(0, math.pi / 2, 0),
            "y": pin.rpy.rpyToMatrix(-math.pi / 2, 0, 0),
            "z": np.eye(3),
        }
        pose = pose @ transform(turn[axis], np.zeros(3))
    return [Shape(kind, size, pose)]


def _given_inertia(r: Reader, node: dict, inertial: np.ndarray):
    """The `inertia {ix, iy, iz}` block turned to body axes, or None (absent or all zero)."""
    if not r.has("inertia"):
        return None
    sub = Reader(r.path, f"{r.block}: inertia", node["inertia"])
    principal = np.array([sub.number(n) for n in ("ix", "iy", "iz")])
    if np.any(principal < 0):
        raise r.error("inertia", f"principal moments must be >= 0, got {principal.tolist()}")
    if not np.any(principal > 0):  # AMBF treats an all-zero inertia as "estimate it"
        return None
    a, b, c = principal
    if a > b + c + 1e-12 or b > a + c + 1e-12 or c > a + b + 1e-12:
        raise r.error("inertia", f"moments {principal.tolist()} violate the triangle inequality")
    Ri = inertial[:3, :3]
    return Ri @ np.diag(principal) @ Ri.T


MISSING = "missing"  # inertia_source of a body with mass, no inertia and nothing to compute it


def _estimated_inertia(mass, mesh, scale, shapes):
    """(centroid, inertia about it, source) from the mesh, else the first shape, else
    (zeros, MISSING)."""
    if mesh is not None:
        tri = geometry.read_stl(mesh) * scale
        solid = geometry.mesh_inertia(tri, mass)
        if solid is not None:
            return (*solid, f"mesh {mesh.name}")
        # Open mesh: Bullet's own approximation, the bounding box.
        lo, hi = geometry.mesh_bounds(tri)
        return (lo + hi) / 2, geometry.box_inertia(mass, hi - lo), f"mesh AABB {mesh.name}"
    if shapes:
        s = shapes[0]
        R = s.pose[:3, :3]
        inertia = R @ geometry.shape_inertia(s, mass) @ R.T
        return geometry.shape_centroid(s), inertia, f"shape {s.kind}"
    # Needed only if the body moves: the root (e.g. `world`) is the fixed base (see parse).
    return np.zeros(3), np.zeros((3, 3)), MISSING


def _read_body(path: Path, top: dict, key: str, node) -> Body:
    r = Reader(path, key, node)
    name = node.get("name", key[len("BODY ") :]) if isinstance(node, dict) else None
    if not isinstance(name, str) or not name.strip():
        raise r.error("name", f"expected a non-empty string, got {name!r}")
    mass = r.number("mass", minimum=0.0)
    scale = r.number("scale", 1.0)
    location = r.pose("location")
    inertial = r.pose("inertial offset")
    shapes = _read_shapes(r, node, scale)
    mesh = None
    if isinstance(node.get("mesh"), str) and node["mesh"].strip():  # '': no geometry
        mesh = _resolve_mesh(r, top, node["mesh"])

    com = inertial[:3, 3].copy() if r.has("inertial offset") else None
    inertia = _given_inertia(r, node, inertial)
    source = "none" if inertia is None else "given"
    if inertia is None and mass > 0:
        centroid, inertia, source = _estimated_inertia(mass, mesh, scale, shapes)
        if com is None:
            com = centroid
        else:  # the given centre of mass wins; the inertia is taken about it
            inertia = geometry.shift_inertia(inertia, mass, com - centroid)
    if com is None:
        com = np.zeros(3)
    if inertia is None:
        inertia = np.zeros((3, 3))

    friction = node.get("friction") or {}
    mu = r.number("static", 0.5, node=friction, label="friction.static") if friction else 0.5
    linear, angular = _body_damping(r, node)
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
        linear_damping=linear,
        angular_damping=angular,
    )


def _body_damping(r: Reader, node: dict) -> tuple[float, float]:
    """Bullet's (linear, angular) damping: fractions of velocity lost per second, in [0, 1)."""
    block = node.get("damping")
    if block is None:
        return 0.0, 0.0
    if not isinstance(block, dict):
        raise r.error("damping", f"expected a mapping {{linear, angular}}, got {block!r}")
    values = []
    for k in ("linear", "angular"):
        d = r.number(k, 0.0, node=block, label=f"damping.{k}")
        if not 0.0 <= d < 1.0:
            raise r.error(f"damping.{k}", f"must be in [0, 1) (a fraction per second), got {d}")
        values.append(d)
    return values[0], values[1]


def _read_joint(path: Path, key: str, node, bodies_by_key: dict[str, Body]) -> Joint:
    r = Reader(path, key, node)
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
    declared = " ".join(str(node.get("type", "revolute")).lower().split())
    if declared not in TYPE_NAMES:
        raise r.error(
            "type",
            f"unknown joint type {node.get('type')!r}; expected one of {list(TYPE_NAMES)}",
        )
    jtype, spring = TYPE_NAMES[declared]
    limits = (-math.inf, math.inf)
    if r.has("joint limits") and jtype in ("revolute", "prismatic"):
        sub = Reader(path, f"{key}: joint limits", node["joint limits"])
        limits = (sub.number("low"), sub.number("high"))
        if limits[0] >= limits[1]:
            raise r.error("joint limits", f"low {limits[0]} must be below high {limits[1]}")
    stiffness, equilibrium = _spring(r, limits) if spring else (0.0, 0.0)
    effort = r.number("max effort", math.inf) if r.has("max effort") else math.inf
    if effort <= 0:
        raise r.error("max effort", f"must be > 0, got {effort}")
    armature = r.number("armature", 0.0, minimum=0.0)
    damping = r.number("damping", 0.0, minimum=0.0)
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
        offset=r.number("offset" if r.has("offset") else "child offset", 0.0),
        limits=limits,
        damping=damping,
        passive=passive,
        effort_limit=effort,
        armature=armature,
        home=r.number("home", 0.0),
        stiffness=stiffness,
        equilibrium=equilibrium,
        declared_type=declared,
        controller=_controller(path, key, node),
    )


def _controller(path: Path, key: str, node) -> tuple[float, float, float] | None:
    """A joint's `controller {P, I, D}` (the gains AMBF's position/velocity commands use)."""
    if "controller" not in node:
        return None
    sub = Reader(path, f"{key}: controller", node["controller"])
    return tuple(sub.number(k, 0.0, minimum=0.0) for k in ("P", "I", "D"))


def _spring(r: Reader, limits) -> tuple[float, float]:
    """(stiffness, equilibrium point) of a spring joint; the equilibrium defaults to the
    middle of the joint limits (0 without limits), as in AMBF."""
    stiffness = r.number("stiffness", 0.0, minimum=0.0)
    middle = 0.5 * (limits[0] + limits[1]) if all(map(math.isfinite, limits)) else 0.0
    return stiffness, r.number("equilibrium point", middle)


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


def _assign_roles(path, bodies, tree, loops):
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
        if j.type not in ("revolute", "continuous", "p2p"):
            raise DescriptionError(
                path,
                j.key,
                "type",
                f"a loop-closing joint must be revolute or p2p, got {j.declared_type!r}",
            )
    if not any(j.role == "actuated" for j in tree):
        raise DescriptionError(path, "joints", None, "no actuated (non-passive, movable) joint")


def _read_top(path: Path, text: str | None) -> dict:
    if text is None and not path.is_file():
        raise DescriptionError(path, "file", None, "no such file")
    try:
        top = yaml.load(path.read_text() if text is None else text, Loader=UniqueKeyLoader)
    except yaml.YAMLError as exc:
        raise DescriptionError(path, "YAML", None, str(exc).replace("\n", " ")) from None
    if not isinstance(top, dict):
        raise DescriptionError(
            path, "top level", None, "expected a mapping with 'bodies' and 'joints'"
        )
    return top


def _unique(path, items, what):
    """{name: item}, refusing two items of the same name."""
    seen = {}
    for item in items:
        if item.name in seen:
            raise DescriptionError(
                path,
                item.key,
                "name",
                f"duplicate {what} name {item.name!r} (also {seen[item.name].key!r})",
            )
        seen[item.name] = item
    return seen


def parse(path, *, gravity=None, text: str | None = None) -> Description:
    """Read and validate an ADF file. gravity: (3,) [m/s^2] overrides the file's `gravity`;
    text: the file's text when the caller has read it already."""
    path = Path(path)
    top = _read_top(path, text)
    reader = Reader(path, "top level", top)
    bodies_by_key = {k: _read_body(path, top, k, top[k]) for k in _listed(path, top, "BODY")}
    bodies = _unique(path, bodies_by_key.values(), "body")
    joints = [_read_joint(path, k, top[k], bodies_by_key) for k in _listed(path, top, "JOINT")]
    _unique(path, joints, "joint")

    tree, loops, root, ignored = spanning_tree(path, bodies, joints)
    for j in tree:
        if bodies[j.child].inertia_source == MISSING:
            raise DescriptionError(
                path,
                bodies[j.child].key,
                "inertia",
                "missing, and there is no mesh or shape to compute it from",
            )
    _assign_roles(path, bodies, tree, loops)
    settle_loops(path, root, tree, loops)

    namespace = top.get("namespace", "")
    ee_body, ee_offset = _end_effector(path, top, bodies, tree, root)
    description = Description(
        path=path,
        name=path.stem,
        namespace=namespace if isinstance(namespace, str) else "",
        gravity=_gravity(reader, gravity),
        bodies={n: bodies[n] for n in tree_order(root, tree)},
        joints=tree,
        loops=loops,
        root=root,
        ee_body=ee_body,
        ee_offset=ee_offset,
        ignored_bodies=ignored,
    )
    closure(description)  # solved once here, so that errors surface at parse time
    return description


def _gravity(reader: Reader, override) -> np.ndarray:
    """(3,) [m/s^2]: the override, else the file's {x, y, z} or number g (0, 0, -g)."""
    if override is not None:
        g = np.asarray(override, dtype=float).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise reader.error("gravity", f"override must be 3 finite numbers, got {override!r}")
        return g
    if reader.has("gravity") and not isinstance(reader.node["gravity"], dict):
        return np.array([0.0, 0.0, -reader.number("gravity")])
    return reader.vector("gravity", default=(0, 0, -9.81))


def _end_effector(path, top, bodies, tree, root):
    """(body, (4,4) offset) of the `end effector` block, else the end of the longest chain."""
    node = top.get("end effector")
    if node is None:
        return default_end_effector(root, tree), np.eye(4)
    r = Reader(path, "end effector", node)
    ref = node.get("body")
    name = ref[len("BODY ") :] if isinstance(ref, str) and ref.startswith("BODY ") else ref
    if name not in bodies:
        raise r.error("body", f"unknown body {ref!r}")
    if r.has("offset"):
        return name, r.pose("offset")
    rpy = r.vector("orientation", ("r", "p", "y"), (0, 0, 0))
    return name, transform(pin.rpy.rpyToMatrix(*rpy), r.vector("position", default=(0, 0, 0)))
