"""An AMBF-style Python client over ROS 2 (AMBF's method names); see client.py."""

from dvrk_impedance.ambf.client import Client
from dvrk_impedance.ambf.objects import RigidBody, World

__all__ = ["Client", "RigidBody", "World"]
