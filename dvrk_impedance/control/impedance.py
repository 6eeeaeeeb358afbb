"""Cartesian impedance with inertia shaping: the controller's main law (pure numpy).

Conventions as in `dvrk_impedance.control.laws` (base-frame (6,) task vectors [linear;
angular], ``e = x - x_d``, ``F_ext`` the wrench the environment puts on the robot).
"""

from __future__ import annotations

import eigenpy
import numpy as np
import pinocchio as pin

from dvrk_impedance.control.laws import UNCHANGED, Law
from dvrk_impedance.control.limits import validate_gain
from dvrk_impedance.control.task_space import TaskInertia, modal_damping_from_factor

__all__ = ["CartesianImpedance", "DAMPING_DESIGNS"]

DAMPING_DESIGNS = ("diagonal", "modal")


def _block_diagonal(W, k):
    """Writable view of the diagonal of the k-th 6x6 block of a C-ordered (6, 18) W: the
    flat index of W[i, 6k + i] is 18 i + 6k + i = 6k + 19 i."""
    return W.reshape(-1)[6 * k :: 19]


class CartesianImpedance(Law):
    """Cartesian impedance with inertia shaping (Ott-style), optional nullspace posture.

    With e = x - x_d (`task_space.pose_error`), e_dot = J v - v_d, Lambda the task inertia,
    K the stiffness, D the damping and M_d the desired inertia:

        F   = (Lambda M_d^-1 - I) F_ext - Lambda M_d^-1 (D e_dot + K e)
              + Lambda a_d + Lambda (J M^-1 C v - Jdot v)          # feed-forward
        tau = J^T F + N^T tau_0 + g(q)                             # g: gravity compensation

    so the closed loop behaves as M_d e_ddot + D e_dot + K e = F_ext per axis. The
    feed-forward terms (``use_feedforward``) cancel the target acceleration and the
    task-space Coriolis/centrifugal force mu x_dot = Lambda (J M^-1 C v - Jdot v); they hold
    ``terms.c`` = C v only, never gravity: gravity enters once, as g(q) from the gravity
    model, and only with ``use_gravity_compensation`` (off when the arm adds its own).

    inertia M_d None (or empty): M_d = Lambda, then F_ext cancels (no force sensor needed)
    and F = -(D e_dot + K e) (+ feed-forward). M_d given (6,) [kg; kg m^2]: F_ext is needed
    to shape the inertia; without it (None) it is taken as zero, so contact response follows
    Lambda rather than M_d.

    Damping: D (6,) directly, or a damping ratio zeta (scalar or (6,)). With M_d given,
    D_ii = 2 zeta sqrt(M_d,ii K_ii) (exact, the loop is diagonal). With M_d = Lambda,
    ``damping_design`` picks "diagonal": D_ii = 2 zeta sqrt(Lambda_ii K_ii), updated every
    cycle (cheap, exact only for a diagonal Lambda; on the MTM, whose y/z task inertia is
    strongly coupled, a zeta = 1 step along x+y+z overshoots ~5%), or "modal":
    `task_space.modal_damping`, a full D giving zeta in every mode of (Lambda, K) (that step:
    no overshoot on the shipped arms; ~8 us more per cycle).

    Nullspace (n > 6: the LBR and the 7-joint MTM): tau_0 = K_null (q_null - q) - D_null v,
    projected with N^T = I - J^T J^T#, J^T# = Lambda J M^-1 (dynamically consistent), so the
    posture torque produces no task-space acceleration. q_null defaults to the first q.

    Lambda: eigenvalues capped at max_task_inertia near singularities (see TaskInertia).
    Gains change through first-order filters (gain_time_constant [s]). After each call,
    ``e``, ``e_dot``, ``F``, ``damping`` and ``Lambda`` hold the last cycle's values.
    """

    DAMPING_DESIGNS = DAMPING_DESIGNS

    def __init__(
        self,
        robot,
        stiffness,
        *,
        damping=None,
        damping_ratio=None,
        inertia=None,
        nullspace_stiffness=0.0,
        nullspace_damping=0.0,
        q_null=None,
        use_gravity_compensation=True,
        use_feedforward=True,
        damping_design="diagonal",
        max_task_inertia=1e3,
        dt=1e-3,
        max_torque_rate=None,
        gain_time_constant=0.0,
    ):
        super().__init__(
            robot, dt=dt, max_torque_rate=max_torque_rate, gain_time_constant=gain_time_constant
        )
        if damping_design not in DAMPING_DESIGNS:
            raise ValueError(
                f"damping_design: expected one of {DAMPING_DESIGNS}, got {damping_design!r}"
            )
        self.damping_design = damping_design
        self._modal = damping_design == "modal"
        self.use_gravity_compensation = bool(use_gravity_compensation)
        self.use_feedforward = bool(use_feedforward)
        self._task_inertia = TaskInertia(self.n, max_task_inertia)
        self._eig = eigenpy.SelfAdjointEigenSolver(6)
        self.q_null = None
        self._inertia = None  # filter of M_d; None: M_d = Lambda
        self._use_ratio = True  # damping from damping_ratio, else given
        # Per-cycle buffers. y = [u; -e; -e_dot] and W = [Lambda, diag(K), diag(D)] (6x18), so
        # with M_d = Lambda and a diagonal D the task force is one product F = W y: three
        # numpy calls fewer than forming K e + D e_dot and Lambda u apart.
        self._y = np.zeros(18)
        self._u, self._ne, self._ne_dot = self._y[:6], self._y[6:12], self._y[12:]
        self._ne_p, self._ne_r = self._ne[:3], self._ne[3:]
        self._W = np.zeros((6, 18))
        self._W_Lambda = self._W[:, :6]
        self._W_stiffness = _block_diagonal(self._W, 1)
        self._W_damping = _block_diagonal(self._W, 2)
        self.F = np.zeros(6)
        self.Lambda = np.eye(6)
        self._modal_D = np.zeros((6, 6))
        if damping is None and damping_ratio is None:
            damping_ratio = 1.0
        self.set_gains(
            stiffness=stiffness,
            damping=damping,
            damping_ratio=damping_ratio,
            inertia=inertia,
            nullspace_stiffness=nullspace_stiffness,
            nullspace_damping=nullspace_damping,
        )
        if q_null is not None:
            self.set_posture(q_null)

    @property
    def e(self):
        """Last task error e = x - x_d (6,) [m; rad] (copy)."""
        return -self._ne

    @property
    def e_dot(self):
        """Last task error rate J v - v_d (6,) [m/s; rad/s] (copy)."""
        return -self._ne_dot

    @property
    def damping(self):
        """Last applied damping (6,) diagonal or (6, 6) (modal design) (copy)."""
        if self._damping is not None:
            return self._damping.copy()
        if self._modal:
            return np.array(self._modal_D)
        return self._W_damping.copy()

    @property
    def inertia(self):
        """Applied desired inertia M_d (6,) or None (M_d = Lambda)."""
        return None if self._inertia is None else self._inertia.value

    def set_posture(self, q_null):
        """Nullspace posture q_null (n,) [rad]."""
        q_null = np.array(q_null, dtype=float)
        if q_null.shape != (self.n,) or not np.all(np.isfinite(q_null)):
            raise ValueError(f"q_null: expected {self.n} finite values [rad], got {q_null!r}")
        self.q_null = q_null

    def set_gains(
        self,
        stiffness=UNCHANGED,
        damping=UNCHANGED,
        damping_ratio=UNCHANGED,
        inertia=UNCHANGED,
        nullspace_stiffness=UNCHANGED,
        nullspace_damping=UNCHANGED,
    ):
        """Change gains; every argument is validated before any is applied (atomic).

        stiffness K (6,) [N/m x3, N m/rad x3]; damping D (6,) [N s/m x3, N m s/rad x3] or
        damping_ratio zeta (scalar or (6,)); giving one selects that damping mode. inertia
        M_d (6,) > 0 [kg x3, kg m^2 x3] or None / empty (M_d = Lambda). nullspace_stiffness,
        nullspace_damping: (n,) or scalar [N m/rad, N m s/rad]. Numeric changes pass through
        the gain filter; damping/inertia mode switches jump.
        """
        given = (damping is not UNCHANGED and damping is not None) and (
            damping_ratio is not UNCHANGED and damping_ratio is not None
        )
        if given:
            raise ValueError(
                "gains damping and damping_ratio: give one, got "
                f"damping={damping!r} and damping_ratio={damping_ratio!r}"
            )
        new, snap = {}, set()
        use_ratio, shaped = self._use_ratio, self._inertia is not None
        if stiffness is not UNCHANGED:
            new["stiffness"] = validate_gain("stiffness", stiffness, 6)
        if damping is not UNCHANGED and damping is not None:
            new["damping"] = validate_gain("damping", damping, 6)
            use_ratio = False
        if damping_ratio is not UNCHANGED and damping_ratio is not None:
            new["damping_ratio"] = validate_gain("damping_ratio", damping_ratio, 6,
                                                 allow_scalar=True)  # fmt: skip
            use_ratio = True
        if inertia is not UNCHANGED:
            if inertia is None or np.size(inertia) == 0:
                shaped = False
            else:
                new["inertia"] = validate_gain("inertia", inertia, 6, positive=True)
                if not shaped:
                    snap.add("inertia")
                shaped = True
        for name, value in (
            ("nullspace_stiffness", nullspace_stiffness),
            ("nullspace_damping", nullspace_damping),
        ):
            if value is not UNCHANGED:
                new[name] = validate_gain(name, value, self.n, allow_scalar=True)
        # The damping mode switch jumps: a filtered blend of D and zeta has no meaning.
        if use_ratio != self._use_ratio:
            snap.update(("damping", "damping_ratio"))
        # Everything validated: apply.
        self._commit(new, snap)
        self._use_ratio = use_ratio
        self._inertia = self._filters["inertia"] if shaped else None
        self._refresh()

    def _refresh(self):
        """Per-cycle constants from the applied gains (after a change or a filter step)."""
        f = self._filters
        K = self._stiffness = f["stiffness"].value
        self._inertia_inv = None if self._inertia is None else 1.0 / self._inertia.value
        self._c_ratio = None  # diagonal design: D_ii = sqrt(Lambda_ii c), c = 4 zeta^2 K
        self._Z2 = None  # modal design: 2 sqrt(zeta_i zeta_j)
        if not self._use_ratio:
            self._damping = f["damping"].value
        elif self._inertia is not None:
            self._damping = 2.0 * f["damping_ratio"].value * np.sqrt(self._inertia.value * K)
        else:
            self._damping = None  # from Lambda, every cycle
            z = f["damping_ratio"].value
            self._c_ratio = 4.0 * z * z * K
            self._Z2 = 2.0 * np.sqrt(np.outer(z, z))
        self._W_stiffness[:] = K
        if self._damping is not None:
            self._W_damping[:] = self._damping
        Kn, Dn = f["nullspace_stiffness"].value, f["nullspace_damping"].value
        self._Kn_on = bool(Kn.any())
        self._null_on = self.n > 6 and (self._Kn_on or bool(Dn.any()))
        self._Kn, self._Dn = Kn, Dn

    def _posture_torque(self, q, v):
        """tau_0 = K_null (q_null - q) - D_null v (n,) (nullspace on)."""
        q_null = self.q_null
        if q_null is None:
            self.q_null = q_null = np.array(q, dtype=float)
        if self._Kn_on:
            tau0 = self._Kn * (q_null - q)
            tau0 -= self._Dn * v
            return tau0
        tau0 = self._Dn * v  # damping only: two numpy calls fewer
        return np.negative(tau0, out=tau0)

    def torque(self, q, v, target, F_ext=None, *, dt=None, terms=None):
        """One control cycle.

        q, v: (n,) [rad, rad/s]; target: CartesianTarget (base frame); F_ext: (6,) measured
        wrench on the robot at the tip [N; N m] (base frame) or None. dt: period [s] (default
        self.dt). terms: robot.compute(q, v) if already computed. Returns tau (n,) [N m].
        """
        # Hot path (~14 us on the MTM, plus robot.compute): few numpy calls, .dot (cheaper
        # than @ on tiny arrays), constants precomputed in _refresh, buffers reused.
        if dt is None:
            dt = self.dt
        if self._moving:
            self._step_gains(dt)
            self._refresh()
        if terms is None:
            terms = self.robot.compute(q, v)
        J = terms.J
        oMee, oMd = terms.oMee, target.oMd
        # -e = [p_d - p; log3(R_d R^T)] (log3(R_d R^T) = -log3(R R_d^T)), see pose_error
        np.subtract(oMd[:3, 3], oMee[:3, 3], out=self._ne_p)
        self._ne_r[:] = pin.log3(oMd[:3, :3].dot(oMee[:3, :3].T))
        ne_dot = self._ne_dot
        J.dot(v, out=ne_dot)
        np.subtract(target.v_d, ne_dot, out=ne_dot)  # -e_dot = v_d - J v
        self.Lambda, MinvJT = Lam, MinvJT = self._task_inertia(terms.M, J)

        # u: task acceleration (per unit Lambda) the law adds; J M^-1 b is the acceleration the
        # joint torques b would cause and that the law cancels (Coriolis, nullspace torque).
        tau0 = self._posture_torque(q, v) if self._null_on else None
        u = self._u
        if self.use_feedforward:
            MinvJT.T.dot(terms.c if tau0 is None else terms.c - tau0, out=u)  # b = C v - tau_0
            u -= terms.Jdot_v
            u += target.a_d
        elif tau0 is not None:
            MinvJT.T.dot(tau0, out=u)
            np.negative(u, out=u)
        else:
            u[:] = 0.0
        self.F = F = self._task_force(Lam, F_ext)

        tau = J.T.dot(F)
        if tau0 is not None:
            tau += tau0
        if self.use_gravity_compensation:
            tau += terms.g
        return self.limits.apply(tau, dt)

    def _task_force(self, Lam, F_ext):
        """F (6,) [N; N m] from the cycle's u, -e, -e_dot (in self._y) and Lambda."""
        D = self._damping
        if self._inertia_inv is None and (D is not None or not self._modal):
            # M_d = Lambda, diagonal D: F = Lambda u - K e - D e_dot = W y (F_ext drops out).
            if D is None:  # D_ii = 2 zeta sqrt(Lambda_ii K_ii) = sqrt(Lambda_ii c)
                W_D = self._W_damping
                np.multiply(Lam.diagonal(), self._c_ratio, out=W_D)
                np.sqrt(W_D, out=W_D)
            self._W_Lambda[:] = Lam
            return self._W.dot(self._y)
        if D is None:  # modal design, M_d = Lambda
            L = self._task_inertia.llt_A.matrixL()
            D = modal_damping_from_factor(Lam, self._stiffness, L, self._Z2, self._eig)
            self._modal_D = D
        nw = self._stiffness * self._ne  # -w = -(K e + D e_dot)
        nw += D.dot(self._ne_dot) if D.ndim == 2 else D * self._ne_dot
        if self._inertia_inv is None:
            F = Lam.dot(self._u)
            F += nw
            return F
        if F_ext is not None:
            nw += F_ext
        nw *= self._inertia_inv  # M_d^-1 (F_ext - D e_dot - K e)
        nw += self._u
        F = Lam.dot(nw)
        if F_ext is not None:
            F -= F_ext
        return F
