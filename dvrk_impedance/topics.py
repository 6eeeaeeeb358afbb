"""Topic names shared by the nodes, the engines and the bag readers.

The arm owns the CRTK topics under `/<arm>` (its own `setpoint_cp` is what the arm itself
tracks). Our controller's topics live under `/<arm>/controller`: the pose it drives the arm to
(`setpoint_cp`) and the pose it is asked to hold (`servo_cp`), so nothing but the arm publishes
the arm's `setpoint_cp`, and a pose meant for the controller never reaches the arm's servo_cp.
"""

from __future__ import annotations

from collections.abc import Container


def controller_setpoint_cp(arm: str) -> str:
    """The controller's desired pose (geometry_msgs/PoseStamped)."""
    return f"/{arm}/controller/setpoint_cp"


def controller_servo_cp(arm: str) -> str:
    """A pose for the controller to hold (geometry_msgs/PoseStamped)."""
    return f"/{arm}/controller/servo_cp"


def controller_servo_cf(arm: str) -> str:
    """A wrench the controller adds at the tip, base axes (geometry_msgs/WrenchStamped): the
    teleoperation's force feedback on an impedance-controlled MTM."""
    return f"/{arm}/controller/servo_cf"


def controller_servo_ci(arm: str) -> str:
    """The dVRK's Cartesian impedance (crtk_msgs/CartesianImpedance) setting the controller's
    seed law: K_d, D_d per axis, the target, the feed-forward wrench."""
    return f"/{arm}/controller/servo_ci"


def desired_pose(topics: Container[str], arm: str) -> str | None:
    """The topic of a bag holding the desired tip pose of `arm`: our controller's, else the
    arm's own setpoint (a bag recorded on a real dVRK arm); None when neither is there."""
    for topic in (controller_setpoint_cp(arm), f"/{arm}/setpoint_cp"):
        if topic in topics:
            return topic
    return None
