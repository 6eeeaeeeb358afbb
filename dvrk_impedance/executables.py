"""The package's executables and how to start one: the console script installed next to this
Python, else `python -m` its module. dvrk-run, dvrk-teleop-sim, the benchmarks and the tests
start nodes this way."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

__all__ = ["MODULES", "executable"]

MODULES = {
    "dvrk-sim": "sim_bridge.sim_node",
    "dvrk-controller": "dvrk_impedance.ros.controller_node",
    "dvrk-record": "dvrk_impedance.ros.record",
    "dvrk-replay": "dvrk_impedance.ros.replay",
    "dvrk-gains": "dvrk_impedance.ros.gains",
    "dvrk-analyze": "dvrk_impedance.experiments.analyze",
    "dvrk-run": "dvrk_impedance.experiments.runner",
    "dvrk-teleop": "dvrk_impedance.ros.teleop_node",
    "dvrk-teleop-sim": "dvrk_impedance.ros.teleop_sim",
    "dvrk-pedal": "dvrk_impedance.ros.pedal",
}


def executable(name: str) -> list[str]:
    """Command line of one of the package's executables: the console script next to this
    Python (bin/, or lib/dvrk_impedance/ as colcon installs it), on PATH, else `python -m`."""
    for candidate in (
        Path(sys.prefix) / "bin" / name,
        Path(sys.prefix) / "lib" / "dvrk_impedance" / name,
        shutil.which(name),
    ):
        if candidate and Path(candidate).exists():
            return [str(candidate)]
    return [sys.executable, "-m", MODULES[name]]
