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

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "p2p")
# ADF type names -> (our type, is a spring). p2p: the child pivot held on the parent pivot,
# rotation free (a point constraint, only ever closing a loop).
TYPE_NAMES = {
    "revolute": ("revolute", False),
    "hinge": ("revolute", False),
    "continuous": ("continuous", False),
    "prismatic": ("prismatic", False),
    "slider": ("prismatic", False),
    "fixed": ("fixed", False),
    "p2p": ("p2p", False),
    "linear spring": ("prismatic", True),
    "spring": ("prismatic", True),
    "torsion spring": ("revolute", True),
    "torsional spring": ("revolute", True),
    "angular spring": ("revolute", True),
}
LOOP_TOLERANCE = 1e-3  # [m] closure residual above which a loop "cannot close"
# [m] pivots of a loop this far apart at the zero pose are closed by solving its passive joints
# (AMBF's ECM file leaves a p2p 2.3 mm open; Bullet pulls it shut); farther: a wrong pivot.
LOOP_GAP_LIMIT = 0.01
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
    """Shortest rotation taking unit vector a onto unit vector b (Eigen's FromTwoVectors).

    For opposite vectors any half turn about a normal of a will do, and the child's angle
    about the joint axis depends on which: AMBF's `afUtils::getRotBetweenVectors` turns about
    a x (1, 0, 0), or a x (0, 1, 0) when a is along x; Eigen picks another.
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
    # Bullet's damping: the fraction of linear / angular velocity lost per second.
    linear_damping: float = 0.0
    angular_damping: float = 0.0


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
    # A spring joint pulls towards `equilibrium` (q, rad or m) with `stiffness` [N m/rad, N/m].
    stiffness: float = 0.0
    equilibrium: float = 0.0
    declared_type: str = ""  # the ADF type name, e.g. "torsion spring"
    demoted: bool = False  # not passive in the file, but the loops determine it
    gap: float = 0.0  # [m] loop joints: how far apart the pivots are at the zero pose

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
        return self.type not in ("fixed", "p2p")

    @property
    def spring(self) -> bool:
        """A spring joint (linear or torsion): passive by nature, it may close a loop."""
        return TYPE_NAMES.get(self.declared_type, ("", False))[1]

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
    AMBF's MTM where the parallelogram's passive joints follow the actuated elbow; p2p joints
    only ever close loops.
    """
    parent_of: dict[str, Joint] = {}
    tree, loops = [], []

    def ancestors(body):
        seen = []
        while body in parent_of:
            body = parent_of[body].parent
            seen.append(body)
        return seen

    for j in sorted(joints, key=lambda j: (j.type == "p2p", j.passive or not j.movable)):
        if j.type == "p2p" or j.child in parent_of or j.child in ancestors(j.parent):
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
                    f"closes a loop to body {end!r}, which is not connected to {root!r}"
                    + (" (a p2p joint only closes loops)" if j.type == "p2p" else ""),
                )
    ordered = [parent_of[b] for b in tree_order(root, tree) if b in parent_of and b != root]
    return ordered, loops, root, [b for b in bodies if b not in members]


def _zero_pose(root, tree):
    """World (root-frame) pose (4,4) of every body with every joint at q = 0."""
    T = {root: np.eye(4)}
    for j in tree:
        T[j.child] = T[j.parent] @ j.placement
    return T


def _loop_groups(root, tree, loops):
    """Loops sharing moving joints, grouped: [(loops, inside joints)]; the side of each inside
    joint per loop ({(id(loop), id(joint)): +1 on the parent's chain, -1 on the child's}); and
    each body's depth in the tree."""
    parent_of = {j.child: j for j in tree}
    depth = {root: 0}
    for j in tree:
        depth[j.child] = depth[j.parent] + 1

    def chain(body):
        joints = []
        while body in parent_of:
            joints.append(parent_of[body])
            body = parent_of[body].parent
        return joints

    side, groups = {}, []  # groups: [[loops], {id: joint}]
    for loop in loops:
        a, b = chain(loop.parent), chain(loop.child)
        shared = {id(j) for j in a} & {id(j) for j in b}
        inside = {}
        for sign, joints in ((1.0, a), (-1.0, b)):
            for j in joints:
                if id(j) not in shared and j.movable:
                    inside[id(j)] = j
                    side[(id(loop), id(j))] = sign
        group = [[loop], inside]
        for g in [g for g in groups if g[1].keys() & inside.keys()]:
            groups.remove(g)
            group = [g[0] + group[0], {**g[1], **group[1]}]
        groups.append(group)
    return [(g[0], list(g[1].values())) for g in groups], side, depth


def settle_loops(path, root, tree, loops):
    """Measure each loop's gap at the zero pose, check each group of loops can close, demote
    the non-passive joints the loops determine to passive, and make the passive axes exactly
    parallel to the group's actuated axis.

    A gap up to LOOP_GAP_LIMIT is closed later by solving the passive joints (`loops.Closure`,
    which refuses a loop that cannot close). ADF exporters round axes to 4 decimals, so a
    planar parallelogram arrives with axes a few milliradians apart: as a spatial mechanism it
    could then only close at one pose. Axes further apart than LOOP_AXIS_TOLERANCE mean the
    loop cannot close at all.
    """
    T = _zero_pose(root, tree)
    for j in loops:
        a = T[j.parent][:3, :3] @ j.parent_pivot + T[j.parent][:3, 3]
        b = T[j.child][:3, :3] @ j.child_pivot + T[j.child][:3, 3]
        j.gap = float(np.linalg.norm(a - b))
        if j.type == "p2p" and j.gap > LOOP_GAP_LIMIT:
            raise DescriptionError(
                path,
                j.key,
                "child pivot",
                f"the p2p pivots do not coincide at the zero pose: {j.gap * 1e3:.1f} mm apart, "
                f"more than the {LOOP_GAP_LIMIT * 1e3:g} mm a loop is closed across (parent "
                f"pivot at {np.round(a, 4).tolist()}, child pivot at {np.round(b, 4).tolist()})",
            )
    groups, side, depth = _loop_groups(root, tree, loops)
    for group, inside in groups:
        if not any(j.role == "passive" or j.spring for j in inside):
            raise DescriptionError(
                path,
                group[0].key,
                "parent",
                "the loop cannot close: it has no passive (or spring) joint to move",
            )
        driven = [j for j in inside if j.role == "actuated" and not j.spring]
        driven = driven or [j for j in inside if j.role == "actuated"] or inside
        ref_joint = min(driven, key=lambda j: depth[j.child])
        ref = T[ref_joint.child][:3, :3] @ ref_joint.axis
        _check_axes(path, T, group, inside, ref_joint, ref)
        _demote_dependent(T, group, inside, ref, side, depth)
        for j in inside:
            if j.role == "passive":
                w = T[j.child][:3, :3] @ j.axis
                c = float(w @ ref)
                j.axis = T[j.child][:3, :3].T @ (ref if c > 0 else -ref)
                j.axis_correction = math.acos(min(1.0, abs(c)))


def _check_axes(path, T, group, inside, ref_joint, ref):
    axes = [(j, T[j.child][:3, :3] @ j.axis, "child axis") for j in inside]
    for loop in group:
        if loop.type != "p2p":  # a point constraint leaves the rotation free
            axes.append((loop, T[loop.parent][:3, :3] @ loop.parent_axis, "parent axis"))
            axes.append((loop, T[loop.child][:3, :3] @ loop.child_axis, "child axis"))
    for j, w, key in axes:
        angle = math.acos(min(1.0, abs(float(w @ ref))))
        if angle > LOOP_AXIS_TOLERANCE:
            closer = j if any(j is loop for loop in group) else group[0]
            raise DescriptionError(
                path,
                j.key,
                key,
                f"the loop closed by {closer.key!r} cannot close: this axis is "
                f"{math.degrees(angle):.1f} deg "
                f"from the axis of {ref_joint.key!r} (a planar loop needs parallel axes)",
            )


RANK_TOLERANCE = 1e-3  # relative singular value below which loop constraints are dependent


def _demote_dependent(T, group, inside, ref, side, depth):
    """Drop redundant loops and demote the non-passive joints the loops determine.

    Works on the point constraints' Jacobian of the ideal planar loops (every revolute axis
    along `ref`) at the zero pose. A loop whose constraint the others already impose (the
    PSM's p2p at the remote centre, beside its two parallelograms) becomes "redundant": MuJoCo
    keeps it, as AMBF does, but the coupling ignores it (the file's rounded pivots make it
    slightly inconsistent with the others). Then the passive joints' columns must span the
    actuated ones': if not, non-passive joints become passive, the deepest first (AMBF drives
    only the joints it is told to; the PSM marks one of its parallelogram joints active), and
    spring joints before any other (AMBF's springy MTM makes its parallelogram of springs).
    """
    pivots = {id(j): T[j.child][:3, :3] @ j.child_pivot + T[j.child][:3, 3] for j in inside}

    def block(loop, j):
        if j.type == "prismatic":
            col = T[j.child][:3, :3] @ j.axis
        else:
            x = T[loop.parent][:3, :3] @ loop.parent_pivot + T[loop.parent][:3, 3]
            col = np.cross(ref, x - pivots[id(j)])
        return side.get((id(loop), id(j)), 0.0) * col

    def rank(loops, joints):
        if not loops or not joints:
            return 0
        J = np.vstack([np.column_stack([block(loop, j) for j in joints]) for loop in loops])
        sv = np.linalg.svd(J, compute_uv=False)
        return int(np.sum(sv > RANK_TOLERANCE * max(1e-12, sv[0])))

    kept = []
    for loop in sorted(group, key=lambda loop: loop.type == "p2p"):
        if rank([*kept, loop], inside) > rank(kept, inside):
            kept.append(loop)
        else:
            loop.role = "redundant"
    passive = [j for j in inside if j.role == "passive"]
    # Springs first (passive by nature), then the deepest joints.
    actuated = sorted(
        (j for j in inside if j.role == "actuated"), key=lambda j: (not j.spring, -depth[j.child])
    )
    target = rank(kept, passive + actuated)
    for j in actuated:
        if rank(kept, passive) >= target:
            break
        if rank(kept, [*passive, j]) > rank(kept, passive):
            j.role, j.demoted = "passive", True
            passive.append(j)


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
