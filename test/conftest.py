"""Test-wide settings: DDS stays on this machine, and each test gets its own ROS domain."""

import os
from pathlib import Path

import pytest

# CI's skip gate (--allowed-skips) and the --durations default: hooks pytest finds by name here.
from skip_gate import (  # noqa: F401
    pytest_addoption,
    pytest_configure,
    pytest_make_collect_report,
    pytest_runtest_makereport,
    pytest_terminal_summary,
)

# The real AMBF files (../shared beside the clone, or $DVRK_SHARED): the tests that need them skip
# with this path as their reason when it is absent.
SHARED = Path(os.environ.get("DVRK_SHARED") or Path(__file__).resolve().parents[2] / "shared")
AMBF_MODELS = SHARED / "ambf_models"
AMBF_ROBOTS = AMBF_MODELS / "descriptions/multi-bodies/robots"

# Discovery and data on loopback / shared memory only: tests never send traffic off the host.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

# Fast DDS on Linux can use these domain ids only (the others' ports do not fit).
VALID_DOMAINS = (*range(0, 102), *range(215, 233))
_USER_DOMAIN = os.environ.get("ROS_DOMAIN_ID", "").strip()
if _USER_DOMAIN and (not _USER_DOMAIN.isdigit() or int(_USER_DOMAIN) not in VALID_DOMAINS):
    raise pytest.UsageError(
        f"ROS_DOMAIN_ID {_USER_DOMAIN!r} is not a domain id Fast DDS can use on Linux "
        "(0..101, 215..232)"
    )
# The user's id is the base when set; else one from the pid, so that test sessions started side
# by side on this machine start far apart.
_BASE = (
    VALID_DOMAINS.index(int(_USER_DOMAIN)) if _USER_DOMAIN else os.getpid() * 7 % len(VALID_DOMAINS)
)
_next_domain = [0]


def pytest_report_header(config):
    origin = f"ROS_DOMAIN_ID {_USER_DOMAIN}" if _USER_DOMAIN else "the test session's pid"
    return (
        f"ROS domains: one per test, from {VALID_DOMAINS[_BASE]} ({origin}) on through the "
        "valid ids 0..101, 215..232"
    )


def new_domain() -> int:
    """A ROS_DOMAIN_ID no other test of this run has used (until the valid ids wrap around).
    Processes of a run that ended must not share a domain with the next run: Fast DDS's
    shared-memory ports are reused and stale samples reach the new readers."""
    domain = VALID_DOMAINS[(_BASE + _next_domain[0]) % len(VALID_DOMAINS)]
    _next_domain[0] += 1
    return domain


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
