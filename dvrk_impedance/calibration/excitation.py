"""The excitation of a gravity identification: configurations spread over the joint space and
chosen for the regressor's conditioning, and a recorded run that moves the simulated arm to
each with move_jp, holds it until settled, and records its joint states to a bag.

Configurations: a Halton sequence inside the joint limits (scipy.stats.qmc) gives a pool of
candidates; from it N are picked one at a time, each the candidate that most increases the
log-determinant of the base regressor's information matrix (D-optimal, greedy), then ordered
nearest first from home so the moves are short.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import scipy.stats

from dvrk_impedance.bags import BagWriter
from dvrk_impedance.bags.cdr import Template
from dvrk_impedance.calibration.regressor import GravityRegressor, base_parameters, limits_box

POOL = 8  # candidates per configuration picked
JOINT_STATE = "sensor_msgs/msg/JointState"


def configurations(robot, count: int, *, seed: int = 0, margin: float = 0.1) -> np.ndarray:
    """(count, n) joint positions [rad or m] inside the limits (shrunk by `margin` of each
    range), picked for the gravity regressor's conditioning (see the module doc)."""
    if count < 1:
        raise ValueError(f"configurations: count must be >= 1, got {count}")
    lo, hi = limits_box(robot, margin)
    sampler = scipy.stats.qmc.Halton(d=len(lo), seed=seed)
    pool = scipy.stats.qmc.scale(sampler.random(POOL * count), lo, hi)
    Y = GravityRegressor(robot)
    blocks = np.array([Y(q) for q in pool])  # (K, n, p)
    base = base_parameters(blocks.reshape(-1, blocks.shape[2]))
    blocks = blocks[:, :, base.independent]
    blocks /= np.linalg.norm(blocks.reshape(-1, blocks.shape[2]), axis=0) / np.sqrt(len(pool))
    info = 1e-6 * np.eye(base.rank)
    chosen = []
    free = np.ones(len(pool), dtype=bool)
    for _ in range(count):
        inv = np.linalg.inv(info)
        # det(A + Y^T Y) = det(A) det(I + Y A^-1 Y^T): the gain of each candidate, batched.
        gain = np.linalg.slogdet(
            np.eye(blocks.shape[1]) + blocks @ inv @ blocks.transpose(0, 2, 1)
        )[1]
        gain[~free] = -np.inf
        k = int(np.argmax(gain))
        chosen.append(k)
        free[k] = False
        info += blocks[k].T @ blocks[k]
    return _nearest_first(pool[chosen], robot.home)


def _nearest_first(Q, start) -> np.ndarray:
    order, left, here = [], list(range(len(Q))), np.asarray(start, dtype=float)
    while left:
        k = min(left, key=lambda i: float(np.max(np.abs(Q[i] - here))))
        order.append(k)
        left.remove(k)
        here = Q[k]
    return Q[order]


def _joint_state(names, frame_id: str):
    v = SimpleNamespace
    n = len(names)
    msg = v(header=v(stamp=v(sec=0, nanosec=0), frame_id=frame_id), name=list(names),
            position=[0.0] * n, velocity=[0.0] * n, effort=[0.0] * n)  # fmt: skip
    return Template(msg, JOINT_STATE)


def record(
    world,
    arm,
    goals,
    bag_path,
    *,
    arm_name: str,
    hold: float = 2.0,
    rate: float = 100.0,
    timeout: float = 20.0,
    overwrite: bool = False,
) -> dict:
    """Move `arm` (sim_bridge.arm.Arm, enabled and homed) through `goals` (N, n) with move_jp
    in `world` (sim_bridge.world.World), holding each `hold` s after the move ends; record
    `/<arm_name>/measured_js` (the motors' effort) and `setpoint_js` (the commanded one) at
    `rate` Hz to an MCAP bag. Returns the message counts per topic. RuntimeError when the
    world goes unstable or a move does not end within `timeout` s."""
    ns = f"/{arm_name}"
    names = list(world.joint_names)
    measured, setpoint = _joint_state(names, ""), _joint_state(names, "")
    every = max(1, round(1.0 / (rate * world.control_period)))
    hold_steps = round(hold / world.control_period)
    limit_steps = round(timeout / world.control_period)
    with BagWriter(bag_path, overwrite=overwrite) as bag:
        for topic in ("measured_js", "setpoint_js"):
            bag.add_topic(f"{ns}/{topic}", JOINT_STATE)
        bag.add_metadata("dvrk_impedance", {"robot": world.robot.name, "arm": arm_name})
        for goal in np.atleast_2d(goals):
            try:
                arm.move_jp(goal)
            except ValueError as exc:  # the arm's Refused: faulted, or the goal out of limits
                raise RuntimeError(f"excitation: {exc}") from None
            steps, held = 0, 0
            while held < hold_steps:
                q, v, effort = world.measured_js()
                q, v = q.copy(), v.copy()
                t_ns = world.time_ns
                if world.steps % every == 0:
                    bag.write(f"{ns}/measured_js", measured.fill(t_ns, q, v, effort), t_ns)
                tau = arm.update(q, v)
                command, _ = world.check_effort(tau)
                if world.steps % every == 0:
                    q_d, v_d = arm.setpoint_js()
                    bag.write(f"{ns}/setpoint_js", setpoint.fill(t_ns, q_d, v_d, command), t_ns)
                world.set_effort(command)
                if not world.step():
                    raise RuntimeError(f"excitation: {world.instability}")
                arm.outbox.clear()
                steps += 1
                if arm.move is None:
                    held += 1
                elif steps > limit_steps:
                    raise RuntimeError(f"excitation: the move to {goal.tolist()} did not end")
        return dict(bag.message_counts)
