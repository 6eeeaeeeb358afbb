"""Cartesian impedance with inertia shaping: the controller's main law (pure numpy).

Conventions as in `dvrk_impedance.control.laws` (base-frame (6,) task vectors [linear;
angular], ``e = x - x_d``, ``F_ext`` the wrench the environment puts on the robot).
"""

from __future__ import annotations

import eigenpy
import numpy as np
import pinocchio as pin

from dvrk_impedance.control.laws import UNCHANGED, Law
from dvrk_impedance.control.limits import GainFilter, validate_gain
from dvrk_impedance.control.task_space import TaskInertia, modal_damping_from_factor

__all__ = ["CartesianImpedance", "DAMPING_DESIGNS"]

DAMPING_DESIGNS = ("diagonal", "modal")
# Per-side gains: e_i > SIDE_TOLERANCE [m or rad] is the positive side. At the spring's centre
# the orientation error is rounding (log3 of R R^T: 1e-17, of either sign, engine-dependent),
# which must not pick a side; the dVRK's e_i > 0, but for noise 1e-5 of a micrometre.
SIDE_TOLERANCE = 1e-12


def _block_diagonal(W, k):
    """Writable view of the diagonal of the k-th 6x6 block of a C-ordered (6, m) W: the
    flat index of W[i, 6k + i] is m i + 6k + i."""
    return W.reshape(-1)[6 * k :: W.shape[1] + 1]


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

    Per side (the dVRK's servo_ci, its osaCartesianImpedanceController): stiffness_negative
    and damping_negative (6,) give the gains of the negative side of each axis; each period,
    axis i takes the positive side's (stiffness, damping) where e_i > 0 and the negative
    side's where e_i <= 0 (0 within SIDE_TOLERANCE; base axes; the side by the pose error,
    the damping with it). With a damping ratio, the side's D follows the side's K. None:
    the side is the positive one (symmetric, the law above unchanged). One side stiff and
    the other 0 makes a wall.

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
        stiffness_negative=None,
        damping_negative=None,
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
        self._use_gravity_compensation = bool(use_gravity_compensation)
        self._use_feedforward = bool(use_feedforward)
        self._task_inertia = TaskInertia(self.n, max_task_inertia)
        self._eig = eigenpy.SelfAdjointEigenSolver(6)
        self.q_null = None
        self._inertia = None  # filter of M_d; None: M_d = Lambda
        self._use_ratio = True  # damping from damping_ratio, else given
        self._sides = None  # per-side gains (_refresh), None while symmetric
        # Per-cycle buffers. y = [-e; -e_dot] and W = [diag(K), diag(D)] (6x12): K e + D e_dot
        # in one product.
        self._y = np.zeros(12)
        self._ne, self._ne_dot = self._y[:6], self._y[6:]
        self._ne_p, self._ne_r = self._ne[:3], self._ne[3:]
        self._W = np.zeros((6, 12))
        self._W_stiffness = _block_diagonal(self._W, 0)
        self._W_damping = _block_diagonal(self._W, 1)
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
            stiffness_negative=stiffness_negative,
            damping_negative=damping_negative,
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
    def use_gravity_compensation(self):
        """Add g(q) (off when the arm adds its own)."""
        return self._use_gravity_compensation

    @use_gravity_compensation.setter
    def use_gravity_compensation(self, on):
        self._use_gravity_compensation = bool(on)
        self._refresh()

    @property
    def use_feedforward(self):
        """Cancel the target acceleration and the task-space Coriolis force."""
        return self._use_feedforward

    @use_feedforward.setter
    def use_feedforward(self, on):
        self._use_feedforward = bool(on)
        self._refresh()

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
        stiffness_negative=UNCHANGED,
        damping_negative=UNCHANGED,
    ):
        """Change gains; every argument is validated before any is applied (atomic).

        stiffness K (6,) [N/m x3, N m/rad x3]; damping D (6,) [N s/m x3, N m s/rad x3] or
        damping_ratio zeta (scalar or (6,)); giving one selects that damping mode. inertia
        M_d (6,) > 0 [kg x3, kg m^2 x3] or None / empty (M_d = Lambda). nullspace_stiffness,
        nullspace_damping: (n,) or scalar [N m/rad, N m s/rad]. stiffness_negative,
        damping_negative: (6,) the negative side's K and D (see the class docstring), None or
        empty: as the positive side; damping_negative needs a given damping. Numeric changes
        pass through the gain filter (a side that appears starts from the positive side's
        applied gain; one that goes jumps to it); damping/inertia mode switches jump.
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
        drop, sided = set(), {}
        for name, value in (
            ("stiffness_negative", stiffness_negative),
            ("damping_negative", damping_negative),
        ):
            if value is UNCHANGED:
                sided[name] = name in self._filters
            elif value is None or np.size(value) == 0:
                drop.add(name)
                sided[name] = False
            else:
                new[name] = validate_gain(name, value, 6)
                sided[name] = True
        if use_ratio and sided["damping_negative"]:
            raise ValueError(
                "gain damping_negative: a damping per side needs a given damping (with "
                "damping_ratio, each side's damping follows its stiffness)"
            )
        # The damping mode switch jumps: a filtered blend of D and zeta has no meaning.
        if use_ratio != self._use_ratio:
            snap.update(("damping", "damping_ratio", "damping_negative"))
        # Everything validated: apply.
        for name in drop:
            self._filters.pop(name, None)
        for name, positive in (("stiffness_negative", "stiffness"),
                               ("damping_negative", "damping")):  # fmt: skip
            if name in new and name not in self._filters:  # from the positive side's gain
                start = self._filters[positive].value if positive in self._filters else new[name]
                self._filters[name] = GainFilter(start, self.gain_time_constant)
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
        sided = "stiffness_negative" in f or "damping_negative" in f
        self._sides = self._side_gains(f, K) if sided else None
        Kn, Dn = f["nullspace_stiffness"].value, f["nullspace_damping"].value
        self._null_on = self.n > 6 and bool(Kn.any() or Dn.any())
        self._joint_map = self._build_joint_map(Kn, Dn)

    def _side_gains(self, f, K):
        """(negative, positive) per-period constants of each side: K, and D (given or from
        zeta and M_d) or c = 4 zeta^2 K (D from Lambda), with the formulas of _refresh."""
        K_neg = f["stiffness_negative"].value if "stiffness_negative" in f else K
        sides = {"K": (K_neg, K), "D": None, "c": None}
        if not self._use_ratio:
            D = f["damping"].value
            sides["D"] = (f["damping_negative"].value if "damping_negative" in f else D, D)
        elif self._inertia is not None:
            z, M_d = f["damping_ratio"].value, self._inertia.value
            sides["D"] = tuple(2.0 * z * np.sqrt(M_d * k) for k in (K_neg, K))
        else:
            z = f["damping_ratio"].value
            sides["c"] = tuple(4.0 * z * z * k for k in (K_neg, K))
        return sides

    def _select_sides(self):
        """The gains of the side each axis' error is on (e_i > 0: positive), this period."""
        sides, positive = self._sides, self._ne < -SIDE_TOLERANCE  # e > tolerance
        self._stiffness = K = np.where(positive, sides["K"][1], sides["K"][0])
        self._W_stiffness[:] = K
        if sides["D"] is not None:
            self._damping = D = np.where(positive, sides["D"][1], sides["D"][0])
            self._W_damping[:] = D
        else:
            self._c_ratio = np.where(positive, sides["c"][1], sides["c"][0])

    def _build_joint_map(self, Kn, Dn):
        """G (2n+6, 5n+12) with G x = [s; b; r] for x = [q; v; q_null; g; C v; Jdot v; a_d]:
        s = tau_0 (+ g) the joint torque added to J^T F, b = (C v) - tau_0 and r = (Jdot v
        - a_d) the right-hand side of TaskInertia.solve (feed-forward terms in parentheses),
        tau_0 = K_null (q_null - q) - D_null v. Affine in the state: one product per cycle
        instead of a dozen numpy calls."""
        n = self.n
        G = np.zeros((2 * n + 6, 5 * n + 12))
        s, b, r = G[:n], G[n : 2 * n], G[2 * n :]
        q, v, q_null, g, c = (slice(k * n, (k + 1) * n) for k in range(5))
        Jdot_v, a_d = slice(5 * n, 5 * n + 6), slice(5 * n + 6, 5 * n + 12)
        if self._null_on:
            for row, sign in ((s, 1.0), (b, -1.0)):  # + tau_0 in s, - tau_0 in b
                row[:, q] = np.diag(-sign * Kn)
                row[:, v] = np.diag(-sign * Dn)
                row[:, q_null] = np.diag(sign * Kn)
        eye = np.eye(n)
        if self._use_gravity_compensation:
            s[:, g] = eye
        if self._use_feedforward:
            b[:, c] = eye
            r[:, Jdot_v] = self._task_inertia.I6
            r[:, a_d] = -self._task_inertia.I6
        return G

    def torque(self, q, v, target, F_ext=None, *, dt=None, terms=None):
        """One control cycle.

        q, v: (n,) [rad, rad/s]; target: CartesianTarget (base frame); F_ext: (6,) measured
        wrench on the robot at the tip [N; N m] (base frame) or None. dt: period [s] (default
        self.dt). terms: robot.compute(q, v) if already computed. Returns tau (n,) [N m].
        """
        # Hot path: few numpy calls, .dot (cheaper than @ on tiny arrays), constants
        # precomputed in _refresh, buffers reused, and Lambda with its feed-forward force from
        # one KKT solve (TaskInertia.solve).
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
        if self._sides is not None:
            self._select_sides()

        # F = Lambda (J M^-1 b - r) + ..., b the joint torque whose task acceleration the law
        # cancels (C v - tau_0), r = Jdot v - a_d: Lambda u of the class docstring.
        task_inertia = self._task_inertia
        q_null = self.q_null
        if q_null is None:
            self.q_null = q_null = np.array(q, dtype=float)
        n = self.n
        sbr = self._joint_map.dot(
            np.concatenate((q, v, q_null, terms.g, terms.c, terms.Jdot_v, target.a_d))
        )
        s = sbr[:n]  # tau_0 (+ g): the torque is J^T F + s
        task_inertia.br[:] = sbr[n:]  # b, r: F = Lambda (J M^-1 b - r) + ...
        r = task_inertia.r
        W, y = self._W, self._y
        if self._inertia_inv is not None:
            # F = Lambda (M_d^-1 (F_ext - K e - D e_dot) + u) - F_ext: M_d^-1 (...) enters r.
            nw = W.dot(y)
            if F_ext is not None:
                nw += F_ext
            nw *= self._inertia_inv
            r -= nw
            self.Lambda, F = task_inertia.solve(terms.M, J)
            if F_ext is not None:
                F = F - F_ext
        elif self._damping is None and self._modal:  # modal D from Lambda's Cholesky factor
            self.Lambda, F = Lam, F = task_inertia.solve(terms.M, J, factor=True)
            L = task_inertia.llt_A.matrixL()
            self._modal_D = D = modal_damping_from_factor(
                Lam, self._stiffness, L, self._Z2, self._eig
            )
            F += self._stiffness * self._ne
            F += D.dot(ne_dot)
        else:  # M_d = Lambda, diagonal D: F = Lambda u - K e - D e_dot
            self.Lambda, F = Lam, F = task_inertia.solve(terms.M, J)
            if self._damping is None:  # D_ii = 2 zeta sqrt(Lambda_ii K_ii) = sqrt(Lambda_ii c)
                W_D = self._W_damping
                np.multiply(Lam.diagonal(), self._c_ratio, out=W_D)
                np.sqrt(W_D, out=W_D)
            F += W.dot(y)
        self.F = F

        tau = F.dot(J)  # J^T F
        tau += s
        return self.limits.apply(tau, dt)
