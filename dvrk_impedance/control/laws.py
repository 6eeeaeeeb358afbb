"""Pure control laws: numpy in, numpy out, no ROS.

The split follows ros2_controllers: a law object holds gains and the few bits of state a law
needs (gain filters, last torque for the rate limiter) and its ``torque(...)`` call maps the
measured state and a target to joint torques. The ROS node owns topics, parameters and timing.

Conventions (Pinocchio style short names):

- ``n`` actuated joints; ``q``, ``v``: (n,) joint positions [rad] and velocities [rad/s].
- ``oMee``, ``oMd``: (4, 4) homogeneous pose of the end effector / of the target in the base
  frame ``o``.
- Twists, wrenches and task vectors are (6,) ``[linear; angular]`` in base-frame axes at the
  end-effector origin (Pinocchio ``LOCAL_WORLD_ALIGNED``): velocity [m/s; rad/s], force
  [N; N m], stiffness [N/m; N m/rad], damping [N s/m; N m s/rad], inertia [kg; kg m^2].
- ``e = x - x_d``: task error, translation ``p - p_d`` [m] and orientation as the rotation
  vector of ``R R_d^T`` [rad] (base frame, see :func:`pose_error`).
- ``F_ext``: (6,) wrench applied *by the environment on the robot* at the tip, base frame.

The robot model is duck typed (``dvrk_impedance.model.robot``): ``nv``, ``effort_limits``,
``gravity(q)``, ``compute(q, v) -> terms`` with ``terms.g, M, h, oMee, J, Jdot_v``.
Every law accepts ``terms=`` so one ``robot.compute`` per cycle can be shared with a simulator
or a logger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import eigenpy
import numpy as np
import pinocchio as pin

__all__ = [
    "CartesianImpedance",
    "CartesianTarget",
    "ComputedTorque",
    "EffortClamp",
    "GainFilter",
    "GravityCompensation",
    "JointPD",
    "JointTarget",
    "PDBaseline",
    "TorqueLimits",
    "TorqueRateLimiter",
    "modal_damping",
    "pose_error",
    "task_inertia",
    "validate_gain",
]

_UNCHANGED = object()  # set_gains default: keep the current value (None has a meaning for M_d)


# --------------------------------------------------------------------------------------------
# Targets
# --------------------------------------------------------------------------------------------


@dataclass
class CartesianTarget:
    """Desired end-effector motion in the base frame.

    oMd: (4, 4) desired pose. v_d: (6,) desired twist [m/s; rad/s]. a_d: (6,) desired
    acceleration [m/s^2; rad/s^2] (classical, i.e. d/dt of v_d), both base-frame axes.
    """

    oMd: np.ndarray
    v_d: np.ndarray = field(default_factory=lambda: np.zeros(6))
    a_d: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self):
        self.oMd = np.asarray(self.oMd, dtype=float)
        self.v_d = np.asarray(self.v_d, dtype=float)
        self.a_d = np.asarray(self.a_d, dtype=float)
        if self.oMd.shape != (4, 4) or self.v_d.shape != (6,) or self.a_d.shape != (6,):
            raise ValueError(
                "CartesianTarget: expected oMd (4, 4), v_d (6,), a_d (6,), got "
                f"{self.oMd.shape}, {self.v_d.shape}, {self.a_d.shape}"
            )


@dataclass
class JointTarget:
    """Desired joint motion. q_d (n,) [rad], v_d (n,) [rad/s], a_d (n,) [rad/s^2]."""

    q_d: np.ndarray
    v_d: np.ndarray | None = None
    a_d: np.ndarray | None = None

    def __post_init__(self):
        self.q_d = np.asarray(self.q_d, dtype=float)
        self.v_d = np.zeros_like(self.q_d) if self.v_d is None else np.asarray(self.v_d, float)
        self.a_d = np.zeros_like(self.q_d) if self.a_d is None else np.asarray(self.a_d, float)
        if not (self.q_d.ndim == 1 and self.q_d.shape == self.v_d.shape == self.a_d.shape):
            raise ValueError(
                "JointTarget: expected q_d, v_d, a_d of equal shape (n,), got "
                f"{self.q_d.shape}, {self.v_d.shape}, {self.a_d.shape}"
            )


# --------------------------------------------------------------------------------------------
# Gain validation and filtering
# --------------------------------------------------------------------------------------------


def validate_gain(name, value, size, *, allow_scalar=False, positive=False):
    """Check a gain vector and return it as a new float array of shape (size,).

    value: sequence of ``size`` numbers (or one number if ``allow_scalar``, broadcast).
    Finite and >= 0 (> 0 if ``positive``). Raises ValueError naming the gain, the value
    received and what was expected.
    """
    what = "> 0" if positive else ">= 0"
    expected = f"{size} finite values {what}" + (" (or one scalar)" if allow_scalar else "")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"gain {name}: expected {expected}, got {value!r}") from None
    if arr.ndim == 0 and allow_scalar:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ValueError(f"gain {name}: expected {expected}, got shape {arr.shape} value {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"gain {name}: expected {expected}, got non-finite {value!r}")
    if np.any(arr <= 0.0) if positive else np.any(arr < 0.0):
        raise ValueError(f"gain {name}: expected {expected}, got {value!r}")
    return arr


class GainFilter:
    """First-order low-pass on a gain vector: dy/dt = (target - y) / time_constant.

    Used so a stiffness change (say 200 -> 800 N/m) reaches the applied law as a smooth
    exponential instead of a torque step. Discretised exactly (alpha = 1 - exp(-dt/T)), so
    the response does not depend on the loop rate. time_constant [s] <= 0 means no filtering.
    ``settled`` lets the hot path skip the update once the value has converged.
    """

    def __init__(self, value, time_constant=0.0):
        self.value = np.array(value, dtype=float)
        self.target = self.value.copy()
        self.time_constant = float(time_constant)
        self.settled = True

    def set_target(self, target):
        """New (already validated) target; jumps at once if time_constant <= 0."""
        self.target = np.array(target, dtype=float)
        if self.time_constant <= 0.0 or self.target.shape != self.value.shape:
            self.snap(self.target)
        else:
            self.settled = False

    def snap(self, value):
        """Set value and target to ``value`` with no transition."""
        self.value = np.array(value, dtype=float)
        self.target = self.value.copy()
        self.settled = True

    def update(self, dt):
        """Advance by dt [s]; returns the applied value (updated in place)."""
        if self.settled:
            return self.value
        alpha = -math.expm1(-dt / self.time_constant)
        self.value += alpha * (self.target - self.value)
        gap = np.max(np.abs(self.target - self.value))
        if gap <= 1e-9 * (1.0 + np.max(np.abs(self.target))):
            self.value[:] = self.target
            self.settled = True
        return self.value


# --------------------------------------------------------------------------------------------
# Output safety
# --------------------------------------------------------------------------------------------


class EffortClamp:
    """Per-joint saturation |tau_i| <= effort_limits_i [N m] (inf = no limit)."""

    def __init__(self, effort_limits):
        lim = np.array(effort_limits, dtype=float).reshape(-1)
        if np.any(np.isnan(lim)) or np.any(lim < 0.0):
            raise ValueError(f"effort_limits: expected values >= 0 (inf ok), got {lim}")
        self.high = lim
        self.low = -lim

    def __call__(self, tau):
        """Clamp tau (n,) [N m] in place and return it."""
        np.minimum(tau, self.high, out=tau)
        np.maximum(tau, self.low, out=tau)
        return tau


class TorqueRateLimiter:
    """Bound the per-joint torque change to max_rate [N m/s] between consecutive commands.

    max_rate: (n,) or scalar. The first command after construction / ``reset()`` passes
    through unless an initial torque is given (``reset(tau0)``), since an unknown previous
    torque would otherwise ramp up gravity compensation from zero and let the arm sag.
    """

    def __init__(self, max_rate, n):
        self.max_rate = validate_gain("max_torque_rate", max_rate, n, allow_scalar=True)
        self.prev = None

    def reset(self, tau=None):
        self.prev = None if tau is None else np.array(tau, dtype=float)

    def __call__(self, tau, dt):
        """Limit tau (n,) [N m] in place given the period dt [s]; returns it."""
        if self.prev is not None:
            step = self.max_rate * dt
            np.clip(tau, self.prev - step, self.prev + step, out=tau)
        return tau

    def commit(self, tau):
        """Remember the torque actually sent (after any later clamp)."""
        if self.prev is None:
            self.prev = tau.copy()
        else:
            self.prev[:] = tau


class TorqueLimits:
    """Output stage applied by every law: rate limit (optional), then effort clamp.

    The clamp runs last so the effort bound always holds; since the previous output is inside
    the clamp box, clamping never increases the step, so the rate bound holds too.
    """

    def __init__(self, effort_limits, max_torque_rate=None):
        self.clamp = EffortClamp(effort_limits)
        self._high, self._low = self.clamp.high, self.clamp.low
        n = self.clamp.high.shape[0]
        self.rate = None if max_torque_rate is None else TorqueRateLimiter(max_torque_rate, n)

    def reset(self, tau=None):
        if self.rate is not None:
            self.rate.reset(tau)

    def apply(self, tau, dt):
        """tau (n,) [N m] -> limited tau (same array).

        Raises FloatingPointError on a non-finite torque (NaN survives min/max clamping and
        fmin/fmax would turn it into full torque): the caller must go to a safe state.
        """
        rate = self.rate
        if rate is not None:
            rate(tau, dt)
        np.minimum(tau, self._high, out=tau)
        np.maximum(tau, self._low, out=tau)
        if not math.isfinite(tau.dot(tau)):
            raise FloatingPointError(f"non-finite joint torque {tau} (non-finite state/target?)")
        if rate is not None:
            rate.commit(tau)
        return tau


# --------------------------------------------------------------------------------------------
# Task-space helpers
# --------------------------------------------------------------------------------------------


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


class _TaskInertia:
    """Lambda = (J M^-1 J^T)^-1 with a bounded inverse near singularities.

    Fast path: Cholesky of A = J M^-1 J^T (6x6) and its inverse. Near a singularity A loses
    rank and Lambda blows up along the lost direction, so the eigenvalues of Lambda are capped
    at ``max_inertia`` (equivalently A's eigenvalues floored at 1/max_inertia): exact away
    from singularities, bounded and continuous near them. trace(Lambda) >= lambda_max(Lambda)
    is the cheap test that the cap is inactive; only otherwise an eigendecomposition runs.
    The cap mixes kg and kg m^2 since A mixes translation and rotation rows, as any scalar
    regulariser of A would; pick it above the largest expected task inertia.
    After a call, ``llt_A`` holds the Cholesky factor of Lambda^-1 (capped or not).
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


_SUCCESS = eigenpy.ComputationInfo.Success


def task_inertia(M, J, max_inertia=1e3):
    """Lambda (6,6) [kg; kg m^2] = (J M^-1 J^T)^-1, eigenvalues capped at max_inertia.

    M: (n,n) joint inertia, J: (6,n) LOCAL_WORLD_ALIGNED Jacobian. Convenience wrapper of
    the per-cycle implementation used by :class:`CartesianImpedance`.
    """
    M = np.asarray(M, dtype=float)
    return _TaskInertia(M.shape[0], max_inertia)(M, np.asarray(J, dtype=float))[0].copy()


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
    return _modal_damping(Lam, np.asarray(K, float), L, 2.0 * np.sqrt(np.outer(zeta, zeta)))


def _modal_damping(Lam, K, L, Z2, eig=None):
    # Lambda^-1 = L L^T, so F = L^-T (Lambda = F F^T), F^-1 K F^-T = L^T K L, G = Lambda L U.
    eig = eigenpy.SelfAdjointEigenSolver(6) if eig is None else eig
    eig.compute(L.T.dot(K[:, None] * L))
    G = Lam.dot(L.dot(eig.eigenvectors()))
    D = (G * np.sqrt(np.maximum(eig.eigenvalues(), 0.0))).dot(G.T)
    D *= Z2
    return D


# --------------------------------------------------------------------------------------------
# Laws
# --------------------------------------------------------------------------------------------


class _Law:
    """Shared plumbing: robot model, output limits, gain filters with atomic updates."""

    def __init__(self, robot, *, dt, max_torque_rate, gain_time_constant):
        self.robot = robot
        self.n = int(robot.nv)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt: expected control period > 0 [s], got {dt!r}")
        self.dt = float(dt)
        if not (gain_time_constant >= 0.0 and math.isfinite(gain_time_constant)):
            raise ValueError(
                f"gain_time_constant: expected finite >= 0 [s], got {gain_time_constant!r}"
            )
        self.gain_time_constant = float(gain_time_constant)
        self.limits = TorqueLimits(robot.effort_limits, max_torque_rate)
        self._filters = {}
        self._moving = []  # filters not yet settled, the only ones updated per cycle

    def _gain(self, name):
        """Applied (filtered) value of a gain."""
        return self._filters[name].value

    def gains(self):
        """Dict of the *target* gains (copies)."""
        return {k: f.target.copy() for k, f in self._filters.items()}

    def _commit(self, new, snap=()):
        """Send validated gains to their filters; names in ``snap`` jump without filtering."""
        for name, value in new.items():
            f = self._filters.get(name)
            if f is None:
                self._filters[name] = GainFilter(value, self.gain_time_constant)
            elif name in snap:
                f.snap(value)
            else:
                f.set_target(value)
        self._moving = [f for f in self._filters.values() if not f.settled]

    def _step_gains(self, dt):
        if self._moving:
            for f in self._moving:
                f.update(dt)
            self._moving = [f for f in self._moving if not f.settled]

    def reset(self, tau=None):
        """Forget the previous torque of the rate limiter (optionally seed it with tau)."""
        self.limits.reset(tau)


class GravityCompensation(_Law):
    """tau = g(q): holds the arm wherever it is put (the 'floating' mode)."""

    def __init__(self, robot, *, dt=1e-3, max_torque_rate=None):
        super().__init__(robot, dt=dt, max_torque_rate=max_torque_rate, gain_time_constant=0.0)

    def torque(self, q, v=None, *, dt=None, terms=None):
        """q: (n,) [rad]; v unused. Returns tau (n,) [N m] (limited)."""
        g = self.robot.gravity(q) if terms is None else terms.g
        return self.limits.apply(np.array(g, dtype=float), self.dt if dt is None else dt)


class _JointLaw(_Law):
    """Joint-space gains Kp, Kd (n,) (scalars broadcast), shared by JointPD and ComputedTorque."""

    def __init__(
        self,
        robot,
        Kp,
        Kd,
        *,
        use_gravity_compensation=True,
        dt=1e-3,
        max_torque_rate=None,
        gain_time_constant=0.0,
    ):
        super().__init__(
            robot, dt=dt, max_torque_rate=max_torque_rate, gain_time_constant=gain_time_constant
        )
        self.use_gravity_compensation = bool(use_gravity_compensation)
        self.set_gains(Kp=Kp, Kd=Kd)

    def set_gains(self, Kp=_UNCHANGED, Kd=_UNCHANGED):
        """Validate all given gains first, then apply (atomic: on error nothing changes)."""
        new = {}
        for name, value in (("Kp", Kp), ("Kd", Kd)):
            if value is not _UNCHANGED:
                new[name] = validate_gain(name, value, self.n, allow_scalar=True)
        self._commit(new)


class JointPD(_JointLaw):
    """tau = Kp (q_d - q) + Kd (v_d - v) + g(q).

    Kp: (n,) [N m/rad], Kd: (n,) [N m s/rad] (scalars broadcast). Gravity term dropped when
    use_gravity_compensation is False (the arm controller adds its own).
    """

    def torque(self, q, v, target, *, dt=None, terms=None):
        """q, v: (n,) [rad, rad/s]; target: JointTarget. Returns tau (n,) [N m]."""
        dt = self.dt if dt is None else dt
        self._step_gains(dt)
        tau = self._gain("Kp") * (target.q_d - q)
        tau += self._gain("Kd") * (target.v_d - v)
        if self.use_gravity_compensation:
            tau += self.robot.gravity(q) if terms is None else terms.g
        return self.limits.apply(tau, dt)


class ComputedTorque(_JointLaw):
    """tau = M(q) (a_d + Kp e + Kd e_dot) + h(q, v), e = q_d - q, e_dot = v_d - v.

    Inverse dynamics linearises the arm to n decoupled double integrators; Kp [1/s^2] and
    Kd [1/s] are per-joint (critical damping: Kd = 2 sqrt(Kp)). Without gravity compensation
    (arm adds its own) h - g is used instead of h.
    """

    def torque(self, q, v, target, *, dt=None, terms=None):
        """q, v: (n,) [rad, rad/s]; target: JointTarget. Returns tau (n,) [N m]."""
        dt = self.dt if dt is None else dt
        self._step_gains(dt)
        if terms is None:
            terms = self.robot.compute(q, v)
        a = self._gain("Kp") * (target.q_d - q)
        a += self._gain("Kd") * (target.v_d - v)
        a += target.a_d
        tau = terms.M @ a
        tau += terms.h
        if not self.use_gravity_compensation:
            tau -= terms.g
        return self.limits.apply(tau, dt)


class CartesianImpedance(_Law):
    """Cartesian impedance with inertia shaping (Ott-style), optional nullspace posture.

    With e = x - x_d (:func:`pose_error`), e_dot = J v - v_d and Lambda the task inertia:

        F   = (Lambda M_d^-1 - I) F_ext - Lambda M_d^-1 (D e_dot + K e)
              + Lambda a_d + Lambda (J M^-1 (h - g) - Jdot v)          # feed-forward
        tau = J^T F + N^T tau_0 + g(q)

    so the closed loop behaves as M_d e_ddot + D e_dot + K e = F_ext per axis. The
    feed-forward terms (``use_feedforward``) cancel the target acceleration and the
    task-space Coriolis/centrifugal force mu x_dot = Lambda (J M^-1 C v - Jdot v), with
    C v = h - g since g is compensated separately (by this law or by the arm).

    M_d None (or empty): M_d = Lambda, then F_ext cancels (no force sensor needed) and
    F = -(D e_dot + K e) (+ feed-forward). M_d given (6,) [kg; kg m^2]: F_ext is needed to
    shape the inertia; without it (None) it is taken as zero, so contact response follows
    Lambda rather than M_d.

    Damping: D (6,) directly, or a damping ratio zeta (scalar or (6,)). With M_d given,
    D_ii = 2 zeta sqrt(M_d,ii K_ii) (exact, the loop is diagonal). With M_d = Lambda,
    ``damping_design`` picks "diagonal": D_ii = 2 zeta sqrt(Lambda_ii K_ii), updated every
    cycle (cheap, exact only for a diagonal Lambda; on the MTM, whose y/z task inertia is
    strongly coupled, a zeta = 1 step along x+y+z overshoots ~5%), or "modal":
    :func:`modal_damping`, a full D giving zeta in every mode of (Lambda, K) (that step: no
    overshoot on the shipped arms; ~8 us more per cycle).

    Nullspace (n > 6: the LBR and the 7-joint MTM): tau_0 = K_null (q_null - q) - D_null v,
    projected with N^T = I - J^T J^T#, J^T# = Lambda J M^-1 (dynamically consistent), so the
    posture torque produces no task-space acceleration. q_null defaults to the first q.

    Lambda: eigenvalues capped at max_task_inertia near singularities (see _TaskInertia).
    Gains change through first-order filters (gain_time_constant [s]). After each call,
    ``e``, ``e_dot``, ``F``, ``D`` and ``Lambda`` hold the last cycle's values (for logging).
    """

    DAMPING_DESIGNS = ("diagonal", "modal")

    def __init__(
        self,
        robot,
        K,
        *,
        D=None,
        zeta=None,
        M_d=None,
        K_null=0.0,
        D_null=0.0,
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
        if damping_design not in self.DAMPING_DESIGNS:
            raise ValueError(
                f"damping_design: expected one of {self.DAMPING_DESIGNS}, got {damping_design!r}"
            )
        self.damping_design = damping_design
        self._modal = damping_design == "modal"
        self.use_gravity_compensation = bool(use_gravity_compensation)
        self.use_feedforward = bool(use_feedforward)
        self._inertia = _TaskInertia(self.n, max_task_inertia)
        self._eig = eigenpy.SelfAdjointEigenSolver(6)
        self.q_null = None
        self._M_d = None  # None: M_d = Lambda
        self._use_zeta = True
        # Per-cycle buffers. y = [u; -e; -e_dot] and W = [Lambda, diag(K), diag(D)] (6x18), so
        # with M_d = Lambda and a diagonal D the task force is one product F = W y: three
        # numpy calls fewer than forming K e + D e_dot and Lambda u apart.
        self._y = np.zeros(18)
        self._u, self._ne, self._ne_dot = self._y[:6], self._y[6:12], self._y[12:]
        self._ne_p, self._ne_r = self._ne[:3], self._ne[3:]
        self._W = np.zeros((6, 18))
        flat = self._W.reshape(-1)
        self._W_K, self._W_D = flat[6::19], flat[12::19]  # diagonals of the K and D blocks
        self._W_Lam = self._W[:, :6]
        self.F = np.zeros(6)
        self.Lambda = np.eye(6)
        self._D_last = np.zeros(6)
        if D is None and zeta is None:
            zeta = 1.0
        self.set_gains(K=K, D=D, zeta=zeta, M_d=M_d, K_null=K_null, D_null=D_null)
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
    def D(self):
        """Last applied damping (6,) diagonal or (6, 6) (modal design) (copy)."""
        if self._D is not None:
            return self._D.copy()
        if self._modal:
            return np.array(self._D_last)
        return self._W_D.copy()

    @property
    def M_d(self):
        """Applied desired inertia (6,) or None (M_d = Lambda)."""
        return None if self._M_d is None else self._gain("M_d")

    def set_posture(self, q_null):
        """Nullspace posture q_null (n,) [rad]."""
        q_null = np.array(q_null, dtype=float)
        if q_null.shape != (self.n,) or not np.all(np.isfinite(q_null)):
            raise ValueError(f"q_null: expected {self.n} finite values [rad], got {q_null!r}")
        self.q_null = q_null

    def set_gains(
        self,
        K=_UNCHANGED,
        D=_UNCHANGED,
        zeta=_UNCHANGED,
        M_d=_UNCHANGED,
        K_null=_UNCHANGED,
        D_null=_UNCHANGED,
    ):
        """Change gains; every argument is validated before any is applied (atomic).

        K (6,) [N/m x3, N m/rad x3]; D (6,) [N s/m x3, N m s/rad x3] or zeta (scalar or
        (6,), dimensionless); giving one selects that damping mode. M_d (6,) > 0 or
        None / empty (M_d = Lambda). K_null, D_null: (n,) or scalar [N m/rad, N m s/rad].
        Numeric changes pass through the gain filter; damping/inertia mode switches jump.
        """
        if D is not _UNCHANGED and zeta is not _UNCHANGED and D is not None and zeta is not None:
            raise ValueError(f"gains D and zeta: give one, got D={D!r} and zeta={zeta!r}")
        new, snap = {}, set()
        use_zeta, M_d_on = self._use_zeta, self._M_d is not None
        if K is not _UNCHANGED:
            new["K"] = validate_gain("K", K, 6)
        if D is not _UNCHANGED and D is not None:
            new["D"] = validate_gain("D", D, 6)
            use_zeta = False
        if zeta is not _UNCHANGED and zeta is not None:
            new["zeta"] = validate_gain("zeta", zeta, 6, allow_scalar=True)
            use_zeta = True
        if M_d is not _UNCHANGED:
            if M_d is None or np.size(M_d) == 0:
                M_d_on = False
            else:
                new["M_d"] = validate_gain("M_d", M_d, 6, positive=True)
                if not M_d_on:
                    snap.add("M_d")
                M_d_on = True
        if K_null is not _UNCHANGED:
            new["K_null"] = validate_gain("K_null", K_null, self.n, allow_scalar=True)
        if D_null is not _UNCHANGED:
            new["D_null"] = validate_gain("D_null", D_null, self.n, allow_scalar=True)
        # The damping mode switch jumps: a filtered blend of D and zeta has no meaning.
        if use_zeta != self._use_zeta:
            snap.update(("D", "zeta"))
        # Everything validated: apply.
        self._commit(new, snap)
        self._use_zeta = use_zeta
        self._M_d = self._filters["M_d"] if M_d_on else None
        self._refresh()

    def _refresh(self):
        """Per-cycle constants from the applied gains (after a change or a filter step)."""
        f = self._filters
        self._K = f["K"].value
        self._Minv = None if self._M_d is None else 1.0 / self._M_d.value
        self._c_zeta = None  # D = sqrt(Lambda_ii * c) with c = 4 zeta^2 K
        self._Z2 = None  # modal: 2 sqrt(zeta_i zeta_j)
        if not self._use_zeta:
            self._D = f["D"].value
        elif self._M_d is not None:
            self._D = 2.0 * f["zeta"].value * np.sqrt(self._M_d.value * self._K)
        else:
            self._D = None
            z = f["zeta"].value
            self._c_zeta = 4.0 * z * z * self._K
            self._Z2 = 2.0 * np.sqrt(np.outer(z, z))
        self._W_K[:] = self._K
        if self._D is not None:
            self._W_D[:] = self._D
        Kn, Dn = f["K_null"].value, f["D_null"].value
        self._Kn_on = bool(Kn.any())
        self._null_on = self.n > 6 and (self._Kn_on or bool(Dn.any()))
        self._Kn, self._Dn = Kn, Dn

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
        self.Lambda, MinvJT = Lam, MinvJT = self._inertia(terms.M, J)

        # Joint torques applied besides J^T F: tau_0 (its task effect cancelled through u), g.
        g = terms.g
        tau0 = None
        if self._null_on:
            q_null = self.q_null
            if q_null is None:
                self.q_null = q_null = np.array(q, dtype=float)
            if self._Kn_on:
                tau0 = self._Kn * (q_null - q)
                tau0 -= self._Dn * v
            else:  # damping only: two numpy calls fewer
                tau0 = self._Dn * v
                np.negative(tau0, out=tau0)
            g0 = tau0 + g
        else:
            g0 = g
        # u: task acceleration (per unit Lambda) the law adds; J M^-1 b is the acceleration the
        # joint torques b would cause and that the law cancels (Coriolis, nullspace torque).
        u = self._u
        if self.use_feedforward:
            MinvJT.T.dot(terms.h - g0, out=u)  # b = C v - tau_0
            u -= terms.Jdot_v
            u += target.a_d
        elif tau0 is not None:
            MinvJT.T.dot(tau0, out=u)
            np.negative(u, out=u)
        else:
            u[:] = 0.0

        D = self._D
        if self._Minv is None and (D is not None or not self._modal):
            # M_d = Lambda, diagonal D: F = Lambda u - K e - D e_dot = W y (F_ext drops out).
            if D is None:  # D_ii = 2 zeta sqrt(Lambda_ii K_ii), c = 4 zeta^2 K
                W_D = self._W_D
                np.multiply(Lam.diagonal(), self._c_zeta, out=W_D)
                np.sqrt(W_D, out=W_D)
            self._W_Lam[:] = Lam
            F = self._W.dot(self._y)
        else:
            if D is None:  # modal design, M_d = Lambda
                L = self._inertia.llt_A.matrixL()
                D = _modal_damping(Lam, self._K, L, self._Z2, self._eig)
                self._D_last = D
            nw = self._K * self._ne  # -w = -(K e + D e_dot)
            nw += D.dot(self._ne_dot) if D.ndim == 2 else D * self._ne_dot
            if self._Minv is None:
                F = Lam.dot(u)
                F += nw
            else:
                if F_ext is not None:
                    nw += F_ext
                nw *= self._Minv  # M_d^-1 (F_ext - D e_dot - K e)
                nw += u
                F = Lam.dot(nw)
                if F_ext is not None:
                    F -= F_ext
        self.F = F

        tau = J.T.dot(F)
        if self.use_gravity_compensation:
            tau += g0
        elif tau0 is not None:
            tau += tau0
        return self.limits.apply(tau, dt)


class PDBaseline(_Law):
    """Stiff Cartesian PD position tracking (the paper's baseline), no contact compliance.

    F = Kp (x_d - x) + Kd (v_d - x_dot) = -(Kp e + Kd e_dot), tau = J^T F + g(q) - D_q v.
    Kp (6,) [N/m x3, N m/rad x3], Kd (6,) [N s/m x3, N m s/rad x3], default high gains.
    joint_damping D_q (n,) [N m s/rad] (default 0) damps motions J does not see (redundant
    arms); it is applied unprojected, as a simple baseline would.
    """

    def __init__(
        self,
        robot,
        Kp=(5000.0, 5000.0, 5000.0, 200.0, 200.0, 200.0),
        Kd=(100.0, 100.0, 100.0, 4.0, 4.0, 4.0),
        *,
        joint_damping=0.0,
        use_gravity_compensation=True,
        dt=1e-3,
        max_torque_rate=None,
        gain_time_constant=0.0,
    ):
        super().__init__(
            robot, dt=dt, max_torque_rate=max_torque_rate, gain_time_constant=gain_time_constant
        )
        self.use_gravity_compensation = bool(use_gravity_compensation)
        self.e = np.zeros(6)
        self.set_gains(Kp=Kp, Kd=Kd, joint_damping=joint_damping)

    def set_gains(self, Kp=_UNCHANGED, Kd=_UNCHANGED, joint_damping=_UNCHANGED):
        """Validate all given gains first, then apply (atomic)."""
        new = {}
        if Kp is not _UNCHANGED:
            new["Kp"] = validate_gain("Kp", Kp, 6)
        if Kd is not _UNCHANGED:
            new["Kd"] = validate_gain("Kd", Kd, 6)
        if joint_damping is not _UNCHANGED:
            new["joint_damping"] = validate_gain(
                "joint_damping", joint_damping, self.n, allow_scalar=True
            )
        self._commit(new)
        self._Dq_on = bool(self._filters["joint_damping"].target.any())

    def torque(self, q, v, target, F_ext=None, *, dt=None, terms=None):
        """Same signature as CartesianImpedance.torque; F_ext is ignored."""
        if dt is None:
            dt = self.dt
        if self._moving:
            self._step_gains(dt)
        if terms is None:
            terms = self.robot.compute(q, v)
        J = terms.J
        e = pose_error(terms.oMee, target.oMd, out=self.e)
        e_dot = J.dot(v)
        e_dot -= target.v_d
        f = self._filters
        F = f["Kp"].value * e
        F += f["Kd"].value * e_dot
        np.negative(F, out=F)
        tau = J.T.dot(F)
        Dq = f["joint_damping"].value
        if self._Dq_on:
            tau -= Dq * v
        if self.use_gravity_compensation:
            tau += terms.g
        return self.limits.apply(tau, dt)
