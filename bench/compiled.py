"""The compiled core against the Python reference, measured in the same run.

    .venv/bin/python bench/compiled.py [--rounds 5] [--cycles 3000] [--duration 10.0]

1. Per control period on the MTM (6D impedance, M_d = Lambda, diagonal damping): the robot
   terms and the law, `Controller.update` as the nodes call it, engine "python" against
   engine "compiled" on the same states (target: <= 3 us; >= 8x the Python path).
2. The in-process engine with bags: `disturbance_mtm`'s first run (world + controller + MCAP
   writing), real-time factor = simulated / wall time, both engines (target >= 50x, >= 8x).
   The compiled run's wall time is split, from two runs of different length, into what grows
   with the run (the core's periods and the bag's chunks: compression, index; per simulated
   ms) and what a run costs whatever its length (robot and scene loading, MuJoCo's compile,
   the bag's set-up and close): the target needs both small.

3. The in-process teleoperation, `teleop_contact`'s run (two worlds, the PSM's servo_cp
   through the simulator's arm, the teleop and its channel; the bag): real-time factor per
   engine (what `dvrk-run --all` spends most of its runs on), and the PSM's servo_cp inverse
   kinematics per call, the reference against the compiled core's.

Prints each figure's median over the rounds with the load average beside it: run it on a
quiet machine (uptime's load under 0.5, nothing else running), one core is enough.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dvrk_impedance.control.core import Controller
from dvrk_impedance.experiments import scenarios
from dvrk_impedance.experiments.inprocess import run_inprocess
from dvrk_impedance.model.robot import load

POSE = [0.1, 0.2, 0.1, 0.2, 0.3, 0.1, 0.2]  # an MTM working pose [rad]


def load_average() -> str:
    return "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def period_us(engine: str, cycles: int) -> float:
    """Median [us] of one Controller.update on states moving around the pose."""
    robot = load("mtm")
    c = Controller(robot, {"robot": "mtm", "mode": "impedance", "engine": engine})
    rng = np.random.default_rng(0)
    q0 = np.array(POSE)
    states = [(q0 + 0.05 * rng.standard_normal(7), 0.1 * rng.standard_normal(7))
              for _ in range(cycles)]  # fmt: skip
    c.update(0.0, q0, np.zeros(7), dt=1e-3)
    times = np.empty(cycles)
    clock = time.perf_counter_ns
    for k, (q, v) in enumerate(states):
        t0 = clock()
        c.update(1e-3 * (k + 1), q, v, dt=1e-3)
        times[k] = clock() - t0
    return float(np.median(times)) * 1e-3


def core_period_us(cycles: int) -> float:
    """Median [us] of the compiled period alone (no Python call around it), same pose."""
    from dvrk_impedance.model.robot_terms import _compiled

    robot = load("mtm")
    c = Controller(robot, {"robot": "mtm", "mode": "impedance"})
    q0 = np.array(POSE)
    return _compiled.time_controller_periods(c.compiled_core, q0, np.zeros(7), cycles) * 1e-3


def inprocess_seconds(engine: str, duration: float) -> float:
    """Wall time [s] of one in-process run of disturbance_mtm (bag written)."""
    run = scenarios.plan("disturbance_mtm").runs[0]
    run.duration = duration
    run.events = [e for e in run.events if float(e["at"]) < duration]
    run.controller = {**run.controller, "engine": engine}
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        run_inprocess(run, Path(folder) / "run.mcap")
        return time.perf_counter() - t0


def teleop_seconds(engine: str) -> tuple[float, float]:
    """(simulated, wall) [s] of one in-process run of teleop_contact (bag written)."""
    from dvrk_impedance.experiments.teleop_inprocess import run_teleop

    run = scenarios.plan("teleop_contact").runs[0]
    run.controller = {**run.controller, "engine": engine}
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        run_teleop(run, Path(folder) / "run.mcap")
        return run.duration, time.perf_counter() - t0


def ik_us(engine: str, calls: int = 300) -> float:
    """Median [us] of the PSM's servo_cp inverse kinematics, 1 mm steps of a line."""
    from sim_bridge.motion import CompiledInverseKinematics, inverse_kinematics

    robot = load("psm")
    solve = CompiledInverseKinematics(robot) if engine == "compiled" else inverse_kinematics
    q, T = robot.home.copy(), robot.forward_kinematics(robot.home).copy()
    times = np.empty(calls)
    for k in range(calls):
        T[2, 3] -= 1e-3 * (1 if k % 40 < 20 else -1)
        t0 = time.perf_counter_ns()
        q = solve(robot, T, q)
        times[k] = time.perf_counter_ns() - t0
    return float(np.median(times)) * 1e-3


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cycles", type=int, default=3000)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    args = parser.parse_args(argv)
    print(f"before: {load_average()}")
    figures = {}
    for r in range(args.rounds):
        for engine in ("python", "compiled"):
            figures.setdefault(("period", engine), []).append(period_us(engine, args.cycles))
            if engine == "compiled":
                figures.setdefault(("core", engine), []).append(core_period_us(args.cycles))
            wall = inprocess_seconds(engine, args.duration)
            figures.setdefault(("inprocess", engine), []).append(args.duration / wall)
            if engine == "compiled":  # the same run a fifth as long: loop and fixed costs
                short = args.duration / 5
                loop = (wall - inprocess_seconds(engine, short)) / (args.duration - short)
                figures.setdefault(("loop", engine), []).append(loop * 1e3)  # us per sim ms
                fixed = wall - loop * args.duration
                figures.setdefault(("fixed", engine), []).append(fixed * 1e3)  # ms per run
            simulated, wall = teleop_seconds(engine)
            figures.setdefault(("teleop", engine), []).append(simulated / wall)
            figures.setdefault(("ik", engine), []).append(ik_us(engine))
        print(f"round {r + 1}/{args.rounds}: {load_average()}")
    med = {k: statistics.median(v) for k, v in figures.items()}
    py, cc = med[("period", "python")], med[("period", "compiled")]
    print(f"MTM 6D impedance period (terms + law), median of {args.rounds} medians:")
    print(f"  python {py:.2f} us, compiled {cc:.2f} us, ratio {py / cc:.1f}x  "
          f"(target <= 3 us, >= 8x)  [{load_average()}]")  # fmt: skip
    print(f"  compiled period alone (no Python call): {med[('core', 'compiled')]:.2f} us")
    py, cc = med[("inprocess", "python")], med[("inprocess", "compiled")]
    print(
        f"in-process engine with bags, disturbance_mtm {args.duration} s, median of {args.rounds}:"
    )
    print(f"  python {py:.1f}x, compiled {cc:.1f}x real time, ratio {cc / py:.1f}x  "
          f"(target >= 50x, >= 8x)  [{load_average()}]")  # fmt: skip
    loop, fixed = med[("loop", "compiled")], med[("fixed", "compiled")]
    print(f"  compiled: {loop:.1f} us per simulated ms (periods and bag chunks), {fixed:.0f} ms "
          f"per run whatever its length (50x: {1e3 / 50:.0f} us per simulated ms)")  # fmt: skip
    py, cc = med[("teleop", "python")], med[("teleop", "compiled")]
    print(f"in-process teleoperation with bags, teleop_contact, median of {args.rounds}:")
    print(f"  python {py:.2f}x, compiled {cc:.2f}x real time, ratio {cc / py:.2f}x  "
          f"[{load_average()}]")  # fmt: skip
    py, cc = med[("ik", "python")], med[("ik", "compiled")]
    print(f"  the PSM's servo_cp inverse kinematics: python {py:.1f} us, compiled {cc:.1f} us "
          f"per call, ratio {py / cc:.1f}x")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
