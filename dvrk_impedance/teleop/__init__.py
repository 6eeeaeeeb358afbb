"""Teleoperation of a PSM by an MTM, as the dVRK's: pure core (no ROS).

`core.Teleop` is the operator state machine (arms ready, PSM inserted, orientation aligned,
operator present, clutch, stale streams) and the mapping of MTM motion onto PSM servo_cp;
`feedback` maps the PSM's contact wrench onto the MTM; `channel` carries both directions
with a one-way delay, made passive by `passivity` (time-domain passivity observers and
controllers).
"""

from dvrk_impedance.teleop.core import (
    DVRK_REGISTRATION,
    ArmStatus,
    Command,
    Settings,
    Teleop,
    TeleopState,
    registration_matrix,
)
from dvrk_impedance.teleop.feedback import (
    NonFinite,
    feedback_wrench,
    jaw_command,
    jaw_from_gripper,
)

__all__ = [
    "DVRK_REGISTRATION",
    "ArmStatus",
    "Command",
    "NonFinite",
    "Settings",
    "Teleop",
    "TeleopState",
    "feedback_wrench",
    "jaw_command",
    "jaw_from_gripper",
    "registration_matrix",
]
