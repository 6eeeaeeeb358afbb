"""Robot descriptions: AMBF's ADF files read once, built into Pinocchio and MuJoCo."""

from dvrk_impedance.model.adf import Description, DescriptionError
from dvrk_impedance.model.robot import Robot, config_dir, default_arm, load

__all__ = ["Description", "DescriptionError", "Robot", "config_dir", "default_arm", "load"]
