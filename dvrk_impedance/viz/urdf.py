"""URDF of an ADF robot description, for /robot_description (Foxglove's and RViz's robot model).

Link frames: URDF turns a child link about its joint's axis through the link origin, while ADF
turns it about the child pivot. Each link's frame is therefore its body frame moved to the
pivot of the joint that carries it (Pinocchio's joint frame); the root and bodies on fixed
joints keep their body frame. Visuals, collisions and inertials are shifted to match, so the
geometry sits exactly where the ADF puts it. Loop-closing joints are left out (URDF is a tree):
the passive joints of a loop stay in, as joints the /tf stream moves.

Pure: numpy, Pinocchio's rpy and the standard library's XML writer.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["Link", "links", "frame_name", "urdf"]

# URDF demands a velocity limit; the ADF has none, and nothing here enforces it.
VELOCITY_LIMIT = 10.0  # [rad/s or m/s]


def _num(x) -> str:
    """Shortest text that reads back as the same double (URDF poses exact to the bit)."""
    return repr(float(x))


def frame_name(body: str) -> str:
    """The URDF link / tf frame id of a body: ADF names may hold spaces, frame ids may not."""
    return "_".join(body.split())


@dataclass(frozen=True)
class Link:
    """One URDF link: `body` its ADF body, `name` its frame id, `parent` the parent link's
    frame id ('' for the root), `offset` (3,) the link origin in the body frame [m] (the
    link frame is the body frame translated by it), `joint` the ADF joint carrying it."""

    body: str
    name: str
    parent: str
    offset: np.ndarray
    joint: object = None


def links(description) -> list[Link]:
    """The URDF links of a description, the root first, parents before children."""
    d = description
    out = [Link(d.root, frame_name(d.root), "", np.zeros(3))]
    for j in d.joints:
        offset = np.array(j.child_pivot, dtype=float) if j.movable else np.zeros(3)
        out.append(Link(j.child, frame_name(j.child), frame_name(j.parent), offset, j))
    return out


def _origin(parent: ET.Element, T: np.ndarray) -> None:
    rpy = pin.rpy.matrixToRpy(np.ascontiguousarray(T[:3, :3]))
    ET.SubElement(
        parent,
        "origin",
        xyz=" ".join(_num(x) for x in T[:3, 3]),
        rpy=" ".join(_num(x) for x in rpy),
    )


def _shift(offset: np.ndarray, T: np.ndarray) -> np.ndarray:
    """A pose given in the body frame, expressed in the link frame."""
    out = np.array(T, dtype=float)
    out[:3, 3] -= offset
    return out


def _geometry(parent: ET.Element, shape) -> None:
    g = ET.SubElement(parent, "geometry")
    if shape.kind == "box":
        ET.SubElement(g, "box", size=" ".join(_num(x) for x in shape.size))
    elif shape.kind == "sphere":
        ET.SubElement(g, "sphere", radius=_num(shape.size[0]))
    else:  # cylinder; URDF has no capsule or cone, a cylinder of the same extent stands in
        ET.SubElement(g, "cylinder", radius=_num(shape.size[0]), length=_num(shape.size[1]))


def _link(robot_el: ET.Element, link: Link, body, material: str) -> None:
    el = ET.SubElement(robot_el, "link", name=link.name)
    if body.mass > 0:
        inertial = ET.SubElement(el, "inertial")
        _origin(inertial, _shift(link.offset, _translation(body.com)))
        ET.SubElement(inertial, "mass", value=_num(body.mass))
        inertia = body.inertia
        ET.SubElement(
            inertial,
            "inertia",
            **{
                f"i{'xyz'[a]}{'xyz'[b]}": _num(inertia[a, b])
                for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
            },
        )
    for kind in ("visual", "collision"):
        if body.mesh is not None:
            item = ET.SubElement(el, kind)
            _origin(item, _shift(link.offset, np.eye(4)))
            g = ET.SubElement(item, "geometry")
            ET.SubElement(g, "mesh", filename=body.mesh.resolve().as_uri())
            if kind == "visual":
                ET.SubElement(item, "material", name=material)
            continue
        for shape in body.shapes:
            item = ET.SubElement(el, kind)
            _origin(item, _shift(link.offset, shape.pose))
            _geometry(item, shape)
            if kind == "visual":
                ET.SubElement(item, "material", name=material)


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _joint(robot_el: ET.Element, link: Link, parent: Link) -> None:
    j = link.joint
    kind = {"revolute": "revolute", "continuous": "continuous", "prismatic": "prismatic"}
    jtype = kind.get(j.type, "fixed")
    low, high = j.limits
    unlimited = not (math.isfinite(low) and math.isfinite(high))
    if jtype == "revolute" and unlimited:
        jtype = "continuous"
    el = ET.SubElement(robot_el, "joint", name=j.name, type=jtype)
    ET.SubElement(el, "parent", link=parent.name)
    ET.SubElement(el, "child", link=link.name)
    # Parent link origin -> child link origin at q = 0: both offsets are pure translations.
    T = _shift(parent.offset, j.placement)
    T[:3, 3] += T[:3, :3] @ link.offset
    _origin(el, T)
    if jtype == "fixed":
        return
    ET.SubElement(el, "axis", xyz=" ".join(_num(x) for x in j.axis))
    effort = j.effort_limit if math.isfinite(j.effort_limit) else 0.0
    if jtype == "prismatic" and unlimited:
        low, high = -1.0, 1.0  # URDF wants bounds; a passive slider gets a metre each way
    attrs = {"effort": _num(effort), "velocity": f"{VELOCITY_LIMIT:g}"}
    if jtype != "continuous":
        attrs |= {"lower": _num(low), "upper": _num(high)}
    ET.SubElement(el, "limit", **attrs)
    if j.damping:
        ET.SubElement(el, "dynamics", damping=_num(j.damping))


def urdf(robot, *, name: str | None = None) -> str:
    """URDF text of a `Robot` (or its `Description`): one link per body (see `links` for the
    frames), one joint per tree joint, meshes by absolute file:// URI (Foxglove desktop and
    RViz read them from disk)."""
    d = getattr(robot, "description", robot)
    robot_el = ET.Element("robot", name=name or d.name)
    ET.SubElement(ET.SubElement(robot_el, "material", name="link"), "color", rgba="0.7 0.7 0.75 1")
    by_name = {}
    for link in links(d):
        by_name[link.name] = link
        _link(robot_el, link, d.bodies[link.body], "link")
        if link.joint is not None:
            _joint(robot_el, link, by_name[link.parent])
    if d.loops:
        robot_el.append(
            ET.Comment(
                " loop-closing joints left out (URDF is a tree): "
                + ", ".join(j.name for j in d.loops)
                + " "
            )
        )
    ET.indent(robot_el)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot_el, encoding="unicode") + "\n"
