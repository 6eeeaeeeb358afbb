"""What a linear arm would do: the response of ``Lambda e'' + D e' + K e = F(t)`` and the
prediction a scenario's damping claim is checked against, with Lambda the Pinocchio task
inertia (pure numpy and the robot model; no ROS)."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from dvrk_impedance.experiments import metrics
from dvrk_impedance.experiments.trace import Trace


def second_order_response(
    Lambda: np.ndarray,
    D: np.ndarray,
    K: np.ndarray,
    pushes: list[tuple[float, np.ndarray]],
    t: np.ndarray,
) -> np.ndarray:
    """Response e(t) of ``Lambda e'' + D e' + K e = F(t)`` from rest, F piecewise constant.

    :param Lambda, D, K: (n, n) inertia, damping, stiffness. :param pushes: (time [s], force
        (n,)) pairs, each force held until the next. :param t: (N,) sample times, s, evenly
        spaced from 0. :returns: (N, n) e at the samples, exact for that input (zero-order
        hold on the sample grid: a push starts at the first sample at or after its time).
    """
    n = len(K)
    dt = float(t[1] - t[0])
    M_inv = np.linalg.inv(Lambda)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n], A[n:, n:] = -M_inv @ K, -M_inv @ D
    augmented = np.zeros((3 * n, 3 * n))
    augmented[: 2 * n, : 2 * n] = A * dt
    augmented[n : 2 * n, 2 * n :] = M_inv * dt
    Phi = expm(augmented)
    Ad, Bd = Phi[: 2 * n, : 2 * n], Phi[: 2 * n, 2 * n :]
    force = np.zeros((len(t), n))
    for at, f in sorted(pushes, key=lambda p: p[0]):
        force[t >= at - 1e-9] = f
    x = np.zeros(2 * n)
    out = np.zeros((len(t), n))
    for k in range(len(t)):
        out[k] = x[:n]
        x = Ad @ x + Bd @ force[k]
    return out


def task_inertia(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Lambda, D_joints) at q from the Pinocchio model: the task inertia
    Lambda = (J M^-1 J^T)^-1 [kg; kg m^2] and the task damping the joints' own viscous damping
    B adds, Jbar^T B Jbar with Jbar = M^-1 J^T Lambda the dynamically consistent inverse."""
    J = robot.jacobian(q)
    MinvJT = np.linalg.solve(robot.mass_matrix(q), J.T)
    Lambda = np.linalg.inv(J @ MinvJT)
    Jbar = MinvJT @ Lambda
    return Lambda, Jbar.T @ np.diag(robot.damping) @ Jbar


def predicted_response(robot, run, tr: Trace, axis: int) -> dict:
    """The response of a linear arm to the run's pushes: Lambda e'' + D e' + K e = F, Lambda
    the Pinocchio task inertia at the first state, D the controller's diagonal design
    2 zeta sqrt(Lambda_ii K_ii) plus what the joints' viscous damping adds. Returns the time
    base, e on ``axis`` for the full 6-D model and for that axis alone (m = Lambda_ii and the
    controller's damping only: exactly zeta), and m."""
    Lambda, D_joints = task_inertia(robot, tr.q[0])
    K = np.array(run.controller["stiffness"], dtype=float)
    zeta = float(run.controller.get("damping_ratio", 1.0))
    D = 2 * zeta * np.sqrt(np.diag(Lambda) * K)
    pushes = [
        (float(e["at"]), (list(e["push"]) + [0.0] * 6)[:6]) for e in run.events if "push" in e
    ]
    t = np.arange(len(tr.t)) * float(np.median(np.diff(tr.t)))  # the states' even grid
    full = second_order_response(Lambda, np.diag(D) + D_joints, np.diag(K), pushes, t)
    i = axis
    one = [(at, f[i : i + 1]) for at, f in pushes]
    single = second_order_response(
        Lambda[i : i + 1, i : i + 1], np.diag(D[i : i + 1]), np.diag(K[i : i + 1]), one, t
    )
    return {
        "t": t,
        "full": full[:, i],
        "axis": single[:, 0],
        "mass_kg": float(Lambda[i, i]),
        "omega_n_rad_s": math.sqrt(K[i] / Lambda[i, i]),
    }


def predicted_pulse(robot, run, tr: Trace, axis: int, band: float) -> dict:
    """What :func:`metrics.push_response` measures on :func:`predicted_response`."""
    theory = predicted_response(robot, run, tr, axis)
    t_on, t_off = [float(e["at"]) for e in run.events if "push" in e][:2]
    return {
        "mass_kg": theory["mass_kg"],
        "omega_n_rad_s": theory["omega_n_rad_s"],
        "full": metrics.push_response(theory["t"], theory["full"], t_on, t_off, band=band),
        "axis": metrics.push_response(theory["t"], theory["axis"], t_on, t_off, band=band),
    }
