"""The simulated arm's vocabulary, shared by the arm and its devices (the PSM's jaw): the CRTK
operating states, the command modes and the refusal. Pure (no ROS)."""

from __future__ import annotations

import enum


class State(enum.StrEnum):
    DISABLED = "DISABLED"
    ENABLED = "ENABLED"
    PAUSED = "PAUSED"
    FAULT = "FAULT"


class Mode(enum.Enum):
    BRAKE = "brake"  # disabled / fault: hold where the arm stopped
    POSITION = "position"  # joint setpoint (servo_jp/jr/jv/cp/cv, hold)
    MOVE = "move"  # a joint move (move_jp/jr/cp, home)
    EFFORT = "effort"  # servo_jf
    WRENCH = "wrench"  # servo_cf
    IMPEDANCE = "impedance"  # servo_ci: the dVRK's Cartesian impedance over gravity compensation
    FREE = "free"  # gravity compensation only


class Refused(ValueError):
    """A command the arm does not apply; the message says why. The last command stays."""


STATE_COMMANDS = ("enable", "disable", "home", "unhome", "pause", "resume")

__all__ = ["STATE_COMMANDS", "Mode", "Refused", "State"]
