"""Arms for the control-law tests: the shipped descriptions (config/robots), test settings
scaled to each, and a rigid-body integrator of the closed loop (no ROS, no MuJoCo)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dvrk_impedance.control.targets import CartesianTarget
from dvrk_impedance.control.task_space import task_inertia
from dvrk_impedance.model import robot as description

ROOT = Path(__file__).resolve().parents[1]


def load_robot(name):
    """The shipped description of `name` ("mtm", "kuka"): a missing or broken one fails the
    test (there is no stand-in to fall back to)."""
    path = ROOT / "config" / "robots" / {"mtm": "mtm.yaml", "kuka": "kuka_lbr.yaml"}[name]
    return description.load(str(path))


# Per arm: test pose q0 [rad], bent, away from singularities and joint limits (the
# descriptions' home is the zero pose, for the LBR the stretched-out singularity), and omega
# [rad/s], the closed-loop natural frequency the test gains aim at on every axis. The MTM is a
# haptic device with ~2-3 N m motors: softer, so the test pushes stay well inside its effort
# limits.
SETUPS = {
    "kuka": ([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], 30.0),
    "mtm": ([0.1, 0.2, 0.1, 0.2, 0.3, 0.1, 0.2], 15.0),
}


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
    q0: np.ndarray
    Lam_ii: np.ndarray
    K: np.ndarray
    push: np.ndarray
    D_null: np.ndarray


def make_arm(name):
    robot = load_robot(name)
    q0, omega = SETUPS[name]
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
    return Arm(name, robot, q0, Lam_ii, K, push, D_null)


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
