"""The dVRK's own Cartesian impedance (CRTK servo_ci, crtk_msgs/CartesianImpedance), pure
(numpy and Pinocchio, no ROS), one vocabulary for the simulated arm (`sim_bridge.arm`, which
runs it) and the controller (`controller/servo_ci`, which sets its seed law's gains per
axis and side from it, `seed_law`): per-axis stiffness, damping, bias (a feed-forward force or
torque) and deadband on each side of a frame, as sawControllers' osaCartesianImpedanceController
computes it for the dVRK's MTM.

Position: the error e = R_f^T (p - p_f) and the velocity R_f^T v, in the `force_orientation`
frame R_f about `force_position` p_f; orientation: e = log3(R_t^T R) and R_t^T w, about and in
`torque_orientation` R_t. Per axis, the gains of the side the error is on (positive when
e > 0, else negative) give f_i = P_i (e_i -+ deadband_i, zero inside the deadband) + D_i v_i +
bias_i, and the force goes back to base axes (R_f f, R_t tau). The dVRK's sign convention:
restoring stiffness and damping are negative numbers (its example: p.z = -200 N/m,
d.z = -5 N s/m); a positive one pushes away from the frame, so it is refused. Half-space gains
(one side stiff, the other zero) make haptic walls and planes.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

SIDES = ("negative", "positive")  # index 0, 1 of the first axis of a gains array
TERMS = ("p", "d", "bias", "deadband")  # index of the second axis
AXES = ("x", "y", "z")
PARTS = ("position", "orientation")
UNITS = {
    "position": ("N/m", "N s/m", "N", "m"),
    "orientation": ("N m/rad", "N m s/rad", "N m", "rad"),
}


class ImpedanceGoal:
    """One servo_ci set-point (the dVRK's "goal" of its impedance controller).

    R_force, R_torque: (3, 3) rotations (base frame) of the force and torque frames;
    p_force: (3,) [m] the spring's centre, base frame; position, orientation: (2, 4, 3) gains,
    [side (negative, positive), term (p, d, bias, deadband), axis (x, y, z)], units as `UNITS`.
    Raises ValueError naming the message field (e.g. `position_negative.p.z`) of a
    non-finite value or a positive (unstable) stiffness or damping (a deadband's sign is
    ignored, as the dVRK's).
    """

    def __init__(self, R_force, p_force, R_torque, position, orientation):
        self.R_force = np.array(R_force, dtype=float).reshape(3, 3)
        self.p_force = np.array(p_force, dtype=float).reshape(3)
        self.R_torque = np.array(R_torque, dtype=float).reshape(3, 3)
        self.gains = {
            "position": np.array(position, dtype=float).reshape(2, 4, 3),
            "orientation": np.array(orientation, dtype=float).reshape(2, 4, 3),
        }
        if not np.all(np.isfinite(self.p_force)):
            raise ValueError(f"force_position: non-finite values {self.p_force.tolist()}")
        for part in PARTS:
            check_gains(part, self.gains[part])

    @property
    def stiffness(self) -> np.ndarray:
        """(2, 6) [N/m x3, N m/rad x3] restoring stiffness -P per side (negative, positive)."""
        return -np.hstack([self.gains[part][:, 0] for part in PARTS])

    @property
    def damping(self) -> np.ndarray:
        """(2, 6) [N s/m x3, N m s/rad x3] restoring damping -D per side."""
        return -np.hstack([self.gains[part][:, 1] for part in PARTS])

    def wrench(self, T: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """(6,) [N; N m] base axes at the tip, for the tip pose T (4, 4) and twist (6,)
        [m/s; rad/s] (base axes at the tip)."""
        Rf, Rt = self.R_force, self.R_torque
        force = _half_planes(
            Rf.T @ (T[:3, 3] - self.p_force), Rf.T @ twist[:3], self.gains["position"]
        )
        torque = _half_planes(
            pin.log3(Rt.T @ T[:3, :3]), Rt.T @ twist[3:], self.gains["orientation"]
        )
        return np.concatenate((Rf @ force, Rt @ torque))


def _half_planes(e: np.ndarray, v: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """(3,) P (e beyond the deadband) + D v + bias per axis, each with its side's gains."""
    positive = e > 0
    g = gains[positive.astype(int), :, np.arange(3)]  # (3 axes, 4 terms)
    deadband = np.abs(g[:, 3])
    e = np.where(positive, np.maximum(e - deadband, 0.0), np.minimum(e + deadband, 0.0))
    return g[:, 0] * e + g[:, 1] * v + g[:, 2]


def field(part: str, side: int, term: int, axis: int) -> str:
    """The message field of one gain, e.g. 'position_negative.p.z'."""
    return f"{part}_{SIDES[side]}.{TERMS[term]}.{AXES[axis]}"


def check_gains(part: str, gains: np.ndarray) -> None:
    """ValueError naming the first bad field of `part`'s gains (2, 4, 3)."""
    for index in np.ndindex(gains.shape):
        term = index[1]
        value, name = gains[index], field(part, *index)
        unit = UNITS[part][term]
        if not np.isfinite(value):
            raise ValueError(f"{name}: {value} is not finite")
        if term in (0, 1) and value > 0:
            kind = "stiffness" if term == 0 else "damping"
            raise ValueError(
                f"{name}: {value:g} {unit} is a positive {kind}, which pushes away from the "
                f"frame (unstable); the dVRK writes a restoring {kind} as a negative number"
            )


def seed_law(ci: ImpedanceGoal) -> tuple[dict, np.ndarray, np.ndarray]:
    """What the controller's seed impedance law takes of a servo_ci: ({mode, stiffness,
    damping, stiffness_negative, damping_negative} for `Controller.configure`, the target
    pose (4, 4) (force_position, torque_orientation: the spring's centre, as the dVRK's), the
    feed-forward wrench (6,) [N; N m] base axes (the bias) for `Controller.servo_cf`).

    The seed law is diagonal in base axes, per side (`CartesianImpedance`: the positive
    side's gains where the error e_i > 0, the dVRK's rule) with no deadband and one
    feed-forward, so a servo_ci it cannot express is refused (ValueError naming the field): a
    nonzero deadband, biases that differ between the sides, or a rotated frame under gains
    that differ between its axes or its sides (the law's axes and sides are the base frame's;
    isotropic symmetric gains do not depend on the frame). Sides that agree set the
    symmetric law (stiffness_negative, damping_negative empty).
    """
    for part in PARTS:
        g = ci.gains[part]
        for side, axis in zip(*np.nonzero(g[:, 3]), strict=True):
            raise ValueError(
                f"{field(part, side, 3, axis)}: deadband {g[side, 3, axis]:g}: the "
                "controller's impedance law has none"
            )
        for axis in np.nonzero(g[0, 2] != g[1, 2])[0]:
            raise ValueError(
                f"{field(part, 0, 2, axis)} = {g[0, 2, axis]:g} and "
                f"{field(part, 1, 2, axis)} = {g[1, 2, axis]:g} differ: the controller's "
                "feed-forward is one wrench"
            )
    for part, R, name in (("position", ci.R_force, "force_orientation"),
                          ("orientation", ci.R_torque, "torque_orientation")):  # fmt: skip
        g = ci.gains[part][:, :2]  # stiffness and damping, both sides
        rotated = not np.allclose(R, np.eye(3), atol=1e-9)
        if rotated and not np.all(g == g[:1, :, :1]):
            raise ValueError(
                f"{name}: a rotated frame with gains that differ between its axes or sides: "
                "the controller's impedance gains are per side of the base axes"
            )
    stiffness, damping = ci.stiffness, ci.damping  # (2, 6): negative, positive
    sided = [bool(np.any(x[0] != x[1])) for x in (stiffness, damping)]
    changes = {
        "mode": "impedance",
        "stiffness": stiffness[1].tolist(),
        "damping": damping[1].tolist(),
        "stiffness_negative": stiffness[0].tolist() if sided[0] else [],
        "damping_negative": damping[0].tolist() if sided[1] else [],
    }
    target = np.eye(4)
    target[:3, :3], target[:3, 3] = ci.R_torque, ci.p_force
    bias = np.concatenate(
        (ci.R_force @ ci.gains["position"][0, 2], ci.R_torque @ ci.gains["orientation"][0, 2])
    )
    return changes, target, bias


__all__ = [
    "AXES",
    "PARTS",
    "SIDES",
    "TERMS",
    "ImpedanceGoal",
    "check_gains",
    "field",
    "seed_law",
]
