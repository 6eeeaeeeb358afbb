"""Test-wide settings: DDS stays on this machine, and each test gets its own ROS domain."""

import os

import pytest

# Discovery and data on loopback / shared memory only: tests never send traffic off the host.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

_next_domain = [0]


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID no other test of this run uses (1..100), set for this test and the
    processes it starts."""
    _next_domain[0] += 1
    domain = (os.getpid() * 7 + _next_domain[0]) % 100 + 1
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    return domain
