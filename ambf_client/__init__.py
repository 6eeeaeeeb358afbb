"""`from ambf_client import Client`, as AMBF's scripts write it: the AMBF-style client of
dvrk_impedance (dvrk_impedance.ambf) over ROS 2."""

from dvrk_impedance.ambf.client import Client
from dvrk_impedance.ambf.objects import RigidBody, World

__all__ = ["Client", "RigidBody", "World"]
