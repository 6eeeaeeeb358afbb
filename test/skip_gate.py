"""CI's skip gate: with `--allowed-skips=FILE` every skip not named in FILE is a failure.

A skip is how a broken set-up hides (an interfaces build that did not happen, a missing
renderer): CI has everything the suite needs, `../shared` included, so there a skip is only
legitimate while an open issue says why. FILE lists those, one test id a line (as pytest
prints it, `test/test_x.py::test_name[param]`), `#` comments the issue each one waits for.
A disallowed skip becomes the test's failure (its reason kept), so that pytest's own exit
status and closing line say it; a module skipped whole fails its collection. Without the
option (a developer's run, `../shared` perhaps absent) skips stay skips.

The hooks are imported into conftest.py, where pytest finds them. Give the option with `=`
(`--allowed-skips=FILE`): pytest looks for test/conftest.py, which declares it, only when no
path is on the command line, and a separate FILE would count as one.
"""

from __future__ import annotations

from pathlib import Path

import pytest

_allowed: set[str] | None = None  # None: the gate is off
_seen: set[str] = set()


def pytest_addoption(parser):
    parser.addoption(
        "--allowed-skips",
        metavar="FILE",
        help="fail every skip whose test id is not listed in FILE (CI: .ci/allowed_skips)",
    )


def read_allowed(path: Path) -> set[str]:
    """Test ids of an allowlist file: one a line, `#` to the end of a line is a comment."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise pytest.UsageError(f"--allowed-skips: cannot read {path}: {exc.strerror}") from None
    ids = {line.split("#", 1)[0].strip() for line in text.splitlines()}
    ids.discard("")
    for test_id in ids:
        if "::" not in test_id or " " in test_id:
            raise pytest.UsageError(
                f"--allowed-skips {path}: {test_id!r} is not a test id "
                "(test/test_x.py::test_name[param])"
            )
    return ids


def configure(config):
    global _allowed
    path = config.getoption("allowed_skips")
    _allowed = None if path is None else read_allowed(Path(path))
    # The slowest 15 at the end of every run (issue 24), unless --durations says otherwise.
    if config.option.durations is None:
        config.option.durations = 15


def _reason(longrepr) -> str:
    # A skip's longrepr is (file, line, "Skipped: reason").
    return longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if _allowed is None or not report.skipped or hasattr(report, "wasxfail"):
        return report
    if item.nodeid not in _allowed:
        report.outcome = "failed"
        report.longrepr = (
            f"skipped in CI, and {item.nodeid} is not in --allowed-skips: "
            f"{_reason(report.longrepr)}"
        )
    return report


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector):
    report = yield
    if _allowed is not None and report.skipped and collector.nodeid not in _allowed:
        report.outcome = "failed"
        report.longrepr = (
            f"{collector.nodeid} skipped whole in CI, and it is not in --allowed-skips: "
            f"{_reason(report.longrepr)}"
        )
    return report


def pytest_runtest_logreport(report):
    # Where the run's summary is written: in the controller under pytest-xdist, whose workers
    # make the reports.
    if _allowed is not None and report.skipped and report.nodeid in _allowed:
        _seen.add(report.nodeid)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _allowed is None:
        return
    # An allowed skip that did not happen: the issue it waits for may be met, or the id moved.
    stale = sorted(_allowed - _seen)
    if stale and exitstatus in (0, 1):
        terminalreporter.write_sep("-", "allowed skips that did not skip (update the allowlist)")
        for test_id in stale:
            terminalreporter.write_line(test_id)
