"""Arms for the control-law tests: the shipped descriptions, or Pinocchio stand-ins with the
same interface (a 6-DoF sample arm and a 7-DoF LBR-like chain), test settings scaled to each,
and a rigid-body integrator of the closed loop (no ROS, no MuJoCo)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from dvrk_impedance.control.targets import CartesianTarget
from dvrk_impedance.control.task_space import task_inertia

ROOT = Path(__file__).resolve().parents[1]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# --------------------------------------------------------------------------------------------
# Stand-in robots (same interface as dvrk_impedance.model.robot.Robot)
# --------------------------------------------------------------------------------------------


class _Terms:
    __slots__ = ("g", "M", "h", "c", "oMee", "J", "Jdot_v")


class StandInRobot:
    """Pinocchio model + end-effector frame exposing the description's Robot interface."""

    def __init__(self, model, frame):
        self.model, self.data = model, model.createData()
        self.ee_frame = model.getFrameId(frame)
        self.nv = model.nv
        self.joint_names = [model.names[i] for i in range(1, model.njoints)]
        self.joint_limits = np.column_stack([model.lowerPositionLimit, model.upperPositionLimit])
        self.effort_limits = np.array(model.effortLimit, dtype=float)
        self._zero = np.zeros(model.nv)

    def gravity(self, q):
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def mass_matrix(self, q):
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def nonlinear_effects(self, q, v):
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def forward_kinematics(self, q):
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.ee_frame).homogeneous

    def jacobian(self, q):
        return pin.computeFrameJacobian(self.model, self.data, q, self.ee_frame, LWA)

    def ee_bias_acceleration(self, q, v):
        pin.forwardKinematics(self.model, self.data, q, v, self._zero)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.ee_frame, LWA)
        return acc.vector.copy()

    def compute(self, q, v):
        m, d, f = self.model, self.data, self.ee_frame
        t = _Terms()
        pin.computeAllTerms(m, d, q, v)
        t.M = np.triu(d.M) + np.triu(d.M, 1).T
        t.h = d.nle.copy()
        t.g = d.g.copy()
        t.c = t.h - t.g
        t.oMee = pin.updateFramePlacement(m, d, f).homogeneous  # before J: it uses oMf
        t.J = pin.getFrameJacobian(m, d, f, LWA)
        pin.forwardKinematics(m, d, q, v, self._zero)
        t.Jdot_v = pin.getFrameClassicalAcceleration(m, d, f, LWA).vector.copy()
        return t


def _rod(mass, length, radius=0.05):
    """Spatial inertia of a solid rod along +z from the joint, CoM at mid-length."""
    ixx = mass * (3 * radius**2 + length**2) / 12
    izz = mass * radius**2 / 2
    return pin.Inertia(mass, np.array([0.0, 0.0, length / 2]), np.diag([ixx, ixx, izz]))


def lbr_like_model():
    """7-DoF KUKA LBR iiwa 14-like chain (z/y alternating axes, LBR link lengths)."""
    model = pin.Model()
    offsets = [0.1575, 0.2025, 0.2045, 0.2155, 0.1845, 0.2155, 0.081, 0.045]
    masses = [4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3]
    effort = [320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0]
    limit = np.radians([170, 120, 170, 120, 170, 120, 175])
    parent = 0
    for i in range(7):
        joint = pin.JointModelRZ() if i % 2 == 0 else pin.JointModelRY()
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, offsets[i]]))
        parent = model.addJoint(
            parent,
            joint,
            placement,
            f"lbr_joint_{i + 1}",
            np.array([effort[i]]),
            np.array([2.0]),
            np.array([-limit[i]]),
            np.array([limit[i]]),
        )
        model.appendBodyToJoint(parent, _rod(masses[i], offsets[i + 1]), pin.SE3.Identity())
    ee = pin.SE3(np.eye(3), np.array([0.0, 0.0, offsets[7]]))
    model.addFrame(pin.Frame("ee", parent, ee, pin.FrameType.OP_FRAME))
    model.armature = np.full(7, 0.05)
    return model


def sample_model():
    """Pinocchio's 6-DoF sample manipulator (stand-in for the MTM, effort limits raised)."""
    model = pin.buildSampleModelManipulator()
    model.effortLimit = np.full(model.nv, 1000.0)
    model.armature = np.full(model.nv, 0.01)
    return model


def _load_real(name):
    if os.environ.get("DVRK_TEST_STANDIN"):  # force the stand-ins (e.g. to compare)
        return None
    path = ROOT / "config" / "robots" / {"mtm": "mtm.yaml", "kuka": "kuka_lbr.yaml"}[name]
    if not path.exists():
        return None
    try:
        from dvrk_impedance.model import robot as description
    except ImportError:
        return None
    return description.load(str(path))


# Per arm (name, real description?): test pose q0 [rad], bent, away from singularities and
# joint limits (the descriptions' home is the zero pose, for the LBR the stretched-out
# singularity), and omega [rad/s], the closed-loop natural frequency the test gains aim at on
# every axis. The MTM is a haptic device with ~2-3 N m motors: softer, so the test pushes
# stay well inside its effort limits.
SETUPS = {
    ("kuka", True): ([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], 30.0),
    ("kuka", False): ([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], 30.0),
    ("mtm", True): ([0.1, 0.2, 0.1, 0.2, 0.3, 0.1, 0.2], 15.0),
    ("mtm", False): ([0.1, -0.6, 1.2, 0.3, 0.8, 0.2], 30.0),
}


def load_robot(name):
    """(robot, is_real): the shipped description if present, else the stand-in."""
    real = _load_real(name)
    if real is not None:
        return real, True
    if name == "kuka":
        return StandInRobot(lbr_like_model(), "ee"), False
    return StandInRobot(sample_model(), "effector_body"), False


DEFLECTION = np.array([0.004, -0.003, 0.005, 0.02, -0.015, 0.01])  # [m, rad] test push / K


@dataclass
class Arm:
    """A robot with test settings scaled to it: the MTM is light (sub-kg task inertia, tiny
    wrist), the LBR is not, so fixed gains would be stiff for one and sluggish for the other.

    K = Lambda_ii(q0) omega^2 (6,); push = K * DEFLECTION (6,) [N, N m]; D_null (n,) gives
    the self-motion of a redundant arm a ~10/s decay (0 for 6 joints).
    """

    name: str
    robot: object
    real: bool
    q0: np.ndarray
    Lam_ii: np.ndarray
    K: np.ndarray
    push: np.ndarray
    D_null: np.ndarray


def make_arm(name):
    robot, real = load_robot(name)
    q0, omega = SETUPS[name, real]
    q0 = np.array(q0)
    M = robot.mass_matrix(q0)
    J = robot.jacobian(q0)
    Lam_ii = np.diag(task_inertia(M, J))
    K = Lam_ii * omega**2
    push = K * DEFLECTION
    # Saturating joints would void every F / K check: keep the push within half the headroom.
    headroom = np.asarray(robot.effort_limits) - np.abs(robot.gravity(q0))
    assert np.all(np.abs(J.T @ push) < 0.5 * headroom), "test push too strong for this arm"
    D_null = 10.0 * np.diag(M) if robot.nv > 6 else np.zeros(robot.nv)
    return Arm(name, robot, real, q0, Lam_ii, K, push, D_null)


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------


def simulate(robot, law, q0, target, *, T, dt=5e-4, F_push=None, measure=False, v0=None):
    """Integrate M a = tau + J^T F_push - h (semi-implicit Euler, law at every step).

    F_push: (6,) constant wrench on the tip (base frame). measure: pass it to the law as F_ext.
    Returns (q, v, e_history (steps, 6)).
    """
    q = np.array(q0, dtype=float)
    v = np.zeros(robot.nv) if v0 is None else np.array(v0, dtype=float)
    steps = int(round(T / dt))
    hist = np.empty((steps, 6))
    F_ext = F_push if measure else None
    for k in range(steps):
        terms = robot.compute(q, v)
        tau = law.torque(q, v, target, F_ext, dt=dt, terms=terms)
        rhs = tau - terms.h
        if F_push is not None:
            rhs += terms.J.T @ F_push
        v += dt * np.linalg.solve(terms.M, rhs)
        q += dt * v
        hist[k] = law.e
    return q, v, hist


def rk4(robot, law, q0, target, *, T, dt):
    """Classic RK4 of the closed loop (the law is stateless here); returns q history."""
    n = robot.nv

    def f(x):
        q, v = x[:n], x[n:]
        terms = robot.compute(q, v)
        tau = law.torque(q, v, target, dt=dt, terms=terms)
        return np.concatenate([v, np.linalg.solve(terms.M, tau - terms.h)])

    x = np.concatenate([q0, np.zeros(n)])
    qs = [x[:n].copy()]
    for _ in range(int(round(T / dt))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        qs.append(x[:n].copy())
    return np.array(qs)


def hold_target(robot, q):
    return CartesianTarget(robot.forward_kinematics(q).copy())
