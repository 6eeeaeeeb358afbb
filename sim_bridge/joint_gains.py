"""The simulated arm's joint PID gains: the dVRK's for the MTM (FACTS), else critically damped
at 8 Hz with each joint's inertia at home. Pure (numpy)."""

from __future__ import annotations

import numpy as np

# dVRK MTM joint PID gains (FACTS), used for an arm with the MTM's joints.
MTM_JOINTS = (
    "outer_yaw",
    "shoulder_pitch",
    "elbow_pitch",
    "wrist_platform",
    "wrist_pitch",
    "wrist_yaw",
    "wrist_roll",
)
MTM_P = (100.0, 80.0, 80.0, 3.0, 1.0, 0.4, 0.15)  # [N m/rad]
MTM_D = (10.0, 5.0, 5.0, 0.35, 0.028, 0.015, 0.005)  # [N m s/rad]
OTHER_BANDWIDTH = 2 * np.pi * 8.0  # [rad/s] other arms: critically damped at 8 Hz at home


def default_gains(robot) -> tuple[np.ndarray, np.ndarray]:
    """(p, d) joint PID gains: the dVRK's for the MTM, else critically damped at 8 Hz."""
    if tuple(robot.joint_names) == MTM_JOINTS:
        return np.array(MTM_P), np.array(MTM_D)
    m = np.diag(robot.mass_matrix(robot.home))
    return m * OTHER_BANDWIDTH**2, 2.0 * m * OTHER_BANDWIDTH


__all__ = ["MTM_D", "MTM_JOINTS", "MTM_P", "default_gains"]
