"""The experiment engines: in-process real-time factor, `dvrk-run --all` wall time per engine,
and a sweep's speed-up on 2 Dask workers against 1. Prints each figure with its target.

    python bench/engines.py              # in-process factor and the sweep speed-up
    python bench/engines.py --all        # also dvrk-run --all with each engine, and in-process
                                         # on 2 Dask workers (minutes)
    python bench/engines.py --parallel 5 # only dvrk-run --all in-process on 2 Dask workers, 5
                                         # runs, each once the load average is under 0.5
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from compiled import load_average
from dvrk_impedance.executables import executable
from dvrk_impedance.ros.common import simulation_environment

os.environ.update(simulation_environment())


def line(name: str, value: float, target: float, unit: str, higher_is_better=True) -> None:
    ratio = value / target if higher_is_better else target / value
    sense = ">=" if higher_is_better else "<="
    print(f"{name:<44} {value:10.2f} {unit:<4} target {sense} {target:g}  ratio {ratio:.2f}")


def inprocess_factor(repeats: int = 3) -> float:
    from dvrk_impedance.experiments import scenarios
    from dvrk_impedance.experiments.inprocess import run_inprocess

    run = scenarios.plan("disturbance_mtm").runs[0]
    best = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            t0 = time.perf_counter()
            run_inprocess(run, Path(tmp) / f"run{k}.mcap")
            best = min(best, time.perf_counter() - t0)
    return run.duration / best


def sweep_speedup() -> tuple[float, float]:
    from dvrk_impedance.experiments import sweep

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.yaml"
        path.write_text(
            "name: bench\nscenario: disturbance_mtm\n"
            "grid:\n  controller.damping_ratio: [0.5, 0.7, 0.9, 1.0, 1.2, 1.4]\n"
            "metrics: [overshoot_ratio]\n"
        )
        plan = sweep.load_sweep(str(path))
        walls = []
        for workers in (1, 2):
            t0 = time.perf_counter()
            sweep.run_sweep(plan, Path(tmp) / f"w{workers}", workers=workers, engine="inprocess",
                            progress=False)  # fmt: skip
            walls.append(time.perf_counter() - t0)
    return walls[0], walls[1]


def run_all(engine: str, workers: int = 1) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [*executable("dvrk-run"), "--all", "--engine", engine, "--workers", str(workers),
             "--out", tmp, "--bags", f"{tmp}/bags"],
            check=True, stdout=subprocess.DEVNULL,
        )  # fmt: skip
        return time.perf_counter() - t0


def parallel_runs(rounds: int, quiet: float = 0.5) -> None:
    """`dvrk-run --all --engine inprocess --workers 2` `rounds` times, each started once the
    1-minute load average is under `quiet` (the runs before it leave their own), with the load
    beside each and the median against its target."""
    walls = []
    for k in range(rounds):
        while os.getloadavg()[0] >= quiet:
            time.sleep(5.0)
        load = load_average()
        walls.append(run_all("inprocess", 2))
        print(f"  round {k + 1}/{rounds}: {walls[-1]:.2f} s  [{load}]", flush=True)
    line("dvrk-run --all, in-process, 2 Dask workers", statistics.median(walls), 20.0, "s",
         higher_is_better=False)  # fmt: skip
    print(f"  median of {rounds}, {min(walls):.2f}-{max(walls):.2f} s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--all", action="store_true", help="also time dvrk-run --all per engine")
    parser.add_argument("--parallel", type=int, metavar="N", default=0,
                        help="only dvrk-run --all in-process on 2 workers, N runs")  # fmt: skip
    args = parser.parse_args()
    if args.parallel:
        parallel_runs(args.parallel)
        return 0
    line("in-process real-time factor (disturbance)", inprocess_factor(), 20.0, "x")
    one, two = sweep_speedup()
    print(f"sweep of 6 points: 1 worker {one:.1f} s, 2 workers {two:.1f} s")
    line("sweep speed-up, 2 workers / 1", one / two, 1.7, "x")
    if args.all:
        line("dvrk-run --all, in-process", run_all("inprocess"), 60.0, "s", higher_is_better=False)
        line("dvrk-run --all, in-process, 2 Dask workers", run_all("inprocess", 2), 20.0, "s",
             higher_is_better=False)  # fmt: skip
        line("dvrk-run --all, DDS", run_all("dds"), 340.0, "s", higher_is_better=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
