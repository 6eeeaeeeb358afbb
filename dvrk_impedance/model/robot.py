"""The Pinocchio dynamics and kinematics of a robot's actuated joints, from one description.

The actuated dynamics of a mechanism with loops are the projections g = S^T g_full,
M = S^T M_full S of the tree's (see `loops`); for a parallelogram the passive joints become
Pinocchio mimic joints, the fast path. The MuJoCo model of the same description is built by
`mujoco_model.build(robot.description)`.

Frames: the base frame is the root body's frame; all vectors are expressed in it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from dvrk_impedance.model import adf, loops
from dvrk_impedance.model import overlay as inertial_overlay
from dvrk_impedance.model.loops import LWA, se3
from dvrk_impedance.model.mechanism import Description, DescriptionError

WORLD = pin.Convention.WORLD

__all__ = [
    "Robot",
    "load",
    "DescriptionError",
    "Terms",
    "robot_path",
    "default_arm",
    "canonical_name",
    "ROBOTS",
]

CONFIG = Path(__file__).resolve().parents[2] / "config"
# The shipped robots: name -> (file under config/robots, default arm namespace). Aliases too.
ROBOTS = {
    "mtm": ("mtm.yaml", "MTMR"),
    "kuka": ("kuka_lbr.yaml", "KUKA"),
    "kuka_lbr": ("kuka_lbr.yaml", "KUKA"),
    "psm": ("psm.yaml", "PSM1"),
}


def config_dir() -> Path:
    """The package's config/ folder: the source tree, else share/dvrk_impedance/config."""
    if CONFIG.is_dir():
        return CONFIG
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("dvrk_impedance")) / "config"
    except Exception:  # noqa: BLE001 - not installed with ament: fall back to the pip prefix
        import sys

        return Path(sys.prefix) / "share" / "dvrk_impedance" / "config"


def canonical_name(robot: str) -> str:
    """The first shipped name of the same file ('kuka_lbr' -> 'kuka'); other names unchanged."""
    entry = ROBOTS.get(str(robot))
    if entry is None:
        return str(robot)
    return next(name for name, e in ROBOTS.items() if e[0] == entry[0])


def default_arm(robot: str, loaded: Robot | None = None) -> str:
    """Topic namespace: MTMR / KUKA for the shipped robots, else the ADF file's namespace."""
    if str(robot) in ROBOTS:
        return ROBOTS[str(robot)][1]
    if loaded is None:
        loaded = load(robot)
    return loaded.description.namespace.strip("/").replace(" ", "") or loaded.name


def robot_path(robot: str | Path) -> Path:
    """A shipped robot name (see ROBOTS) or a path to an ADF file."""
    name = str(robot)
    if name in ROBOTS:
        return config_dir() / "robots" / ROBOTS[name][0]
    return Path(robot)


@dataclass
class Terms:
    """Everything one control cycle needs, for the actuated joints (n of them).

    g: (n,) gravity torque [N m]; M: (n,n) joint-space inertia; h: (n,) C(q,v) v + g;
    c: (n,) C(q,v) v, the Coriolis and centrifugal torque alone (h - g) [N m];
    oMee: (4,4) end-effector pose in the base frame; J: (6,n) [linear; angular] Jacobian at
    the end-effector origin, base axes; Jdot_v: (6,) Jdot v, same frame.
    """

    g: np.ndarray
    M: np.ndarray
    h: np.ndarray
    oMee: np.ndarray
    J: np.ndarray
    Jdot_v: np.ndarray
    c: np.ndarray


class Robot:
    """Dynamics and kinematics of a robot's actuated joints, from one ADF description.

    q: (n,) actuated joint positions [rad], in `joint_names` order. Model and data are kept
    apart (Pinocchio's style): each Robot owns one data; use `copy()` for another user.
    """

    def __init__(self, description: Description):
        self.description = d = description
        self.name = d.name
        actuated = d.actuated
        self.joint_names = [j.name for j in actuated]
        self.joint_limits = np.array([j.limits for j in actuated], dtype=float)
        self.effort_limits = np.array([j.effort_limit for j in actuated], dtype=float)
        self.damping = np.array([j.damping for j in actuated], dtype=float)
        self.home = np.array([j.home for j in actuated], dtype=float)
        self.nv = len(actuated)
        closure = loops.closure(d)  # the description's, kept as parsed (`_parsed`)
        self.closure = None if closure is None else closure.copy()
        self.model, support = loops.tree_model(d)
        ee_joint, T = support[d.ee_body]
        self.ee_frame = self.model.addFrame(
            pin.Frame("ee", ee_joint, se3(T @ d.ee_offset), pin.FrameType.OP_FRAME)
        )
        self.data = self.model.createData()
        self.nq_full = self.model.nq
        self._serial = self.closure is None
        self._P = None if self._serial else self.closure.P
        self._c = None if self._serial else self.closure.c
        self._init_direct()
        self._init_springs()

    # --- public API -----------------------------------------------------------------------

    def _build_direct(self):
        """The model the public calls use with q as is: the tree itself for a serial arm, the
        tree with the passive joints as Pinocchio mimic joints for a parallelogram (affine,
        one actuated joint per passive joint); None when the loops must be solved each call."""
        model = self.model
        if not self._serial:
            if self._P is None:
                return None
            joint_at = {model.joints[j].idx_q: model.names[j] for j in range(1, model.njoints)}
            for ip in self.closure.ip:
                row = self._P[ip]
                primary = np.flatnonzero(np.abs(row) > 1e-12)
                if len(primary) != 1:
                    return None
                k = int(primary[0])
                model = pin.transformJointIntoMimic(
                    model,
                    model.getJointId(self.joint_names[k]),
                    model.getJointId(joint_at[ip]),
                    float(row[k]),
                    float(self._c[ip]),
                )
        index = [model.joints[model.getJointId(n)].idx_q for n in self.joint_names]
        if model.nq != self.nv or index != list(range(self.nv)):
            return None
        return model

    def _init_direct(self):
        self._dm = self._build_direct()
        self._dd = (
            None if self._dm is None else (self.data if self._serial else self._dm.createData())
        )
        self._ee_direct = None if self._dm is None else self._dm.getFrameId("ee")
        self._zero_a = np.zeros(self.nv)

    def copy(self) -> Robot:
        """Same model, own data (for another user, thread or process)."""
        other = object.__new__(Robot)
        other.__dict__.update(self.__dict__)
        other.data = self.model.createData()
        if self._dm is not None:
            other._dd = other.data if self._serial else self._dm.createData()
        if not self._serial:
            other.closure = self.closure.copy()
        return other

    def full_configuration(self, q) -> np.ndarray:
        """(nq_full,) positions of every movable tree joint (MuJoCo's and Pinocchio's tree
        order), passive loop joints solved so that every loop is closed."""
        q = np.asarray(q, dtype=float)
        if self._serial:
            return q.copy()
        return self.closure.configuration(q)

    def _init_springs(self):
        """Joint springs of the tree (passive joints too), in full-q order."""
        k, q_eq = np.zeros(self.nq_full), np.zeros(self.nq_full)
        for j in self.description.joints:
            if j.movable and j.stiffness > 0:
                i = loops.q_index(self.model, j.name)
                k[i], q_eq[i] = j.stiffness, j.equilibrium
        self._springs = bool(np.any(k > 0))
        self._k_full, self._q_eq_full = k, q_eq

    def spring_torque(self, q, coupled=None) -> np.ndarray:
        """(n,) torque [N m or N] the joint springs apply at q, -S^T k (q_full - q_eq).
        coupled: (q_full, S) of q if already solved (loops solved each call)."""
        if not self._springs:
            return np.zeros(self.nv)
        if self._serial:
            q_full, S = np.asarray(q, dtype=float), None
        elif self._P is not None:
            q_full, S = self.full_configuration(q), self._P
        elif coupled is not None:
            q_full, S = coupled
        else:
            q_full, _, S, _ = self.closure.coupling(q)
        tau = -self._k_full * (q_full - self._q_eq_full)
        return tau if S is None else S.T @ tau

    def gravity(self, q) -> np.ndarray:
        """(n,) joint torques [N m] that hold q static: against gravity and joint springs."""
        if self._dm is not None:
            g = pin.computeGeneralizedGravity(self._dm, self._dd, np.asarray(q, dtype=float))
            return g - self.spring_torque(q) if self._springs else g.copy()
        q_full, _, S, _ = self.closure.coupling(q)
        g = S.T @ pin.computeGeneralizedGravity(self.model, self.data, q_full)
        return g - self.spring_torque(q, (q_full, S)) if self._springs else g

    def mass_matrix(self, q) -> np.ndarray:
        """(n,n) joint-space inertia M(q), armature included."""
        if self._dm is not None:
            return pin.crba(self._dm, self._dd, np.asarray(q, dtype=float)).copy()
        q_full, _, S, _ = self.closure.coupling(q)
        M = pin.crba(self.model, self.data, q_full)  # Pinocchio 4 fills both triangles
        return S.T @ M @ S

    def nonlinear_effects(self, q, v) -> np.ndarray:
        """(n,) h = C(q, v) v + g(q) [N m], g with the springs (see `gravity`)."""
        if self._dm is not None:
            q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
            h = pin.nonLinearEffects(self._dm, self._dd, q, v)
            return h - self.spring_torque(q) if self._springs else h.copy()
        q_full, v_full, S, bias = self.closure.coupling(q, v)
        M = pin.crba(self.model, self.data, q_full)
        h = S.T @ (pin.nonLinearEffects(self.model, self.data, q_full, v_full) + M @ bias)
        return h - self.spring_torque(q, (q_full, S)) if self._springs else h

    def forward_kinematics(self, q) -> np.ndarray:
        """(4,4) oMee: end-effector frame in the base frame."""
        if self._dm is not None:
            pin.forwardKinematics(self._dm, self._dd, np.asarray(q, dtype=float))
            return pin.updateFramePlacement(self._dm, self._dd, self._ee_direct).homogeneous
        pin.forwardKinematics(self.model, self.data, self.full_configuration(q))
        return pin.updateFramePlacement(self.model, self.data, self.ee_frame).homogeneous

    def jacobian(self, q) -> np.ndarray:
        """(6,n) [linear; angular] end-effector Jacobian, base-frame axes."""
        if self._dm is not None:
            q = np.asarray(q, dtype=float)
            return pin.computeFrameJacobian(self._dm, self._dd, q, self._ee_direct, LWA)
        q_full, _, S, _ = self.closure.coupling(q)
        return pin.computeFrameJacobian(self.model, self.data, q_full, self.ee_frame, LWA) @ S

    def ee_bias_acceleration(self, q, v) -> np.ndarray:
        """(6,) Jdot v [linear; angular] of the end effector, base-frame axes."""
        if self._dm is not None:
            model, data, ee = self._dm, self._dd, self._ee_direct
            q, v, a = np.asarray(q, dtype=float), np.asarray(v, dtype=float), self._zero_a
        else:
            model, data, ee = self.model, self.data, self.ee_frame
            q, v, _, a = self.closure.coupling(q, v)
        pin.forwardKinematics(model, data, q, v, a)
        return pin.getFrameClassicalAcceleration(model, data, ee, LWA).vector.copy()

    def compute(self, q, v) -> Terms:
        """All the terms of one control cycle in one pass over the model."""
        if self._dm is None:
            return self._compute_coupled(q, v)
        model, data, ee = self._dm, self._dd, self._ee_direct
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        # The world-convention CRBA leaves the joint Jacobians in data as well as M, so
        # computeJointJacobians need not run (RNEA, which would also replace the forward
        # kinematics, leaves no bias accelerations in data.a for Jdot v).
        pin.forwardKinematics(model, data, q, v, self._zero_a)
        oMee = pin.updateFramePlacement(model, data, ee).homogeneous
        Jdot_v = pin.getFrameClassicalAcceleration(model, data, ee, LWA).vector.copy()
        M = pin.crba(model, data, q, WORLD).copy()
        J = pin.getFrameJacobian(model, data, ee, LWA)
        h = pin.nonLinearEffects(model, data, q, v).copy()
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        if self._springs:
            spring = self.spring_torque(q)
            g -= spring
            h -= spring
        return Terms(g, M, h, oMee, J, Jdot_v, h - g)  # positional: half the cost of keywords

    def _compute_coupled(self, q, v) -> Terms:
        """`compute` for loops solved each call: one solve, then the pass of the direct path
        over the tree, projected (a_full = S a + b: the passive joints' bias b enters Jdot v
        as the tree's acceleration and h as M_full b)."""
        q_full, v_full, S, bias = self.closure.coupling(q, v)
        model, data, ee = self.model, self.data, self.ee_frame
        pin.forwardKinematics(model, data, q_full, v_full, bias)
        oMee = pin.updateFramePlacement(model, data, ee).homogeneous
        Jdot_v = pin.getFrameClassicalAcceleration(model, data, ee, LWA).vector.copy()
        M_full = pin.crba(model, data, q_full, WORLD)
        J = pin.getFrameJacobian(model, data, ee, LWA) @ S
        h = S.T @ (pin.nonLinearEffects(model, data, q_full, v_full) + M_full @ bias)
        M = S.T @ M_full @ S
        g = S.T @ pin.computeGeneralizedGravity(model, data, q_full)
        if self._springs:
            spring = self.spring_torque(q, (q_full, S))
            g -= spring
            h -= spring
        return Terms(g, M, h, oMee, J, Jdot_v, h - g)


def load(path, *, gravity=None, overlay=None) -> Robot:
    """Load an ADF robot description (a path, or a shipped name: 'mtm', 'kuka', 'psm').

    gravity: (3,) world-frame gravity [m/s^2] overriding the file's `gravity`.
    overlay: path of an inertial overlay (`model.overlay`: identified masses and centres of
    mass) applied on top of the file; None or "" for none.
    Raises DescriptionError naming the file, block and key of anything wrong.
    """
    description = _parsed(robot_path(path), gravity)
    if overlay:
        description = inertial_overlay.apply(description, overlay)
    return Robot(description)


PARSED_KEPT = 16  # descriptions kept for the next load of the same file
_kept: dict[tuple, tuple[Description, tuple]] = {}  # (path, text, gravity) -> (it, meshes)


def _parsed(path: Path, gravity) -> Description:
    """adf.parse(path, gravity), the same Description (which nobody changes) for the same
    file again, its text and its meshes unchanged: every run, check and drawing of an
    experiment loads its robot, and the MTM's file took 15 ms to parse, half of it its loop
    closure's solves."""
    path = Path(path)
    try:
        text = path.read_text()
        override = None if gravity is None else tuple(np.asarray(gravity, dtype=float).flat)
    except (OSError, TypeError, ValueError):
        return adf.parse(path, gravity=gravity)  # its error names what is wrong
    key = (str(path.resolve()), text, override)
    kept = _kept.get(key)
    if kept is not None and kept[1] == _mesh_stamps(kept[0]):
        return kept[0]
    description = adf.parse(path, gravity=gravity, text=text)
    stamps = _mesh_stamps(description)
    if stamps is not None:
        if len(_kept) >= PARSED_KEPT:
            _kept.pop(next(iter(_kept)))
        _kept[key] = (description, stamps)
    return description


def _mesh_stamps(description: Description) -> tuple | None:
    """(mesh, mtime, size) of every mesh the bodies were read with (inertias may come from
    them); None when one is gone (parsed again, the error says which)."""
    stamps = []
    for body in description.bodies.values():
        if body.mesh is not None:
            try:
                stat = body.mesh.stat()
            except OSError:
                return None
            stamps.append((body.mesh, stat.st_mtime_ns, stat.st_size))
    return tuple(stamps)
