"""Test-wide settings: DDS stays on this machine, and each test gets its own ROS domain."""

import os

import pytest

# Discovery and data on loopback / shared memory only: tests never send traffic off the host.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

_next_domain = [0]


def new_domain() -> int:
    """A ROS_DOMAIN_ID (1..100) no other test of this run has used. Processes of a run that
    ended must not share a domain with the next run: Fast DDS's shared-memory ports are
    reused and stale samples reach the new readers."""
    _next_domain[0] += 1
    return (os.getpid() * 7 + _next_domain[0]) % 100 + 1


@pytest.fixture
def ros_domain(monkeypatch):
    """This test's ROS_DOMAIN_ID, set for it and the processes it starts."""
    domain = new_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    return domain


@pytest.fixture
def start_node(tmp_path, ros_domain):
    """start_node(executable, *args, **ros_params) -> NodeProcess on this test's domain;
    every one is stopped with SIGINT at the end and must have exited cleanly."""
    from ros_testing import NodeProcess, ros_args

    started = []

    def start(name, *args, env=None, domain=None, **params):
        log = tmp_path / f"{name}-{len(started)}.log"
        args = [*args, *ros_args(**params)]
        node = NodeProcess(name, args, domain or ros_domain, log, env=env)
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
