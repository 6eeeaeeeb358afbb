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


@pytest.fixture
def start_node(tmp_path, ros_domain):
    """start_node(executable, *args, **ros_params) -> NodeProcess on this test's domain;
    every one is stopped with SIGINT at the end and must have exited cleanly."""
    from ros_testing import NodeProcess, ros_args

    started = []

    def start(name, *args, env=None, **params):
        log = tmp_path / f"{name}-{len(started)}.log"
        node = NodeProcess(name, [*args, *ros_args(**params)], ros_domain, log, env=env)
        started.append(node)
        return node

    yield start
    codes = [node.stop() for node in started]
    for node, code in zip(started, codes, strict=True):
        assert code == 0, f"{node.name} exited with {code}:\n{node.output()}"


@pytest.fixture
def peer(ros_domain):
    """This test's own rclpy node on its ROS domain."""
    from ros_testing import Peer

    p = Peer(ros_domain)
    yield p
    p.close()
