"""One robot description, two engines: the Pinocchio dynamics of the actuated joints and the
MuJoCo model of the whole mechanism, both built from the same ADF file.

Closed loops (the MTM parallelogram) are handled by coupling: the passive joints of each loop
are functions of the actuated ones, q_full = phi(q), v_full = S(q) v. The actuated dynamics
are the projections g = S^T g_full, M = S^T M_full S. For a parallelogram phi is affine and S
is constant, which the loader detects and uses as the fast path.

Frames: the base frame is the root body's frame; all vectors are expressed in it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from dvrk_impedance.model import adf
from dvrk_impedance.model.adf import Description, DescriptionError

__all__ = ["Robot", "load", "DescriptionError", "Terms", "robot_path", "default_arm"]

CONFIG = Path(__file__).resolve().parents[2] / "config"
ROBOTS = {"mtm": "mtm.yaml", "kuka": "kuka_lbr.yaml", "kuka_lbr": "kuka_lbr.yaml"}
LOOP_TOLERANCE = 1e-3  # [m] closure residual above which a loop "cannot close"
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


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


def default_arm(robot: str, loaded: Robot | None = None) -> str:
    """Topic namespace: MTMR / KUKA for the shipped robots, else the ADF file's namespace."""
    shipped = {"mtm": "MTMR", "kuka": "KUKA", "kuka_lbr": "KUKA"}
    if str(robot) in shipped:
        return shipped[str(robot)]
    if loaded is None:
        loaded = load(robot)
    return loaded.description.namespace.strip("/").replace(" ", "") or loaded.name


def robot_path(robot: str | Path) -> Path:
    """A shipped robot name (mtm, kuka) or a path to an ADF file."""
    name = str(robot)
    if name in ROBOTS:
        return config_dir() / "robots" / ROBOTS[name]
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


def _se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _translation(p) -> np.ndarray:
    return adf.transform(np.eye(3), np.asarray(p, dtype=float))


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
        self._build_pinocchio()
        self._build_loops()
        self._init_direct()

    # --- construction ---------------------------------------------------------------------

    def _build_pinocchio(self):
        d = self.description
        model = pin.Model()
        model.name = d.name
        R_world_base = d.bodies[d.root].location[:3, :3]
        model.gravity = pin.Motion(R_world_base.T @ d.gravity, np.zeros(3))
        # Each body hangs on a Pinocchio joint at a fixed placement (fixed joints merge bodies).
        self._support = {d.root: (0, np.eye(4))}
        armature = []
        for j in d.joints:
            parent_joint, T_pj_parent = self._support[j.parent]
            T_parent_child = j.child_in_parent(0.0)
            if not j.movable:
                self._support[j.child] = (parent_joint, T_pj_parent @ T_parent_child)
            else:
                # The joint frame is the child frame moved to the child pivot: axis = child axis.
                placement = T_pj_parent @ T_parent_child @ _translation(j.child_pivot)
                if j.type == "prismatic":
                    jm = pin.JointModelPrismaticUnaligned(j.axis)
                else:
                    jm = pin.JointModelRevoluteUnaligned(j.axis)
                jid = model.addJoint(parent_joint, jm, _se3(placement), j.name)
                self._support[j.child] = (jid, _translation(-j.child_pivot))
                armature.append(j.armature)
            body = d.bodies[j.child]
            jid, T = self._support[j.child]
            if body.mass > 0:
                inertia = pin.Inertia(body.mass, body.com, body.inertia)
                model.appendBodyToJoint(jid, inertia, _se3(T))
        for name in d.bodies:
            jid, T = self._support[name]
            model.addFrame(pin.Frame(name, jid, _se3(T), pin.FrameType.OP_FRAME))
        ee_joint, T = self._support[d.ee_body]
        self.ee_frame = model.addFrame(
            pin.Frame("ee", ee_joint, _se3(T @ d.ee_offset), pin.FrameType.OP_FRAME)
        )
        model.armature = np.array(armature, dtype=float)
        self.model = model
        self.data = model.createData()
        # Index of each movable tree joint in the full q (all revolute/prismatic: nq == nv).
        index = {model.names[i]: model.joints[i].idx_q for i in range(1, model.njoints)}
        self._ia = np.array([index[n] for n in self.joint_names], dtype=int)
        self._passive = [j for j in d.joints if j.role == "passive"]
        self._ip = np.array([index[j.name] for j in self._passive], dtype=int)
        self.nq_full = model.nq

    def _build_loops(self):
        """Solve each loop at the home pose, fix the anchors there, and find the coupling."""
        d = self.description
        self.loop_frames = []  # (frame on parent body, frame on child body) per loop joint
        self.loop_anchors = []  # (body1, point in body1, body2, point in body2)
        if not d.loops:
            if len(self._ip):
                j = self._passive[0]
                raise DescriptionError(
                    d.path, j.key, "passive", "passive joint is not part of a closed loop"
                )
            self._P, self._c, self._serial = None, None, True
            return
        self._serial = False
        q_full = np.zeros(self.nq_full)
        q_full[self._ia] = self.home
        for k, j in enumerate(d.loops):
            jid1, T1 = self._support[j.parent]
            jid2, T2 = self._support[j.child]
            fa = self.model.addFrame(
                pin.Frame(
                    f"loop{k}_a",
                    jid1,
                    _se3(T1 @ _translation(j.parent_pivot)),
                    pin.FrameType.OP_FRAME,
                )
            )
            fb = self.model.addFrame(
                pin.Frame(
                    f"loop{k}_b",
                    jid2,
                    _se3(T2 @ _translation(j.child_pivot)),
                    pin.FrameType.OP_FRAME,
                )
            )
            self.loop_frames.append((fa, fb))
        self.data = self.model.createData()
        loop_ip = self._loop_unknowns()
        missing = set(self._ip) - set(loop_ip)
        if missing:
            j = next(
                j
                for j in self._passive
                if self.model.joints[self.model.getJointId(j.name)].idx_q in missing
            )
            raise DescriptionError(
                d.path, j.key, "passive", "passive joint is not part of a closed loop"
            )
        q_full, residual = self._close(q_full, iterations=100)
        if residual > LOOP_TOLERANCE:
            j = d.loops[int(np.argmax(self._loop_residuals(q_full)))]
            raise DescriptionError(
                d.path,
                j.key,
                "child pivot",
                f"the loop cannot close: its pivots stay {residual * 1e3:.1f} mm apart at best "
                f"(tolerance {LOOP_TOLERANCE * 1e3:.1f} mm); check pivots and link lengths",
            )
        # Re-anchor the child point where the parent pivot lands, so closure is exact at home.
        pin.framesForwardKinematics(self.model, self.data, q_full)
        for k, j in enumerate(d.loops):
            fa, fb = self.loop_frames[k]
            oMa = self.data.oMf[fa]
            jid2, T2 = self._support[j.child]
            oMbody2 = self.data.oMi[jid2] * _se3(T2)
            point2 = oMbody2.actInv(oMa.translation)
            frame = self.model.frames[fb]
            frame.placement = _se3(T2 @ _translation(point2))
            self.model.frames[fb] = frame
            self.loop_anchors.append((j.parent, j.parent_pivot.copy(), j.child, point2))
        self.data = self.model.createData()
        self._q_full0 = q_full
        self._last_full = q_full.copy()
        self._P, self._c = self._affine_coupling(q_full)

    def _loop_unknowns(self) -> np.ndarray:
        """Indices in the full q of the passive joints inside some loop."""
        d = self.description
        result = []
        for j in d.loops:
            path = set(self._chain(j.parent)) ^ set(self._chain(j.child))
            result += [
                self.model.joints[self.model.getJointId(n)].idx_q
                for n in path
                if any(p.name == n for p in self._passive)
            ]
        self._loop_ip = np.array(sorted(set(result)), dtype=int)
        return self._loop_ip

    def _chain(self, body: str) -> list[str]:
        names = []
        while True:
            j = self.description.parent_joint(body)
            if j is None:
                return names
            if j.movable:
                names.append(j.name)
            body = j.parent

    def _loop_residuals(self, q_full) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q_full)
        return np.array(
            [
                np.linalg.norm(self.data.oMf[a].translation - self.data.oMf[b].translation)
                for a, b in self.loop_frames
            ]
        )

    def _constraint(self, q_full):
        """Stacked loop residuals r (3L,) and their Jacobian Jc (3L, nv_full)."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q_full)
        pin.updateFramePlacements(model, data)
        r, Jc = [], []
        for a, b in self.loop_frames:
            r.append(data.oMf[a].translation - data.oMf[b].translation)
            Ja = pin.getFrameJacobian(model, data, a, LWA)[:3]
            Jb = pin.getFrameJacobian(model, data, b, LWA)[:3]
            Jc.append(Ja - Jb)
        return np.concatenate(r), np.vstack(Jc)

    def _close(self, q_full, *, iterations=30, tol=1e-13):
        """Gauss-Newton on the passive loop joints; returns (q_full, worst residual [m])."""
        q_full = q_full.copy()
        ip = self._loop_ip
        for _ in range(iterations):
            r, Jc = self._constraint(q_full)
            if float(r @ r) < tol * tol:
                break
            step, *_ = np.linalg.lstsq(Jc[:, ip], -r, rcond=None)
            q_full[ip] += step
        return q_full, float(np.max(self._loop_residuals(q_full)))

    def _velocity_map(self, q_full) -> np.ndarray:
        """S (nv_full, n): v_full = S v for velocities that keep every loop closed."""
        _, Jc = self._constraint(q_full)
        S = np.zeros((self.nq_full, self.nv))
        S[self._ia, np.arange(self.nv)] = 1.0
        S[self._loop_ip] = -np.linalg.pinv(Jc[:, self._loop_ip]) @ Jc[:, self._ia]
        return S

    def _affine_coupling(self, q_full0):
        """(P, c) with q_full = P q + c when the loops are affine (parallelograms), else None."""
        P = self._velocity_map(q_full0)
        c = q_full0 - P @ q_full0[self._ia]
        rng = np.random.default_rng(0)
        # Within the limits, and within a radian of home for unlimited joints (a wider sweep
        # could fold a parallelogram through its flat singularity onto the other branch).
        lo = np.maximum(self.joint_limits[:, 0], self.home - 1.0)
        hi = np.minimum(self.joint_limits[:, 1], self.home + 1.0)
        for _ in range(8):
            q = rng.uniform(lo, hi)
            q_full = self._solve_closure(q, q_full0)
            if np.max(np.abs(q_full - (P @ q + c))) > 1e-10:
                return None, None
        return P, c

    def _solve_closure(self, q, start) -> np.ndarray:
        """Full configuration for actuated q, continuing from `start` in small steps so the
        solution stays on the same branch of the mechanism."""
        q_full = start.copy()
        steps = max(1, int(np.ceil(np.max(np.abs(q - start[self._ia])) / 0.1)))
        q0 = start[self._ia].copy()
        for k in range(1, steps + 1):
            q_full[self._ia] = q0 + (q - q0) * k / steps
            q_full, _ = self._close(q_full)
        residual = float(np.max(self._loop_residuals(q_full)))
        if residual > 1e-9:
            raise RuntimeError(
                f"{self.name}: loop closure did not converge at q={q.tolist()} "
                f"(residual {residual:.2e} m)"
            )
        return q_full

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
            for ip in self._loop_ip:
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
            other._last_full = self._last_full.copy()
        return other

    def full_configuration(self, q) -> np.ndarray:
        """(nq_full,) positions of every movable tree joint (MuJoCo's and Pinocchio's tree
        order), passive loop joints solved so that every loop is closed."""
        q = np.asarray(q, dtype=float)
        if self._serial:
            return q.copy()
        if self._P is not None:
            return self._P @ q + self._c
        self._last_full = self._solve_closure(q, self._last_full)
        return self._last_full.copy()

    def _coupled(self, q, v=None):
        """Slow path for loops solved each call: q_full, v_full, S, and the passive joints'
        acceleration bias b (a_full = S a + b, from Jc a_full + Jcdot v_full = 0)."""
        q_full = self.full_configuration(q)
        S = self._velocity_map(q_full)
        if v is None:
            return q_full, None, S, None
        v_full = S @ np.asarray(v, dtype=float)
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q_full, v_full, np.zeros(self.nq_full))
        jcdot_v = np.concatenate(
            [
                pin.getFrameClassicalAcceleration(model, data, a, LWA).linear
                - pin.getFrameClassicalAcceleration(model, data, b, LWA).linear
                for a, b in self.loop_frames
            ]
        )
        _, Jc = self._constraint(q_full)
        bias = np.zeros(self.nq_full)
        bias[self._loop_ip] = -np.linalg.pinv(Jc[:, self._loop_ip]) @ jcdot_v
        return q_full, v_full, S, bias

    def gravity(self, q) -> np.ndarray:
        """(n,) joint torques [N m] that hold q static against gravity."""
        if self._dm is not None:
            return pin.computeGeneralizedGravity(
                self._dm, self._dd, np.asarray(q, dtype=float)
            ).copy()
        q_full, _, S, _ = self._coupled(q)
        return S.T @ pin.computeGeneralizedGravity(self.model, self.data, q_full)

    def mass_matrix(self, q) -> np.ndarray:
        """(n,n) joint-space inertia M(q), armature included."""
        if self._dm is not None:
            return pin.crba(self._dm, self._dd, np.asarray(q, dtype=float)).copy()
        q_full, _, S, _ = self._coupled(q)
        M = pin.crba(self.model, self.data, q_full)  # Pinocchio 4 fills both triangles
        return S.T @ M @ S

    def nonlinear_effects(self, q, v) -> np.ndarray:
        """(n,) h = C(q, v) v + g(q) [N m]."""
        if self._dm is not None:
            q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
            return pin.nonLinearEffects(self._dm, self._dd, q, v).copy()
        q_full, v_full, S, bias = self._coupled(q, v)
        M = pin.crba(self.model, self.data, q_full)
        h = pin.nonLinearEffects(self.model, self.data, q_full, v_full) + M @ bias
        return S.T @ h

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
        q_full, _, S, _ = self._coupled(q)
        return pin.computeFrameJacobian(self.model, self.data, q_full, self.ee_frame, LWA) @ S

    def ee_bias_acceleration(self, q, v) -> np.ndarray:
        """(6,) Jdot v [linear; angular] of the end effector, base-frame axes."""
        if self._dm is not None:
            model, data, ee = self._dm, self._dd, self._ee_direct
            q, v, a = np.asarray(q, dtype=float), np.asarray(v, dtype=float), self._zero_a
        else:
            model, data, ee = self.model, self.data, self.ee_frame
            q, v, _, a = self._coupled(q, v)
        pin.forwardKinematics(model, data, q, v, a)
        return pin.getFrameClassicalAcceleration(model, data, ee, LWA).vector.copy()

    def compute(self, q, v) -> Terms:
        """All the terms of one control cycle in one pass over the model."""
        if self._dm is None:
            g, h = self.gravity(q), self.nonlinear_effects(q, v)
            return Terms(
                g=g,
                M=self.mass_matrix(q),
                h=h,
                oMee=self.forward_kinematics(q),
                J=self.jacobian(q),
                Jdot_v=self.ee_bias_acceleration(q, v),
                c=h - g,
            )
        model, data, ee = self._dm, self._dd, self._ee_direct
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        pin.forwardKinematics(model, data, q, v, self._zero_a)
        oMee = pin.updateFramePlacement(model, data, ee).homogeneous
        Jdot_v = pin.getFrameClassicalAcceleration(model, data, ee, LWA).vector.copy()
        pin.computeJointJacobians(model, data)  # from the kinematics just computed
        J = pin.getFrameJacobian(model, data, ee, LWA)
        M = pin.crba(model, data, q).copy()
        h = pin.nonLinearEffects(model, data, q, v).copy()
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        return Terms(g=g, M=M, h=h, oMee=oMee, J=J, Jdot_v=Jdot_v, c=h - g)

    def mujoco_model(self, *, scene=None, timestep: float = 0.001):
        """A `mujoco.MjModel` of the whole mechanism (loops as equality constraints)."""
        from dvrk_impedance.model import mujoco_model as mjcf

        return mjcf.build(self, scene=scene, timestep=timestep).compile()

    def mujoco_spec(self, *, scene=None, timestep: float = 0.001):
        """The `mujoco.MjSpec` behind `mujoco_model` (to export MJCF or add objects)."""
        from dvrk_impedance.model import mujoco_model as mjcf

        return mjcf.build(self, scene=scene, timestep=timestep)


def load(path, *, gravity=None) -> Robot:
    """Load an ADF robot description (a path, or a shipped name: 'mtm', 'kuka').

    gravity: (3,) world-frame gravity [m/s^2] overriding the file's `gravity`.
    Raises DescriptionError naming the file, block and key of anything wrong.
    """
    return Robot(adf.parse(robot_path(path), gravity=gravity))
