"""Where the README's first examples import from; the code lives in `dvrk_impedance.model`."""

from dvrk_impedance.model.robot import *  # noqa: F403
from dvrk_impedance.model.robot import DescriptionError, Robot, config_dir, default_arm, load  # noqa: F401
