"""Cost of the description's dynamics from Python, and MuJoCo's simulation speed.

Prints microseconds per call of gravity, mass matrix, forward kinematics and Jacobian for the
shipped MTM, KUKA and PSM (median of repeated batches), their sum against the 10 us target for the
MTM, the one-pass `compute` (all terms of a control cycle), and MuJoCo steps per second on one
core against the 40,000 steps/s target.
Run: .venv/bin/python bench/dynamics.py
"""

import time

import mujoco
import numpy as np

from dvrk_impedance.model import mujoco_model
from dvrk_impedance.model.robot import load

TARGET_FOUR_US = 10.0
TARGET_STEPS = 40_000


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


def main():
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


if __name__ == "__main__":
    main()
