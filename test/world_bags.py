"""Bags made in-process: a sim_bridge World stepped under a joint PD law, its measured_js (and
optionally the Foxglove topics) written through BagWriter exactly as the simulator does."""

from __future__ import annotations

from types import SimpleNamespace as Msg

import numpy as np

from dvrk_impedance.bags import BagWriter, cdr
from sim_bridge.world import World

HOLD_FREQUENCY = 6.0  # [Hz] of the joint PD, per joint on its own inertia, critically damped


def joint_state(names, q, v, effort, t_ns: int, frame_id: str) -> bytes:
    s = Msg(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
    msg = Msg(
        header=Msg(stamp=s, frame_id=frame_id),
        name=list(names),
        position=q,
        velocity=v,
        effort=effort,
    )
    return cdr.serialize(msg, "sensor_msgs/msg/JointState")


def record(
    path,
    robot,
    *,
    arm: str,
    duration: float,
    move_until: float,
    swing=None,
    scene=None,
    foxglove_rate: float | None = None,
    js_every: int = 1,
):
    """Step a World for `duration` s; the target swings from home by `swing` (n,) [rad]
    (cosine ramp) until `move_until` s, then holds. Returns the World (its final state)."""
    world = World(robot, scene=scene)
    n = world.n
    swing = np.full(n, 0.3) if swing is None else np.asarray(swing, dtype=float)
    home = world.initial_joint_positions.copy()
    inertia = np.diag(robot.mass_matrix(home))
    w = 2.0 * np.pi * HOLD_FREQUENCY
    kp, kd = w * w * inertia, 2.0 * w * inertia
    steps = round(duration / world.control_period)
    frame = f"{arm}_base"
    with BagWriter(path, overwrite=True) as bag:
        topic = f"/{arm}/measured_js"
        bag.add_topic(topic, "sensor_msgs/msg/JointState")
        recorder = None
        if foxglove_rate:
            from dvrk_impedance.viz.foxglove import Recorder

            recorder = Recorder(bag, world, base_frame=frame, rate=foxglove_rate)
        for k in range(steps + 1):
            t = world.time
            q, v, effort = world.measured_js()
            if k % js_every == 0:
                bag.write(
                    topic,
                    joint_state(world.joint_names, q, v, effort, world.time_ns, frame),
                    world.time_ns,
                )
            if recorder is not None:
                recorder.record(world.time_ns)
            s = min(t / move_until, 1.0) if move_until > 0 else 1.0
            q_ref = home + swing * 0.5 * (1.0 - np.cos(np.pi * s))
            world.set_effort(robot.gravity(q) + kp * (q_ref - q) - kd * v)
            if k < steps:
                world.step()
    return world
