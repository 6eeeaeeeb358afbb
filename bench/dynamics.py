"""Cost of the description's dynamics from Python, and MuJoCo's simulation speed.

Prints microseconds per call of gravity, mass matrix, forward kinematics and Jacobian for the
shipped MTM, KUKA and PSM (median of repeated batches), their sum against the 10 us target for the
MTM, the one-pass `compute` (all terms of a control cycle), and MuJoCo steps per second on one
core against the 40,000 steps/s target. Then, when AMBF's own arm files are there (`--ambf DIR`,
default ../shared/ambf_models), gravity and `compute` for those whose loops are solved each
cycle (not exact parallelograms), along a smooth 1 kHz trajectory as a control loop calls them.
Run: .venv/bin/python bench/dynamics.py [--ambf DIR]
"""

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np

from dvrk_impedance.model import mujoco_model
from dvrk_impedance.model.robot import load

TARGET_FOUR_US = 10.0
TARGET_STEPS = 40_000
AMBF_MODELS = Path(__file__).resolve().parents[2] / "shared" / "ambf_models"


def per_call_us(fn, qs, repeats=7):
    """Median over `repeats` batches of the mean cost per call [us]."""
    batches = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for q in qs:
            fn(q)
        batches.append((time.perf_counter() - t0) / len(qs) * 1e6)
    return float(np.median(batches))


def steps_per_second(robot, seconds=1.0):
    m = mujoco_model.build(robot.description).compile()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.full_configuration(robot.home)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        mujoco.mj_step(m, d, 1000)
        n += 1000
    return n / (time.perf_counter() - t0)


def solved_loops(folder: Path):
    """gravity and compute [us] per call on AMBF's files with loops solved each cycle."""
    for path in sorted(folder.rglob("*.yaml")):
        try:
            robot = load(path, gravity=(0.0, 0.0, -9.81))
        except Exception:  # noqa: BLE001 - not an arm file (a world, a colour list...)
            continue
        if robot.closure is None or robot.closure.P is not None:
            continue  # serial, or a parallelogram: the mimic path above
        t = np.arange(2000) * 1e-3  # 2 s at 1 kHz, 0.3 rad (or m / 10) at 0.5 Hz
        lo, hi = robot.joint_limits.T
        amplitude = np.minimum(0.3, 0.25 * (hi - lo))
        qs = robot.home + np.outer(np.sin(np.pi * t), amplitude)
        v = np.full(robot.nv, 0.1)
        gravity = per_call_us(robot.gravity, qs, repeats=3)
        compute = per_call_us(lambda q, v=v, robot=robot: robot.compute(q, v), qs, repeats=3)
        print(f"{path.name} (loops solved each cycle):")
        print(f"  {'gravity':<20} {gravity:6.1f} us/call")
        print(
            f"  {'compute (all terms)':<20} {compute:6.1f} us/call ({compute / 10:.0f} % of 1 ms)"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ambf", type=Path, default=AMBF_MODELS, help="AMBF's arm files")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    for name in ("mtm", "kuka", "psm"):
        robot = load(name)
        lo, hi = np.clip(robot.joint_limits.T, -np.pi, np.pi)
        qs = rng.uniform(lo, hi, size=(2000, robot.nv))
        v = rng.normal(size=robot.nv)
        costs = {
            "gravity": per_call_us(robot.gravity, qs),
            "mass_matrix": per_call_us(robot.mass_matrix, qs),
            "forward_kinematics": per_call_us(robot.forward_kinematics, qs),
            "jacobian": per_call_us(robot.jacobian, qs),
        }
        four = sum(costs.values())
        compute = per_call_us(lambda q, v=v, robot=robot: robot.compute(q, v), qs)
        print(f"{name}:")
        for k, c in costs.items():
            print(f"  {k:<20} {c:6.2f} us/call")
        verdict = f"target {TARGET_FOUR_US:.0f} us, ratio {four / TARGET_FOUR_US:.2f}"
        print(f"  {'four together':<20} {four:6.2f} us   ({verdict})")
        print(f"  {'compute (all terms)':<20} {compute:6.2f} us/call")
        sps = steps_per_second(robot)
        print(
            f"  MuJoCo {sps:,.0f} steps/s (target {TARGET_STEPS:,}, ratio {sps / TARGET_STEPS:.2f})"
        )
    if args.ambf.is_dir():
        solved_loops(args.ambf)
    else:
        print(f"(AMBF's files not at {args.ambf}: their solved loops not timed)")


if __name__ == "__main__":
    main()
