"""Instructions the compiled core executes per period, counted by callgrind.

    .venv/bin/python bench/instructions.py [--duration 2.0]

A figure the machine's load does not change. On the shared 2-core VM the same in-process run
measured 23-54x real time within a few minutes (bench/compiled.py prints medians and the ratio
to the Python reference for that reason). The instructions of the same code on the same run
are the same every time: a change to the core is judged by them, its speed by compiled.py.

Counts `disturbance_mtm`'s first run (`--duration` simulated seconds) under valgrind's
callgrind, which is not part of the set-up (Debian: apt-get install valgrind). Only what runs
inside `run_periods` is counted, i.e. the in-process engine's periods (world step, controller
period, records). Printed per control period:
- the whole period;
- the controller's period (`update_controller`), and within it the robot terms
  (`compute_terms`);
- MuJoCo's step (`step_world`).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

RUN = """
import sys
sys.path.insert(0, {bench!r})
from compiled import inprocess_seconds
inprocess_seconds("compiled", {duration!r})
"""
FUNCTIONS = ("run_periods", "update_controller", "compute_terms", "step_world")


def inclusive_counts(profile: Path) -> dict[str, int]:
    """Inclusive instruction counts of FUNCTIONS from a callgrind profile."""
    text = subprocess.run(
        ["callgrind_annotate", "--inclusive=yes", str(profile)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    counts = {}
    for line in text.splitlines():
        match = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+\S*?dvrk::(\w+)\(", line)
        if match and match.group(2) in FUNCTIONS and match.group(2) not in counts:
            counts[match.group(2)] = int(match.group(1).replace(",", ""))
    return counts


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated s")
    args = parser.parse_args(argv)
    missing = [tool for tool in ("valgrind", "callgrind_annotate") if not shutil.which(tool)]
    if missing:
        print(f"instructions.py: {', '.join(missing)} not found (apt-get install valgrind)")
        return 2
    bench = str(Path(__file__).resolve().parent)
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "callgrind.%p"
        subprocess.run(
            ["valgrind", "--tool=callgrind", "--trace-children=yes",
             f"--callgrind-out-file={out}", "--toggle-collect=*run_periods*",
             sys.executable, "-c", RUN.format(bench=bench, duration=args.duration)],
            check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        profile = max(Path(folder).glob("callgrind.*"), key=os.path.getsize)
        counts = inclusive_counts(profile)
    periods = round(args.duration / 1e-3)  # disturbance_mtm: 1 kHz
    print(f"disturbance_mtm, {args.duration} s simulated ({periods} periods), instructions "
          "per period (callgrind, inclusive):")  # fmt: skip
    labels = {
        "run_periods": "in-process period (world + controller + records)",
        "update_controller": "controller period",
        "compute_terms": "  of which robot terms",
        "step_world": "MuJoCo step",
    }
    for name in FUNCTIONS:
        if name not in counts:
            print(f"  {labels[name]}: not in the profile")
            continue
        print(f"  {labels[name]}: {counts[name] / periods / 1e3:.2f} k")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
