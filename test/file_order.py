"""The order the test files are handed to the xdist workers: longest first.

`./dev test` runs a test file to a worker (`--dist loadfile`) and hands out the files in
collection order (`--no-loadscope-reorder`; xdist's own order is by the number of tests, which
put the long files with few tests last: one worker then ran a 20 s file while the other had
finished). Here the collection is sorted by the seconds each file took in a run
(`file_durations.txt`; a file not listed counts NEW_FILE seconds), so the last files handed
out are the short ones and the workers end together. The order never changes a result.
"""

from __future__ import annotations

from pathlib import Path

DURATIONS = Path(__file__).with_name("file_durations.txt")
NEW_FILE = 5.0  # [s] a file not in DURATIONS yet: before the short ones


def file_seconds() -> dict[str, float]:
    seconds = {}
    for line in DURATIONS.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            value, name = line.split()
            seconds[name] = float(value)
    return seconds


def pytest_collection_modifyitems(config, items) -> None:
    seconds = file_seconds()
    first = {}
    for item in items:
        first.setdefault(item.path.name, len(first))
    # A stable sort: each file's tests stay in their order, and the files stay together.
    items.sort(key=lambda it: (-seconds.get(it.path.name, NEW_FILE), first[it.path.name]))
