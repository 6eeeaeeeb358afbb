"""The compiled robot terms: a `Robot`'s kinematic tree and loop coupling handed to the C++
core (`dvrk_impedance._compiled`, sources in compiled/), which computes what `Robot.compute`
does in one call. The Python `Robot` stays the reference; the two are tested against each
other (test/test_compiled.py).

The tree is passed as Pinocchio built it (`loops.tree_model`: joints, placements, merged
body inertias, armature, gravity) with the end-effector and loop frames, and the coupling:
none (serial), q_full = P q + c (parallelograms), or the loop solve (other loops).
"""

from __future__ import annotations

import numpy as np

from dvrk_impedance.model.robot import Robot

try:
    from dvrk_impedance import _compiled
except ImportError as exc:  # built by the set-up (./dev, pip install ., colcon build)
    raise ImportError(
        f"dvrk_impedance._compiled (the compiled core) is not built: {exc}. Run ./dev (or "
        "pip install . / colcon build) to build it; --engine python selects the reference."
    ) from exc

__all__ = ["compiled_model", "compute_terms", "_compiled"]


def _frame(model, frame_id):
    frame = model.frames[frame_id]
    return int(frame.parentJoint), frame.placement.homogeneous


def _joints(model):
    joints = []
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        kind = jm.shortname()
        if kind not in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            raise ValueError(f"{model.name}: joint {model.names[jid]}: {kind} is not supported")
        inertia = model.inertias[jid]
        joints.append(
            (
                int(model.parents[jid]),
                kind == "JointModelPrismaticUnaligned",
                np.array(jm.extract().axis, dtype=float),
                model.jointPlacements[jid].homogeneous,
                float(inertia.mass),
                np.array(inertia.lever, dtype=float),
                np.array(inertia.inertia, dtype=float),
                model.names[jid],
            )
        )
    return joints


def compiled_model(robot: Robot):
    """The C++ model of a Robot (built once; cached on the robot, shared by its copies)."""
    cached = robot.__dict__.get("_compiled_model")
    if cached is not None:
        return cached
    model, closure = robot.model, robot.closure
    nq = robot.nq_full
    empty_i = np.zeros(0, dtype=np.int32)
    if closure is None:
        coupling, ia, ip, loop_frames = "serial", empty_i, empty_i, []
        P, c, start = np.zeros((0, 0)), np.zeros(0), np.zeros(nq)
    else:
        coupling = "affine" if closure.P is not None else "solved"
        ia, ip = closure.ia.astype(np.int32), closure.ip.astype(np.int32)
        loop_frames = [
            (_frame(closure.model, a), _frame(closure.model, b)) for a, b in closure.frames
        ]
        P = closure.P if closure.P is not None else np.zeros((0, 0))
        c = closure.c if closure.c is not None else np.zeros(0)
        start = closure.q_full0
    result = _compiled.robot_model(
        _joints(model),
        np.array(model.armature, dtype=float),
        np.array(model.gravity.linear, dtype=float),
        _frame(model, robot.ee_frame),
        loop_frames,
        coupling,
        ia,
        ip,
        np.asarray(P, dtype=float),
        np.asarray(c, dtype=float),
        robot._k_full,
        robot._q_eq_full,
        np.asarray(start, dtype=float),
        np.asarray(robot.effort_limits, dtype=float),
        robot.name,
    )
    robot.__dict__["_compiled_model"] = result
    return result


def compute_terms(robot: Robot, q, v, data=None):
    """(data, its terms) at (q, v) by the compiled core; data: a `_compiled.robot_data` to
    reuse (a new one if None). Its g, M, h, c, oMee, J, Jdot_v are `Robot.compute`'s."""
    model = compiled_model(robot)
    data = _compiled.robot_data(model) if data is None else data
    _compiled.compute_terms(model, data, np.asarray(q, dtype=float), np.asarray(v, dtype=float))
    return data
