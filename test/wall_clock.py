"""Tests whose criterion is the wall clock run with no other test beside them.

`./dev test` runs the suite on two pytest-xdist workers. Most tests judge simulated time,
lockstep runs or ratios, and a second test on the other core changes nothing for them. A few
judge what only a realtime run shows: replay timing, a watchdog, force feedback over DDS at the
arm's rate. Those are marked `@pytest.mark.wall_clock` and run alone, as the dVRK's own loop
would, with the margins the dVRK gives (each test says so).

Two `flock` locks in a folder the workers share do it: every test holds the main lock shared
while it runs (set-up and teardown included, so module fixtures count), a wall_clock test holds
it exclusive. The turnstile in front keeps a waiting wall_clock test from being starved by the
other worker's stream of short tests: it holds the turnstile while it waits, and every test
passes the turnstile before it takes the main lock. Without xdist the locks are never contended.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest

MARKER = "wall_clock"

# The controller process names the folder; the workers it starts inherit it.
_OWNER = "DVRK_TEST_LOCKS" not in os.environ
_FOLDER = Path(os.environ.setdefault("DVRK_TEST_LOCKS", tempfile.mkdtemp(prefix="dvrk-tests-")))


def configure(config) -> None:
    if _OWNER:
        config.add_cleanup(lambda: shutil.rmtree(_FOLDER, ignore_errors=True))
    config.addinivalue_line(
        "markers",
        f"{MARKER}: judged on the wall clock (a realtime run): runs with no other test beside it",
    )


@contextmanager
def alone(exclusive: bool):
    """Hold the suite's main lock: exclusive (no other test runs) or shared (others may)."""
    with open(_FOLDER / "turnstile", "a") as turnstile, open(_FOLDER / "main", "a") as main:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        if exclusive:  # waits for the tests running now; new ones queue at the turnstile
            fcntl.flock(main, fcntl.LOCK_EX)
        fcntl.flock(turnstile, fcntl.LOCK_UN)
        if not exclusive:
            fcntl.flock(main, fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(main, fcntl.LOCK_UN)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    with alone(item.get_closest_marker(MARKER) is not None):
        return (yield)
