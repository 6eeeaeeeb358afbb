"""Test-wide settings: DDS stays on this machine, and each test gets its own ROS domain."""

import os
from pathlib import Path

import pytest
import skip_gate
import wall_clock

# CI's skip gate (--allowed-skips) and the --durations default, and the wall-clock tests run
# alone under xdist: hooks pytest finds by name here.
from skip_gate import (  # noqa: F401
    pytest_addoption,
    pytest_make_collect_report,
    pytest_runtest_logreport,
    pytest_runtest_makereport,
    pytest_terminal_summary,
)
from wall_clock import pytest_runtest_protocol  # noqa: F401

from dvrk_impedance.ros.common import simulation_environment


def pytest_configure(config):
    skip_gate.configure(config)
    wall_clock.configure(config)


# The real AMBF files (../shared beside the clone, or $DVRK_SHARED): the tests that need them skip
# with this path as their reason when it is absent.
SHARED = Path(os.environ.get("DVRK_SHARED") or Path(__file__).resolve().parents[2] / "shared")
AMBF_MODELS = SHARED / "ambf_models"
AMBF_ROBOTS = AMBF_MODELS / "descriptions/multi-bodies/robots"

# Discovery and data on loopback / shared memory only (tests never send traffic off the host),
# with the simulation's discovery profile: every process a test starts inherits both.
os.environ.update(simulation_environment({}))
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
# by side on this machine start far apart. Under pytest-xdist the workers share the base their
# controller chose (inherited through the environment) and each takes its own block of ids.
if _USER_DOMAIN:
    _BASE = VALID_DOMAINS.index(int(_USER_DOMAIN))
else:
    _BASE = int(
        os.environ.setdefault("DVRK_TEST_DOMAIN_BASE", str(os.getpid() * 7 % len(VALID_DOMAINS)))
    )
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw"))
_BLOCK = len(VALID_DOMAINS) // _WORKERS
_next_domain = [0]


def pytest_report_header(config):
    origin = f"ROS_DOMAIN_ID {_USER_DOMAIN}" if _USER_DOMAIN else "the test session's pid"
    n = getattr(config.option, "numprocesses", None) or 1  # printed by xdist's controller
    workers = f", in {n} blocks of {len(VALID_DOMAINS) // n}, one a worker" if n > 1 else ""
    return (
        f"ROS domains: one per test, from {VALID_DOMAINS[_BASE]} ({origin}) on through the "
        f"valid ids 0..101, 215..232{workers}"
    )


def new_domain() -> int:
    """A ROS_DOMAIN_ID no other test of this run has used (until this worker's block of the valid
    ids wraps around).
    Processes of a run that ended must not share a domain with the next run: Fast DDS's
    shared-memory ports are reused and stale samples reach the new readers."""
    k = _WORKER * _BLOCK + _next_domain[0] % _BLOCK
    domain = VALID_DOMAINS[(_BASE + k) % len(VALID_DOMAINS)]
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
    codes = NodeProcess.stop_together(started)
    for node, code in zip(started, codes, strict=True):
        assert code == 0, f"{node.name} exited with {code}:\n{node.output()}"


@pytest.fixture
def peer(ros_domain):
    """This test's own rclpy node on its ROS domain."""
    from ros_testing import Peer

    p = Peer(ros_domain)
    yield p
    p.close()
