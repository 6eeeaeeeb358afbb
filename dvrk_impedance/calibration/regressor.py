"""The gravity regressor of a robot in its actuated joints, per body of its ADF file, and its
identifiable base parameters.

Gravity is linear in each body's mass m and first moment h = m c (c: its centre of mass in
the body's own ADF frame): g(q) = Y(q) phi with phi = [m_1, h_1, m_2, h_2, ...] (4 per moving
body). Pinocchio's joint torque regressor at zero velocity and acceleration gives the tree's
columns per joint (mass and first moment in the joint frame); a body placed at T in its
joint's frame enters them as m_j += m, h_j += m p_T + R_T h. Loops enter through their
coupling: g = S^T g_full, so Y = S^T Y_full (S = closure.P for a parallelogram).

Only some combinations of phi move g (bodies on one joint, links whose first moment lies on
an axis, ...): QR with column pivoting of a stacked regressor keeps the independent columns
(the base parameters) and expresses the others in them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg

RANK_TOLERANCE = 1e-9  # |R_kk| / |R_00| below which a pivoted column adds nothing
STRUCTURAL_SAMPLES = 60  # random configurations that reveal the structural base parameters


class GravityRegressor:
    """Y(q) (n, 4 B) for the B moving bodies with mass of a `Robot`, q (n,) actuated [rad].

    bodies: body names (columns 4k..4k+3 are body k's m [kg], h [kg m] in its frame);
    phi_nominal: (4 B,) the description's parameters.
    """

    def __init__(self, robot):
        self.robot = robot
        model = robot.model
        self._data = model.createData()
        self._zero = np.zeros(model.nv)
        d = robot.description
        self.bodies, blocks, phi = [], [], []
        for name, body in d.bodies.items():
            frame = model.frames[model.getFrameId(name)]
            if name == d.root or body.mass <= 0 or frame.parentJoint == 0:
                continue
            # Body parameters (m, h) -> the joint's (m, h, 0...) columns of Pinocchio's regressor.
            R, p = frame.placement.rotation, frame.placement.translation
            A = np.zeros((10, 4))
            A[0, 0] = 1.0
            A[1:4, 0] = p
            A[1:4, 1:4] = R
            j = frame.parentJoint - 1
            blocks.append((j, A))
            self.bodies.append(name)
            phi += [body.mass, *(body.mass * body.com)]
        self.phi_nominal = np.array(phi, dtype=float)
        self.n_parameters = len(phi)
        self._columns = np.zeros((10 * (model.njoints - 1), self.n_parameters))
        for k, (j, A) in enumerate(blocks):
            self._columns[10 * j : 10 * j + 10, 4 * k : 4 * k + 4] = A

    def full(self, q_full) -> np.ndarray:
        """(nv_full, 4 B) regressor of the tree at its full configuration q_full."""
        model = self.robot.model
        Y = pin.computeJointTorqueRegressor(model, self._data, q_full, self._zero, self._zero)
        return Y @ self._columns

    def __call__(self, q) -> np.ndarray:
        """(n, 4 B) regressor in the actuated joints at q (n,) [rad or m]."""
        robot = self.robot
        closure = robot.closure
        if closure is None:
            return self.full(np.asarray(q, dtype=float))
        if closure.P is not None:
            S, q_full = closure.P, closure.P @ np.asarray(q, dtype=float) + closure.c
        else:
            q_full, _, S, _ = closure.coupling(q)
        return S.T @ self.full(q_full)

    def stack(self, Q) -> np.ndarray:
        """(N n, 4 B) regressors of N configurations Q (N, n), one block of n rows each."""
        return np.vstack([self(q) for q in np.atleast_2d(Q)])

    def gravity_torque(self, q, phi) -> np.ndarray:
        """(n,) gravity torque [N m] at q of the parameters phi (4 B,), springs not included."""
        return self(q) @ phi

    def structural_rank(self, seed: int = 0) -> tuple[int, int]:
        """(base parameter count, configurations that reached it) over random configurations
        inside the joint limits: what a well-spread excitation identifies."""
        rng = np.random.default_rng(seed)
        lo, hi = limits_box(self.robot)
        W = self.stack(rng.uniform(lo, hi, size=(STRUCTURAL_SAMPLES, len(lo))))
        n = len(lo)
        rank = base_parameters(W).rank
        fewest, most = 1, STRUCTURAL_SAMPLES  # the rank only grows with rows: bisect
        while fewest < most:
            k = (fewest + most) // 2
            if base_parameters(W[: k * n]).rank < rank:
                fewest = k + 1
            else:
                most = k
        return rank, fewest


def limits_box(robot, margin: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (n,): the joint limits shrunk by `margin` of their range on each side, and
    within pi of home for joints whose range exceeds a turn (gravity repeats every turn)."""
    lo, hi = np.array(robot.joint_limits, dtype=float).T
    span = hi - lo
    lo, hi = lo + margin * span, hi - margin * span
    lo = np.maximum(lo, robot.home - np.pi)
    hi = np.minimum(hi, robot.home + np.pi)
    return lo, hi


@dataclass
class BaseParameters:
    """Base parameters of a stacked regressor W (rows, p) by QR with column pivoting.

    independent: (rank,) column indices kept; dependent: the others; combination: (rank,
    p - rank) with W[:, dependent] = W[:, independent] @ combination, so that W phi =
    W[:, independent] @ theta, theta = phi[independent] + combination @ phi[dependent].
    """

    rank: int
    independent: np.ndarray
    dependent: np.ndarray
    combination: np.ndarray

    def theta(self, phi) -> np.ndarray:
        """(rank,) base parameters of the physical parameters phi (p,)."""
        phi = np.asarray(phi, dtype=float)
        return phi[self.independent] + self.combination @ phi[self.dependent]


def base_parameters(W) -> BaseParameters:
    """The independent columns of W (scaled to unit norm first, so units do not choose)."""
    W = np.asarray(W, dtype=float)
    norms = np.linalg.norm(W, axis=0)
    # Rounding leaves ~1e-15 in columns gravity never moves (a vertical axis's link): scaled to
    # unit norm, such noise would pass for an independent column.
    live = norms > RANK_TOLERANCE * max(float(norms.max(initial=0.0)), 1e-300)
    scaled = np.where(live, W / np.where(live, norms, 1.0), 0.0)
    R, pivots = scipy.linalg.qr(scaled, mode="r", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > RANK_TOLERANCE * diag[0])) if diag.size and diag[0] > 0 else 0
    independent, dependent = np.sort(pivots[:rank]), np.sort(pivots[rank:])
    combination = np.zeros((rank, len(dependent)))
    if rank and len(dependent):
        combination = np.linalg.lstsq(W[:, independent], W[:, dependent], rcond=None)[0]
    return BaseParameters(rank, independent, dependent, combination)


def condition_number(W, base: BaseParameters) -> float:
    """Condition number of the base regressor, columns scaled to unit norm."""
    Wb = np.asarray(W, dtype=float)[:, base.independent]
    norms = np.linalg.norm(Wb, axis=0)
    return float(np.linalg.cond(Wb / norms)) if Wb.size else float("inf")
