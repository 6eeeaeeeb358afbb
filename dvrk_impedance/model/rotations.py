"""Rotation matrix -> quaternion, the one home for it (pure): MuJoCo's (w, x, y, z) order for
models and bodies, ROS's (x, y, z, w) for messages. MuJoCo's `mju_mat2Quat` (a message per
period is filled with it), through the compiled core: the same bits as the compiled run's
poses (the engines' bags are compared exactly), and no import of MuJoCo's Python package,
half a second of each node's start-up."""

from __future__ import annotations

import numpy as np

try:
    from dvrk_impedance._compiled import quaternion_wxyz as _mat2quat
except ImportError as exc:
    # Not built at all: the compiled core's own message (how to build it) is raised here.
    from dvrk_impedance.model.robot_terms import _compiled  # noqa: F401

    raise ImportError(
        f"dvrk_impedance._compiled is older than compiled/ ({exc}): run ./dev"
    ) from exc

__all__ = ["quaternion_wxyz", "quaternion_xyzw"]


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a rotation matrix R (3, 3)."""
    return _mat2quat(R)


def quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a rotation matrix R (3, 3), as ROS messages order it."""
    w, x, y, z = quaternion_wxyz(R).tolist()
    return x, y, z, w
