"""Pure control laws: numpy in, numpy out, no ROS.

The split follows ros2_controllers: a law object holds gains and the few bits of state a law
needs (gain filters, last torque for the rate limiter) and its ``torque(...)`` call maps the
measured state and a target to joint torques. The ROS node owns topics, parameters and timing.
This module holds the shared plumbing and the joint-space, gravity and PD-baseline laws; the
Cartesian impedance law is `dvrk_impedance.control.impedance.CartesianImpedance`.

Conventions (Pinocchio style short names):

- ``n`` actuated joints; ``q``, ``v``: (n,) joint positions [rad] and velocities [rad/s].
- ``oMee``, ``oMd``: (4, 4) homogeneous pose of the end effector / of the target in the base
  frame ``o``.
- Twists, wrenches and task vectors are (6,) ``[linear; angular]`` in base-frame axes at the
  end-effector origin (Pinocchio ``LOCAL_WORLD_ALIGNED``): velocity [m/s; rad/s], force
  [N; N m], stiffness [N/m; N m/rad], damping [N s/m; N m s/rad], inertia [kg; kg m^2].
- ``e = x - x_d``: task error, translation ``p - p_d`` [m] and orientation as the rotation
  vector of ``R R_d^T`` [rad] (base frame, see `task_space.pose_error`).
- ``F_ext``: (6,) wrench applied *by the environment on the robot* at the tip, base frame.

The robot model is duck typed (``dvrk_impedance.model.robot``): ``nv``, ``effort_limits``,
``gravity(q)``, ``compute(q, v) -> terms`` with ``terms.g, M, c, oMee, J, Jdot_v`` (``c`` the
Coriolis and centrifugal torque C(q, v) v, ``g`` the gravity model). Gravity enters every law
once, from ``g``, and only with ``use_gravity_compensation``: no other term carries it.
Every law accepts ``terms=`` so one ``robot.compute`` per cycle can be shared with a simulator
or a logger.
"""

from __future__ import annotations

import math

import numpy as np

from dvrk_impedance.control.limits import GainFilter, TorqueLimits, validate_gain
from dvrk_impedance.control.task_space import pose_error

__all__ = ["ComputedTorque", "GravityCompensation", "JointPD", "PDBaseline"]

UNCHANGED = object()  # set_gains default: keep the current value (None has a meaning)


class Law:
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
        """Dict of the *target* gains (copies), keyed by the names `set_gains` takes."""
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


class GravityCompensation(Law):
    """tau = g(q): holds the arm wherever it is put (the 'floating' mode)."""

    def __init__(self, robot, *, dt=1e-3, max_torque_rate=None):
        super().__init__(robot, dt=dt, max_torque_rate=max_torque_rate, gain_time_constant=0.0)

    def torque(self, q, v=None, *, dt=None, terms=None):
        """q: (n,) [rad]; v unused. Returns tau (n,) [N m] (limited)."""
        g = self.robot.gravity(q) if terms is None else terms.g
        return self.limits.apply(np.array(g, dtype=float), self.dt if dt is None else dt)


class _JointLaw(Law):
    """Joint-space gains stiffness, damping (n,) (scalars broadcast), shared by JointPD and
    ComputedTorque."""

    def __init__(
        self,
        robot,
        stiffness,
        damping,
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
        self.set_gains(stiffness=stiffness, damping=damping)

    def set_gains(self, stiffness=UNCHANGED, damping=UNCHANGED):
        """Validate all given gains first, then apply (atomic: on error nothing changes)."""
        new = {}
        for name, value in (("stiffness", stiffness), ("damping", damping)):
            if value is not UNCHANGED:
                new[name] = validate_gain(name, value, self.n, allow_scalar=True)
        self._commit(new)


class JointPD(_JointLaw):
    """tau = Kp (q_d - q) + Kd (v_d - v) + g(q).

    stiffness Kp: (n,) [N m/rad], damping Kd: (n,) [N m s/rad] (scalars broadcast). Gravity
    term dropped when use_gravity_compensation is False (the arm controller adds its own).
    """

    def torque(self, q, v, target, *, dt=None, terms=None):
        """q, v: (n,) [rad, rad/s]; target: JointTarget. Returns tau (n,) [N m]."""
        dt = self.dt if dt is None else dt
        self._step_gains(dt)
        tau = self._gain("stiffness") * (target.q_d - q)
        tau += self._gain("damping") * (target.v_d - v)
        if self.use_gravity_compensation:
            tau += self.robot.gravity(q) if terms is None else terms.g
        return self.limits.apply(tau, dt)


class ComputedTorque(_JointLaw):
    """tau = M(q) (a_d + Kp e + Kd e_dot) + C(q, v) v + g(q), e = q_d - q, e_dot = v_d - v.

    Inverse dynamics linearises the arm to n decoupled double integrators; stiffness Kp
    [1/s^2] and damping Kd [1/s] are per-joint (critical damping: Kd = 2 sqrt(Kp)). The
    gravity term is dropped without gravity compensation (the arm adds its own).
    """

    def torque(self, q, v, target, *, dt=None, terms=None):
        """q, v: (n,) [rad, rad/s]; target: JointTarget. Returns tau (n,) [N m]."""
        dt = self.dt if dt is None else dt
        self._step_gains(dt)
        if terms is None:
            terms = self.robot.compute(q, v)
        a = self._gain("stiffness") * (target.q_d - q)
        a += self._gain("damping") * (target.v_d - v)
        a += target.a_d
        tau = terms.M @ a
        tau += terms.c
        if self.use_gravity_compensation:
            tau += terms.g
        return self.limits.apply(tau, dt)


class PDBaseline(Law):
    """Stiff Cartesian PD position tracking (the paper's baseline), no contact compliance.

    F = Kp (x_d - x) + Kd (v_d - x_dot) = -(Kp e + Kd e_dot), tau = J^T F + g(q) - D_q v.
    stiffness Kp (6,) [N/m x3, N m/rad x3], damping Kd (6,) [N s/m x3, N m s/rad x3], default
    high gains. joint_damping D_q (n,) [N m s/rad] (default 0) damps motions J does not see
    (redundant arms); it is applied unprojected, as a simple baseline would.
    """

    def __init__(
        self,
        robot,
        stiffness=(5000.0, 5000.0, 5000.0, 200.0, 200.0, 200.0),
        damping=(100.0, 100.0, 100.0, 4.0, 4.0, 4.0),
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
        self.set_gains(stiffness=stiffness, damping=damping, joint_damping=joint_damping)

    def set_gains(self, stiffness=UNCHANGED, damping=UNCHANGED, joint_damping=UNCHANGED):
        """Validate all given gains first, then apply (atomic)."""
        new = {}
        if stiffness is not UNCHANGED:
            new["stiffness"] = validate_gain("stiffness", stiffness, 6)
        if damping is not UNCHANGED:
            new["damping"] = validate_gain("damping", damping, 6)
        if joint_damping is not UNCHANGED:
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
        F = f["stiffness"].value * e
        F += f["damping"].value * e_dot
        np.negative(F, out=F)
        tau = J.T.dot(F)
        if self._Dq_on:
            tau -= f["joint_damping"].value * v
        if self.use_gravity_compensation:
            tau += terms.g
        return self.limits.apply(tau, dt)
