"""Message <-> numpy conversions, the one home for them: poses, twists, wrenches, joint states,
stamps and Float64MultiArray matrices. Messages are filled in place (no per-period shells).

Conventions: a pose is a (4, 4) homogeneous matrix; a twist (6,) [linear m/s; angular rad/s];
a wrench (6,) [force N; torque N m]; a stamp an integer count of nanoseconds; a
crtk_msgs/CartesianImpedance the keyword arguments of `dvrk_impedance.servo_ci.ImpedanceGoal`.
"""

from __future__ import annotations

import array

import numpy as np
import pinocchio as pin

from dvrk_impedance.model.rotations import quaternion_wxyz

__all__ = [
    "cartesian_impedance",
    "doubles",
    "fill_joint_state",
    "fill_matrix",
    "fill_pose",
    "fill_twist",
    "fill_wrench",
    "matrix",
    "pose_matrix",
    "rotation_matrix",
    "set_stamp",
    "stamp_ns",
    "twist_vector",
    "wrench_vector",
]

NS = 1_000_000_000


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time -> nanoseconds."""
    return stamp.sec * NS + stamp.nanosec


def set_stamp(header, t_ns: int) -> None:
    """Stamp a std_msgs/Header with t_ns [ns]."""
    header.stamp.sec, header.stamp.nanosec = divmod(int(t_ns), NS)


def doubles(x) -> array.array:
    """array('d') of x: what the message setters store; built from bytes, it skips their
    per-element type checks (tens of microseconds for a JointState)."""
    return array.array("d", np.ascontiguousarray(x, dtype=float).tobytes())


def pose_matrix(pose) -> np.ndarray:
    """geometry_msgs/Pose -> (4, 4). Raises ValueError for non-finite values or a quaternion
    that is not (close to) unit length: a pose command must say what it means."""
    p = pose.position
    values = np.array([p.x, p.y, p.z])
    if not np.all(np.isfinite(values)):
        raise ValueError(f"pose has non-finite values {values.tolist()}")
    T = np.eye(4)
    T[:3, :3] = rotation_matrix(pose.orientation, "pose orientation")
    T[:3, 3] = values
    return T


def rotation_matrix(q, name: str = "orientation") -> np.ndarray:
    """geometry_msgs/Quaternion -> (3, 3). ValueError naming `name` for non-finite values or
    a quaternion that is not (close to) unit length."""
    values = np.array([q.w, q.x, q.y, q.z])
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name} has non-finite values {values.tolist()}")
    norm = float(np.linalg.norm(values))
    if abs(norm - 1.0) > 1e-3:
        raise ValueError(f"{name} is not a unit quaternion (norm {norm:.6g})")
    return pin.Quaternion(*values).normalized().toRotationMatrix()


def _vector3(v) -> list[float]:
    return [v.x, v.y, v.z]


def cartesian_impedance(msg) -> dict:
    """crtk_msgs/CartesianImpedance -> {R_force, p_force, R_torque: (3, 3), (3,), (3, 3);
    position, orientation: (2, 4, 3) [side (negative, positive), term (p, d, bias, deadband),
    axis]}. ValueError naming the field of a bad quaternion (the gains are checked by
    `dvrk_impedance.servo_ci.ImpedanceGoal`)."""

    def gains(negative, positive):
        return np.array(
            [[_vector3(getattr(h, t)) for t in ("p", "d", "bias", "deadband")]
             for h in (negative, positive)]
        )  # fmt: skip

    return {
        "R_force": rotation_matrix(msg.force_orientation, "force_orientation"),
        "p_force": np.array(_vector3(msg.force_position)),
        "R_torque": rotation_matrix(msg.torque_orientation, "torque_orientation"),
        "position": gains(msg.position_negative, msg.position_positive),
        "orientation": gains(msg.orientation_negative, msg.orientation_positive),
    }


def fill_pose(pose, T: np.ndarray) -> None:
    """(4, 4) -> geometry_msgs/Pose, in place."""
    p, o = pose.position, pose.orientation
    p.x, p.y, p.z = T[:3, 3].tolist()
    o.w, o.x, o.y, o.z = quaternion_wxyz(T[:3, :3]).tolist()


def pose_values(T: np.ndarray) -> np.ndarray:
    """(4, 4) -> (7,) (x, y, z, qx, qy, qz, qw): a Pose's doubles in wire order, as
    `fill_pose` writes them (for a CDR template, `bags.cdr.Template`)."""
    w, x, y, z = quaternion_wxyz(T[:3, :3]).tolist()
    return np.array((*T[:3, 3].tolist(), x, y, z, w))


def twist_vector(twist) -> np.ndarray:
    """geometry_msgs/Twist -> (6,) [linear; angular]."""
    lin, ang = twist.linear, twist.angular
    return np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])


def fill_twist(twist, v: np.ndarray) -> None:
    """(6,) [linear; angular] -> geometry_msgs/Twist, in place."""
    lin, ang = twist.linear, twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = np.asarray(v, dtype=float).tolist()


def wrench_vector(wrench) -> np.ndarray:
    """geometry_msgs/Wrench -> (6,) [force; torque]."""
    f, t = wrench.force, wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z])


def fill_wrench(wrench, w: np.ndarray) -> None:
    """(6,) [force; torque] -> geometry_msgs/Wrench, in place."""
    f, t = wrench.force, wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = np.asarray(w, dtype=float).tolist()


def fill_joint_state(msg, q=None, v=None, effort=None) -> None:
    """sensor_msgs/JointState position/velocity/effort from (n,) arrays (None: left as is)."""
    if q is not None:
        msg.position = doubles(q)
    if v is not None:
        msg.velocity = doubles(v)
    if effort is not None:
        msg.effort = doubles(effort)


def fill_matrix(msg, A: np.ndarray, labels=("rows", "columns")) -> None:
    """(r, c) -> std_msgs/Float64MultiArray, row-major, with its layout dims filled."""
    from std_msgs.msg import MultiArrayDimension

    A = np.asarray(A, dtype=float)
    rows, cols = A.shape
    if len(msg.layout.dim) != 2:
        msg.layout.dim = [MultiArrayDimension(), MultiArrayDimension()]
    msg.layout.data_offset = 0
    d0, d1 = msg.layout.dim
    d0.label, d0.size, d0.stride = labels[0], rows, rows * cols
    d1.label, d1.size, d1.stride = labels[1], cols, cols
    msg.data = doubles(A.ravel())


def matrix(msg) -> np.ndarray:
    """std_msgs/Float64MultiArray (2-D layout) -> (r, c)."""
    rows, cols = msg.layout.dim[0].size, msg.layout.dim[1].size
    return np.asarray(msg.data, dtype=float)[msg.layout.data_offset :].reshape(rows, cols)
