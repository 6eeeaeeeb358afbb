"""Task-space math of the Cartesian laws: pose error, task inertia, modal damping.

Conventions as in `dvrk_impedance.control.laws`: (6,) task vectors [linear; angular] in base
axes at the end-effector origin; Lambda (6,6) [kg; kg m^2].
"""

from __future__ import annotations

import math

import eigenpy
import numpy as np
import pinocchio as pin

__all__ = [
    "TaskInertia",
    "modal_damping",
    "modal_damping_from_factor",
    "pose_error",
    "task_inertia",
]


def pose_error(oMee, oMd, out=None):
    """Task error e = x - x_d (6,): [p - p_d [m]; R_d log3(R_d^T R) [rad]], base frame.

    oMee, oMd: (4, 4) current and desired end-effector poses in the base frame. The
    orientation part is the rotation vector taking R_d to R, on SO(3) (not Euler angles),
    expressed in base axes. It is computed as log3(R R_d^T), the same vector
    (R R_d^T = R_d (R_d^T R) R_d^T and log3 is equivariant), one 3x3 product cheaper.
    """
    e = np.empty(6) if out is None else out
    np.subtract(oMee[:3, 3], oMd[:3, 3], out=e[:3])
    e[3:] = pin.log3(oMee[:3, :3].dot(oMd[:3, :3].T))
    return e


class TaskInertia:
    """Lambda = (J M^-1 J^T)^-1 with a bounded inverse near singularities.

    Near a singularity A = J M^-1 J^T loses rank and Lambda blows up along the lost
    direction, so the eigenvalues of Lambda are capped at ``max_inertia`` (equivalently A's
    eigenvalues floored at 1/max_inertia): exact away from singularities, bounded and
    continuous near them. trace(Lambda) >= lambda_max(Lambda) is the cheap test that the cap
    is inactive; only otherwise an eigendecomposition runs. The cap mixes kg and kg m^2 since
    A mixes translation and rotation rows, as any scalar regulariser of A would; pick it
    above the largest expected task inertia.

    Two forms. ``__call__``: Cholesky of M, then of A; after it ``llt_A`` holds the Cholesky
    factor of Lambda^-1 (capped or not). `solve`: Lambda together with a task force
    Lambda (J M^-1 b - r), from one LDL^T of the (n+6) KKT matrix [[M, J^T], [J, 0]]; its
    solution for the right-hand side [b, 0; r, -I] is [., .; Lambda (J M^-1 b - r), Lambda]
    (a third of the numpy calls of the two Cholesky factors and the products around them).
    """

    def __init__(self, n, max_inertia):
        if not (max_inertia > 0.0 and math.isfinite(max_inertia)):
            raise ValueError(f"max_task_inertia: expected finite > 0, got {max_inertia!r}")
        self.max_inertia = float(max_inertia)
        self.llt_M = eigenpy.LLT(n)
        self.llt_A = eigenpy.LLT(6)
        self.eig = eigenpy.SelfAdjointEigenSolver(6)
        self.I6 = np.eye(6)
        self.capped = False  # last call hit the singularity cap
        # KKT matrix (lower triangle read: M and J) and right-hand side [b, 0; r, -I].
        self._kkt = np.zeros((n + 6, n + 6))
        self._kkt_M, self._kkt_J = self._kkt[:n, :n], self._kkt[n:, :n]
        self._ldlt = eigenpy.LDLT(n + 6)
        self._rhs = np.zeros((n + 6, 7))
        self._rhs[n:, 1:] = -self.I6
        self.br = self._rhs[:, 0]  # [b; r], filled by the caller
        self.b, self.r = self.br[:n], self.br[n:]
        self._n = n

    def __call__(self, M, J):
        """M (n,n), J (6,n) -> (Lambda (6,6), M^-1 J^T (n,6))."""
        llt_M = self.llt_M
        llt_M.compute(M)
        MinvJT = llt_M.solve(J.T)
        A = J.dot(MinvJT)
        llt_A = self.llt_A
        llt_A.compute(A)
        if llt_A.info() == _SUCCESS:
            Lam = llt_A.solve(self.I6)
            # sum of a list: a third of the cost of ndarray.trace() on 6x6
            if sum(Lam.diagonal().tolist()) <= self.max_inertia:
                self.capped = False
                return Lam, MinvJT
        self.capped = True
        self.eig.compute(0.5 * (A + A.T))
        w = np.maximum(self.eig.eigenvalues(), 1.0 / self.max_inertia)
        V = self.eig.eigenvectors()
        llt_A.compute((V * w).dot(V.T))
        return (V / w).dot(V.T), MinvJT

    def solve(self, M, J, factor=False):
        """M (n,n), J (6,n), with ``self.b`` (n,) and ``self.r`` (6,) (or ``br``) filled ->
        (Lambda (6,6), f = Lambda (J M^-1 b - r) (6,)), capped as `__call__`. factor: by the
        Cholesky form, keeping ``llt_A``; it also runs when the KKT form hits the cap."""
        if not factor:
            self._kkt_M[:] = M
            self._kkt_J[:] = J
            ldlt = self._ldlt
            ldlt.compute(self._kkt)
            X = ldlt.solve(self._rhs)
            n = self._n
            Lam = X[n:, 1:]
            # No info() (a third of the solve's cost): Eigen's LDL^T only fails on a NaN or
            # a zero pivot; a NaN fails both tests, and a zero pivot (a Jacobian row of
            # zeros) leaves a zero on Lambda's diagonal, which a positive definite one lacks.
            d = Lam.diagonal().tolist()
            if min(d) > 0.0 and sum(d) <= self.max_inertia:
                self.capped = False
                return Lam, X[n:, 0]
        Lam, MinvJT = self(M, J)
        f = MinvJT.T.dot(self.b)
        f -= self.r
        return Lam, Lam.dot(f)


_SUCCESS = eigenpy.ComputationInfo.Success


def task_inertia(M, J, max_inertia=1e3):
    """Lambda (6,6) [kg; kg m^2] = (J M^-1 J^T)^-1, eigenvalues capped at max_inertia.

    M: (n,n) joint inertia, J: (6,n) LOCAL_WORLD_ALIGNED Jacobian. Convenience wrapper of
    the per-cycle implementation used by :class:`CartesianImpedance`.
    """
    M = np.asarray(M, dtype=float)
    return TaskInertia(M.shape[0], max_inertia)(M, np.asarray(J, dtype=float))[0].copy()


def modal_damping(Lam, K, zeta, L=None):
    """D (6,6) making Lambda e_ddot + D e_dot + K e = 0 damped with ratio zeta in every mode.

    Double diagonalisation (Albu-Schaeffer et al. 2003): with Lambda = F F^T and
    F^-1 K F^-T = U W U^T, the modes z = (F^-T U)^-1 e decouple and D = 2 zeta G W^1/2 G^T,
    G = F U. The per-axis rule D_ii = 2 zeta sqrt(Lambda_ii K_ii) is only right for a
    diagonal Lambda; with the MTM's coupled y/z inertia it overshoots a zeta = 1 step by ~5%.
    Lam (6,6) [kg; kg m^2], K (6,) stiffness, zeta scalar or (6,) (per-axis values enter as
    sqrt(zeta_i zeta_j), exact when uniform). L: lower Cholesky factor of Lambda^-1 if known.
    """
    if L is None:
        L = np.linalg.cholesky(np.linalg.inv(Lam))
    Z2 = 2.0 * np.sqrt(np.outer(zeta, zeta))
    return modal_damping_from_factor(Lam, np.asarray(K, float), L, Z2)


def modal_damping_from_factor(Lam, K, L, Z2, eig=None):
    """The per-cycle form of :func:`modal_damping`: L the lower Cholesky factor of Lambda^-1,
    Z2 (6,6) = 2 sqrt(zeta_i zeta_j), eig a reusable 6x6 eigen solver."""
    # Lambda^-1 = L L^T, so F = L^-T (Lambda = F F^T), F^-1 K F^-T = L^T K L, G = Lambda L U.
    eig = eigenpy.SelfAdjointEigenSolver(6) if eig is None else eig
    eig.compute(L.T.dot(K[:, None] * L))
    G = Lam.dot(L.dot(eig.eigenvectors()))
    D = (G * np.sqrt(np.maximum(eig.eigenvalues(), 0.0))).dot(G.T)
    D *= Z2
    return D
