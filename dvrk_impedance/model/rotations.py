"""Rotation matrix -> quaternion, the one home for it (pure): MuJoCo's (w, x, y, z) order for
models and bodies, ROS's (x, y, z, w) for messages. `mju_mat2Quat` is the fastest exact
conversion at hand (a message per period is filled with it)."""

from __future__ import annotations

import numpy as np
from mujoco import mju_mat2Quat

__all__ = ["quaternion_wxyz", "quaternion_xyzw"]


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a rotation matrix R (3, 3)."""
    q = np.empty(4)
    mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a rotation matrix R (3, 3), as ROS messages order it."""
    w, x, y, z = quaternion_wxyz(R).tolist()
    return x, y, z, w
