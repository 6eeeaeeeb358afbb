"""The kinematic tree of a description in Pinocchio, and the closure of its loops.

Closed loops (the MTM parallelogram) are handled by coupling: the passive joints of each loop
are functions of the actuated ones, q_full = phi(q), v_full = S(q) v. For a parallelogram phi
is affine (q_full = P q + c, S = P constant), which `Closure` detects.

Both engines need the closure: Pinocchio for the coupling, MuJoCo for where to attach each
loop's `connect` constraint (the anchors, exact at the home pose). `closure(description)`
computes it once per description.
"""

from __future__ import annotations

import eigenpy
import numpy as np
import pinocchio as pin

from dvrk_impedance.model.mechanism import LOOP_TOLERANCE, Description, DescriptionError

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
PREDICT_STEP = 0.01  # [rad or m] largest change of q predicted along the loop's tangent


def se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def tree_model(d: Description):
    """(pin.Model, support): the spanning tree with one Pinocchio joint per movable joint
    (fixed joints merge bodies) and a frame per body; support[body] = (joint id, (4,4) body
    frame in that joint's frame). The base frame is the root body's frame."""
    model = pin.Model()
    model.name = d.name
    R_world_base = d.bodies[d.root].location[:3, :3]
    model.gravity = pin.Motion(R_world_base.T @ d.gravity, np.zeros(3))
    support = {d.root: (0, np.eye(4))}
    armature = []
    for j in d.joints:
        parent_joint, T_pj_parent = support[j.parent]
        T_parent_child = j.child_in_parent(0.0)
        if not j.movable:
            support[j.child] = (parent_joint, T_pj_parent @ T_parent_child)
        else:
            # The joint frame is the child frame moved to the child pivot: axis = child axis.
            placement = T_pj_parent @ T_parent_child @ translation(j.child_pivot)
            if j.type == "prismatic":
                jm = pin.JointModelPrismaticUnaligned(j.axis)
            else:
                jm = pin.JointModelRevoluteUnaligned(j.axis)
            try:
                jid = model.addJoint(parent_joint, jm, se3(placement), j.name)
            except (RuntimeError, ValueError) as exc:
                raise DescriptionError(d.path, j.key, None, f"Pinocchio: {exc}") from None
            support[j.child] = (jid, translation(-j.child_pivot))
            armature.append(j.armature)
        body = d.bodies[j.child]
        jid, T = support[j.child]
        if body.mass > 0:
            try:
                inertia = pin.Inertia(body.mass, body.com, body.inertia)
                model.appendBodyToJoint(jid, inertia, se3(T))
            except (RuntimeError, ValueError) as exc:
                raise DescriptionError(d.path, body.key, "inertia", f"Pinocchio: {exc}") from None
    for name in d.bodies:
        jid, T = support[name]
        model.addFrame(pin.Frame(name, jid, se3(T), pin.FrameType.OP_FRAME))
    model.armature = np.array(armature, dtype=float)
    return model, support


def q_index(model: pin.Model, name: str) -> int:
    return model.joints[model.getJointId(name)].idx_q


def closure(d: Description) -> Closure | None:
    """The loop closure of a description (None for a serial arm), computed once."""
    cached = d.__dict__.get("_closure", False)
    if cached is not False:
        return cached
    result = None
    if d.loops:
        result = Closure(d)
    else:
        passive = [j for j in d.joints if j.role == "passive"]
        if passive:
            raise DescriptionError(
                d.path, passive[0].key, "passive", "passive joint is not part of a closed loop"
            )
    d.__dict__["_closure"] = result
    return result


class Closure:
    """Loop closure on the tree of a description: solves the passive loop joints, gives the
    velocity map S and the anchors of each loop. Owns its Pinocchio data (see `copy`)."""

    def __init__(self, d: Description):
        self.description = d
        self.model, self.support = tree_model(d)
        actuated = d.actuated
        self.nq_full, self.nv = self.model.nq, len(actuated)
        self.ia = np.array([q_index(self.model, j.name) for j in actuated], dtype=int)
        self.home = np.array([j.home for j in actuated], dtype=float)
        self.limits = np.array([j.limits for j in actuated], dtype=float)
        self.all_frames = [self._add_frames(k, j) for k, j in enumerate(d.loops)]
        # Redundant loops (see mechanism.settle_loops) get anchors but no constraint rows.
        self.frames = [f for f, j in zip(self.all_frames, d.loops, strict=True) if j.role == "loop"]
        self.closing = [j for j in d.loops if j.role == "loop"]
        self.data = self.model.createData()
        self.ip = self._unknowns()
        # Least squares on the passive joints' constraint columns: Eigen's complete orthogonal
        # decomposition gives numpy's pinv / lstsq (minimum norm: a planar loop's third
        # row is redundant) at a fortieth of their cost on these small matrices.
        self._cod = self._decomposition()
        q_full = np.zeros(self.nq_full)
        q_full[self.ia] = self.home
        q_full, residual = self.close(q_full, iterations=100)
        if residual > LOOP_TOLERANCE:
            j = self.closing[int(np.argmax(self.residuals(q_full)))]
            raise DescriptionError(
                d.path,
                j.key,
                "child pivot",
                f"the loop cannot close: its pivots stay {residual * 1e3:.1f} mm apart at best "
                f"(tolerance {LOOP_TOLERANCE * 1e3:.1f} mm); check pivots and link lengths",
            )
        self.anchors = self._anchor(q_full)
        self.q_full0 = q_full
        self._last_full = q_full.copy()
        self._last_S = None  # S at _last_full, once `coupling` has run
        self.P, self.c = self._affine_coupling(q_full)

    def _add_frames(self, k, j):
        frames = []
        for suffix, body, pivot in (("a", j.parent, j.parent_pivot), ("b", j.child, j.child_pivot)):
            jid, T = self.support[body]
            frame = pin.Frame(
                f"loop{k}_{suffix}", jid, se3(T @ translation(pivot)), pin.FrameType.OP_FRAME
            )
            frames.append(self.model.addFrame(frame))
        return tuple(frames)

    def _unknowns(self) -> np.ndarray:
        """Indices in the full q of the passive joints inside some loop (all of them)."""
        d = self.description
        passive = {j.name for j in d.joints if j.role == "passive"}
        inside = set()
        for j in self.closing:
            inside |= (set(self._chain(j.parent)) ^ set(self._chain(j.child))) & passive
        stray = [j for j in d.joints if j.name in passive - inside]
        if stray:
            raise DescriptionError(
                d.path, stray[0].key, "passive", "passive joint is not part of a closed loop"
            )
        return np.array(sorted(q_index(self.model, n) for n in inside), dtype=int)

    def _chain(self, body: str) -> list[str]:
        names = []
        while (j := self.description.parent_joint(body)) is not None:
            if j.movable:
                names.append(j.name)
            body = j.parent
        return names

    def _anchor(self, q_full):
        """(body1, point in body1, body2, point in body2) per loop: the child point re-anchored
        where the parent pivot lands at q_full, so that closure is exact there."""
        pin.framesForwardKinematics(self.model, self.data, q_full)
        anchors = []
        for (fa, fb), j in zip(self.all_frames, self.description.loops, strict=True):
            jid2, T2 = self.support[j.child]
            oMbody2 = self.data.oMi[jid2] * se3(T2)
            point2 = oMbody2.actInv(self.data.oMf[fa].translation)
            frame = self.model.frames[fb]
            frame.placement = se3(T2 @ translation(point2))
            self.model.frames[fb] = frame
            anchors.append((j.parent, j.parent_pivot.copy(), j.child, point2))
        self.data = self.model.createData()
        return anchors

    def copy(self) -> Closure:
        other = object.__new__(Closure)
        other.__dict__.update(self.__dict__)
        other.data = self.model.createData()
        other._cod = other._decomposition()
        other._last_full = self._last_full.copy()
        return other

    def _decomposition(self):
        return eigenpy.CompleteOrthogonalDecomposition(3 * len(self.frames), len(self.ip))

    def residuals(self, q_full) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q_full)
        oMf = self.data.oMf
        return np.array(
            [np.linalg.norm(oMf[a].translation - oMf[b].translation) for a, b in self.frames]
        )

    def constraint(self, q_full):
        """Stacked loop residuals r (3L,) and their Jacobian Jc (3L, nv_full)."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q_full)
        pin.updateFramePlacements(model, data)
        r, Jc = [], []
        for a, b in self.frames:
            r.append(data.oMf[a].translation - data.oMf[b].translation)
            Ja = pin.getFrameJacobian(model, data, a, LWA)[:3]
            Jb = pin.getFrameJacobian(model, data, b, LWA)[:3]
            Jc.append(Ja - Jb)
        return np.concatenate(r), np.vstack(Jc)

    def close(self, q_full, *, iterations=30, tol=1e-13):
        """Gauss-Newton on the passive loop joints; returns (q_full, worst residual [m])."""
        q_full, r, _ = self._newton(q_full, iterations, tol)
        return q_full, _worst(r)

    def _newton(self, q_full, iterations=30, tol=1e-13):
        """`close`, returning the residuals r and constraint Jacobian Jc at the q_full it
        returns (the last evaluation, which callers reuse instead of another)."""
        q_full = q_full.copy()
        for _ in range(iterations):
            r, Jc = self.constraint(q_full)
            if float(r @ r) < tol * tol:
                return q_full, r, Jc
            self._cod.compute(Jc[:, self.ip])
            q_full[self.ip] -= self._cod.solve(r)
        r, Jc = self.constraint(q_full)
        return q_full, r, Jc

    def velocity_map(self, q_full) -> np.ndarray:
        """S (nv_full, n): v_full = S v for velocities that keep every loop closed."""
        return self._velocity_map(self.constraint(q_full)[1])[0]

    def _velocity_map(self, Jc):
        """(S, pinv of Jc's passive columns) from the constraint Jacobian Jc."""
        S = np.zeros((self.nq_full, self.nv))
        S[self.ia, np.arange(self.nv)] = 1.0
        self._cod.compute(Jc[:, self.ip])
        Jp_pinv = self._cod.pseudoInverse()
        S[self.ip] = -Jp_pinv @ Jc[:, self.ia]
        return S, Jp_pinv

    def _acceleration_bias(self, q_full, v_full, Jp_pinv):
        """b (nv_full,): a_full = S a + b keeps the loops closed (Jc a_full + Jcdot v_full = 0);
        Jp_pinv from `_velocity_map` at q_full."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q_full, v_full, np.zeros(self.nq_full))
        jcdot_v = np.concatenate(
            [
                pin.getFrameClassicalAcceleration(model, data, a, LWA).linear
                - pin.getFrameClassicalAcceleration(model, data, b, LWA).linear
                for a, b in self.frames
            ]
        )
        bias = np.zeros(self.nq_full)
        bias[self.ip] = -Jp_pinv @ jcdot_v
        return bias

    def coupling(self, q, v=None):
        """(q_full, v_full, S, b) for actuated q (and v): the loops closed, v_full = S v and
        a_full = S a + b, from one solve and one constraint Jacobian (None for v_full and b
        without v). For loops solved each call; a parallelogram has `P` and `c`."""
        q = np.asarray(q, dtype=float)
        start, S = self._last_full, self._last_S
        dq = q - start[self.ia]
        if S is not None and np.max(np.abs(dq)) < PREDICT_STEP:
            # Along the loop's tangent first: the Newton step then starts O(dq^2) off the
            # loop instead of O(dq), one constraint evaluation fewer per control cycle.
            start = start + S @ dq
        q_full, Jc = self._solve(q, start)
        self._last_full = q_full
        S, Jp_pinv = self._velocity_map(Jc)
        self._last_S = S
        if v is None:
            return q_full.copy(), None, S, None
        v_full = S @ np.asarray(v, dtype=float)
        return q_full.copy(), v_full, S, self._acceleration_bias(q_full, v_full, Jp_pinv)

    def _affine_coupling(self, q_full0):
        """(P, c) with q_full = P q + c when the loops are affine (parallelograms), else None."""
        P = self.velocity_map(q_full0)
        c = q_full0 - P @ q_full0[self.ia]
        rng = np.random.default_rng(0)
        # Within the limits, and within a radian of home for unlimited joints (a wider sweep
        # could fold a parallelogram through its flat singularity onto the other branch).
        lo = np.maximum(self.limits[:, 0], self.home - 1.0)
        hi = np.minimum(self.limits[:, 1], self.home + 1.0)
        for _ in range(8):
            q = rng.uniform(lo, hi)
            q_full = self.solve(q, q_full0)
            if np.max(np.abs(q_full - (P @ q + c))) > 1e-10:
                return None, None
        return P, c

    def solve(self, q, start) -> np.ndarray:
        """Full configuration for actuated q, continuing from `start` in small steps so the
        solution stays on the same branch of the mechanism."""
        return self._solve(q, start)[0]

    def _solve(self, q, start):
        """`solve`, with the constraint Jacobian at the solution."""
        q_full = start.copy()
        steps = max(1, int(np.ceil(np.max(np.abs(q - start[self.ia])) / 0.1)))
        q0 = start[self.ia].copy()
        for k in range(1, steps + 1):
            q_full[self.ia] = q0 + (q - q0) * k / steps
            q_full, r, Jc = self._newton(q_full)
        residual = _worst(r)
        if residual > 1e-9:
            raise RuntimeError(
                f"{self.description.name}: loop closure did not converge at q={q.tolist()} "
                f"(residual {residual:.2e} m)"
            )
        return q_full, Jc

    def configuration(self, q) -> np.ndarray:
        """(nq_full,) positions of every movable tree joint for actuated q, loops closed."""
        if self.P is not None:
            return self.P @ q + self.c
        return self.coupling(q)[0]


def _worst(r) -> float:
    """The largest loop residual [m] of stacked (3L,) residual vectors."""
    return float(np.max(np.linalg.norm(r.reshape(-1, 3), axis=1)))
