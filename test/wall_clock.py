"""Tests whose criterion is the wall clock run with no other test beside them.

`./dev test` runs the suite on two pytest-xdist workers. Most tests judge simulated time,
lockstep runs or ratios, and a second test on the other core changes nothing for them. A few
judge what only a realtime run shows: replay timing, a watchdog, discovery's announcements.
Those are marked `@pytest.mark.wall_clock` and run alone, as the dVRK's own loop would, with
the margins the dVRK gives (each test says so).

Two `flock` locks in a folder the workers share do it: every test holds the main lock shared
while it runs (set-up and teardown included, so module fixtures count), a wall_clock test holds
it exclusive. The turnstile in front keeps a waiting wall_clock test from being starved by the
other worker's stream of short tests: it holds the turnstile while it waits, and every test
passes the turnstile before it takes the main lock. A worker's consecutive wall_clock tests
keep the exclusive lock between them. Without xdist the locks are never contended.

A realtime test whose nodes run under SCHED_FIFO (their `realtime_priority`), as the dVRK runs
its loops on a busy workstation, is marked `realtime` instead: its loop takes the cores before
any other test's processes, so it runs beside them (measured beside two busy loops, each says
how its margins held); where the machine refuses SCHED_FIFO it runs alone, as wall_clock.
"""

from __future__ import annotations

import fcntl
import functools
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

MARKER = "wall_clock"
REALTIME = "realtime"
REALTIME_PRIORITY = 50  # [SCHED_FIFO] a realtime test's nodes' realtime_priority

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
    config.addinivalue_line(
        "markers",
        f"{REALTIME}: a realtime run whose nodes run under SCHED_FIFO (realtime_priority > 0): "
        f"beside other tests where the machine grants it, else alone as {MARKER}",
    )


class _Hold:
    """The suite's main lock, held by this worker: exclusive (no other test runs) or shared
    (others may)."""

    def __init__(self, exclusive: bool):
        self.turnstile, self.main = open(_FOLDER / "turnstile", "a"), open(_FOLDER / "main", "a")
        fcntl.flock(self.turnstile, fcntl.LOCK_EX)
        if exclusive:  # waits for the tests running now; new ones queue at the turnstile
            fcntl.flock(self.main, fcntl.LOCK_EX)
        fcntl.flock(self.turnstile, fcntl.LOCK_UN)
        if not exclusive:
            fcntl.flock(self.main, fcntl.LOCK_SH)

    def release(self) -> None:
        fcntl.flock(self.main, fcntl.LOCK_UN)
        self.main.close()
        self.turnstile.close()


@functools.cache
def fifo_granted() -> bool:
    """Whether this machine grants SCHED_FIFO (root, or an rtprio limit), tried in a child."""
    fifo = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(7))"
    return subprocess.run([sys.executable, "-c", fifo], capture_output=True).returncode == 0


def _judged_on_the_wall_clock(item) -> bool:
    if item is None:
        return False
    realtime = item.get_closest_marker(REALTIME) is not None
    return item.get_closest_marker(MARKER) is not None or (realtime and not fifo_granted())


_kept: list[_Hold] = []  # an exclusive hold kept for this worker's next wall_clock test


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    exclusive = _judged_on_the_wall_clock(item)
    # A kept hold is exclusive, and kept only when this item is a wall_clock test.
    hold = _kept.pop() if _kept else _Hold(exclusive)
    try:
        return (yield)
    finally:
        # Consecutive wall_clock tests keep the lock: released in between, the other worker
        # would start a test, which the next one would then wait for.
        if exclusive and _judged_on_the_wall_clock(nextitem):
            _kept.append(hold)
        else:
            hold.release()
