"""The arm's own motion generation, pure (numpy and Pinocchio, no ROS): joint moves with
velocity and acceleration limits, damped least-squares inverse kinematics, and the joint
torque of a tip wrench (servo_cf).

Poses are (4, 4) in the base frame; errors and Jacobians [linear; angular], base axes at the
tool tip (the Robot's convention).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from dvrk_impedance.control.trajectory import SmoothProfile

IK_ITERATIONS = 100
IK_DAMPING = 1e-3  # lambda of the damped least squares [m or rad]
IK_TOLERANCE = (1e-6, 1e-5)  # [m, rad] converged
REACH_TOLERANCE = (1e-4, 1e-3)  # [m, rad] beyond this residual a pose is unreachable
IK_STEP = 0.2  # [rad] largest joint change per iteration (keeps DLS in its linear range)
ORIENTATION_LOCK = (0.2, 0.01)  # [N m/rad, N m s/rad] MTM wrist orientation lock gains


def pose_error(T_d: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(6,) [p_d - p; log3(R_d R^T)]: the twist (base axes, at the tip) from T to T_d."""
    e = np.empty(6)
    e[:3] = T_d[:3, 3] - T[:3, 3]
    e[3:] = pin.log3(T_d[:3, :3] @ T[:3, :3].T)
    return e


def dls(J: np.ndarray, e: np.ndarray, damping: float = IK_DAMPING) -> np.ndarray:
    """Damped least squares J^T (J J^T + damping^2 I)^-1 e."""
    return J.T @ np.linalg.solve(J @ J.T + damping * damping * np.eye(J.shape[0]), e)


class Unreachable(ValueError):
    """A pose the inverse kinematics cannot reach within the joint limits."""


def inverse_kinematics(robot, T_d: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """(n,) joint positions within the limits whose tip pose is T_d, from q0 (warm start).

    Raises Unreachable naming the residual when no solution is within REACH_TOLERANCE.
    """
    lo, hi = robot.joint_limits.T
    q = np.clip(np.asarray(q0, dtype=float), lo, hi)
    e = pose_error(T_d, robot.forward_kinematics(q))
    for _ in range(IK_ITERATIONS):
        if np.linalg.norm(e[:3]) < IK_TOLERANCE[0] and np.linalg.norm(e[3:]) < IK_TOLERANCE[1]:
            return q
        dq = dls(robot.jacobian(q), e)
        biggest = np.abs(dq).max()
        if biggest > IK_STEP:
            dq *= IK_STEP / biggest
        q = np.clip(q + dq, lo, hi)
        e = pose_error(T_d, robot.forward_kinematics(q))
    _check_reached(np.linalg.norm(e[:3]), np.linalg.norm(e[3:]))
    return q


def _check_reached(dp: float, dr: float) -> None:
    if dp > REACH_TOLERANCE[0] or dr > REACH_TOLERANCE[1]:
        raise Unreachable(
            f"unreachable: the closest pose within the joint limits is {dp * 1e3:.2f} mm and "
            f"{np.degrees(dr):.2f} deg away"
        )


def inverse_kinematics_for(robot, engine: str):
    """The inverse kinematics of `robot` as `inverse_kinematics`'s signature: engine
    "python" the reference, "compiled" the compiled core's; ValueError naming a bad one."""
    from dvrk_impedance.control.parameters import ENGINES

    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    return CompiledInverseKinematics(robot) if engine == "compiled" else inverse_kinematics


class CompiledInverseKinematics:
    """`inverse_kinematics` for one robot in the compiled core (dvrk_impedance._compiled):
    the same iterations on its robot terms, the same Unreachable."""

    def __init__(self, robot):
        from dvrk_impedance.model.robot_terms import _compiled, compiled_model

        self._solve = _compiled.inverse_kinematics
        self.model = compiled_model(robot)
        self.data = _compiled.robot_data(self.model)
        self._settings = (IK_ITERATIONS, IK_DAMPING, *IK_TOLERANCE, IK_STEP)

    def __call__(self, robot, T_d: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """As inverse_kinematics(robot, T_d, q0), robot being the one this was made for."""
        lo, hi = robot.joint_limits.T
        T_d, q0 = np.asarray(T_d, dtype=float), np.asarray(q0, dtype=float)
        q, dp, dr = self._solve(self.model, self.data, T_d, q0, lo, hi, *self._settings)
        _check_reached(dp, dr)
        return q


class JointMove:
    """Rest-to-rest joint trajectory from q0 to q1, all joints synchronised on one smooth
    profile (dvrk_impedance.control.trajectory.SmoothProfile): the joint that moves farthest
    peaks at `velocity` [rad/s] (or less, for a short move) with `acceleration` [rad/s^2]."""

    def __init__(self, q0, q1, velocity: float, acceleration: float):
        self.q0 = np.array(q0, dtype=float)
        self.delta = np.array(q1, dtype=float) - self.q0
        self.length = float(np.abs(self.delta).max())
        self.profile = SmoothProfile(self.length, velocity, acceleration) if self.length else None
        self.duration = self.profile.duration if self.profile else 0.0

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) at time t [s] since the start, held at the goal after `duration`."""
        if self.profile is None:
            return self.q0.copy(), np.zeros_like(self.q0)
        s, s_dot, _ = self.profile(t)
        return self.q0 + self.delta * (s / self.length), self.delta * (s_dot / self.length)


def wrench_torque(robot, q, v, wrench, body: bool, locked=None) -> np.ndarray:
    """(n,) tau = J^T w [N m] of a tip wrench (6,) [N; N m] at joint state q, v (n,): w in the
    tip's axes when `body`, else the base's; with `locked` (3, 3) the torque part is replaced
    by the MTM's orientation lock holding that tip orientation (base frame)."""
    T = robot.forward_kinematics(q)
    J = robot.jacobian(q)
    w = np.array(wrench, dtype=float)
    if body:
        R = T[:3, :3]
        w = np.concatenate((R @ w[:3], R @ w[3:]))
    if locked is not None:
        k, d = ORIENTATION_LOCK
        w[3:] = k * pin.log3(locked @ T[:3, :3].T) - d * (J[3:] @ v)
    return J.T @ w
