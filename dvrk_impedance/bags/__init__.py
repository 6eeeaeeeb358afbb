"""rosbag2-compatible MCAP bags: writing, reading, wire-exact CDR, message schemas."""

from dvrk_impedance.bags.reader import *  # noqa: F403
from dvrk_impedance.bags.reader import __all__  # noqa: F401
