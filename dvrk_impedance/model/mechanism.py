"""The engine-neutral robot description (bodies, joints, the spanning tree and its loops) and the
graph work on it: which joints form the tree, which close loops, where the end effector is.

Semantics follow AMBF: each joint connects a parent body to a child body; pivots and axes are
given in each body's own frame; the child is placed so that its pivot meets the parent pivot
and its axis is turned onto the parent axis by the shortest rotation, then rotated by
`offset + q` about that axis. A joint whose child already has a parent closes a loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
SHAPES = ("box", "sphere", "cylinder", "capsule", "cone")
LOOP_AXIS_TOLERANCE = math.radians(5.0)


class DescriptionError(ValueError):
    """A robot description that cannot be used: names the file, the block and the key."""

    def __init__(self, path, block, key, problem):
        self.path, self.block, self.key = str(path), block, key
        where = f"{self.path}: {block}" + (f": '{key}'" if key else "")
        super().__init__(f"{where}: {problem}")


def transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit vector a onto unit vector b.

    For opposite vectors the half turn is about the normal Bullet's shortestArcQuat picks
    (btPlaneSpace1), which Eigen's FromTwoVectors does not: the child's angle about the joint
    axis depends on that choice.
    """
    if float(np.dot(a, b)) > -1.0 + 1e-12:
        return pin.Quaternion.FromTwoVectors(a, b).toRotationMatrix()
    n = np.cross(a, [1.0, 0.0, 0.0])
    if np.linalg.norm(n) < 1e-6:
        n = np.cross(a, [0.0, 1.0, 0.0])
    return pin.exp3(n / np.linalg.norm(n) * math.pi)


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

    # Derived at parse time; `axis` may be re-aligned for loops (see align_loop_axes).
    placement: np.ndarray = field(default=None, repr=False)  # (4,4) child in parent at q = 0
    axis: np.ndarray = field(default=None, repr=False)  # (3,) unit joint axis, child frame
    axis_correction: float = 0.0  # [rad] how far align_loop_axes turned the axis

    def __post_init__(self):
        R = rotation_between(self.child_axis, self.parent_axis)
        if self.type != "fixed":
            R = pin.exp3(self.parent_axis * self.offset) @ R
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
            R = pin.exp3(self.axis * q)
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


# --- graph --------------------------------------------------------------------------------


def tree_order(root: str, tree: list[Joint]) -> list[str]:
    """Bodies of the tree below `root`, depth first, parents before children."""
    order, stack = [], [root]
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(reversed([j.child for j in tree if j.parent == b]))
    return order


def spanning_tree(path, bodies, joints):
    """Split joints into a spanning tree and loop-closing joints: (tree, loops, root, ignored).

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
    sizes = {r: len(tree_order(r, tree)) for r in roots}
    root = max(roots, key=lambda r: (sizes[r], -roots.index(r)))
    members = set(tree_order(root, tree))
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
    ordered = [parent_of[b] for b in tree_order(root, tree) if b in parent_of and b != root]
    return ordered, loops, root, [b for b in bodies if b not in members]


def align_loop_axes(path, root, tree, loops):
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


def default_end_effector(root: str, tree: list[Joint]) -> str:
    """The body at the end of the chain with the most actuated joints."""

    def depth(body):
        n = 0
        while True:
            j = next((j for j in tree if j.child == body), None)
            if j is None:
                return n
            n += j.role == "actuated" or (j.movable and not j.passive)
            body = j.parent

    order = tree_order(root, tree)
    return max(order, key=lambda b: (depth(b), -order.index(b)))
