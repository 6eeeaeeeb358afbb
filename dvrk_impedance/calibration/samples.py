"""The quasi-static samples of a bag: where the arm held still, its joint positions and the
effort that held it there.

A bag's joint state (ours or a real dVRK arm's: `/<arm>/measured_js`, or `setpoint_js` for the
commanded effort the dVRK's own gravity calibration uses) is cut into still segments: every
joint's speed under `velocity_threshold` for longer than `settle` seconds. The part after
`settle` (the arm settled), less the `trim` before the next move, is one configuration: its
mean position and mean effort. Speeds are
the message's velocity field, or the positions' finite difference when it is empty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dvrk_impedance.bags import BagError, read_bag

DISTINCT = 1e-3  # [rad or m] configurations closer than this on every joint are one


class IdentificationError(ValueError):
    """A bag, option or fit that cannot give an identification; says what is wrong."""


@dataclass
class Samples:
    """Quasi-static configurations of a bag, in the robot's joint order.

    q: (N, n) mean positions [rad or m]; tau: (N, n) mean efforts [N m or N]; count: (N,)
    messages averaged in each; t: (N,) middle of each [s]; messages: joint states read.
    """

    q: np.ndarray
    tau: np.ndarray
    count: np.ndarray
    t: np.ndarray
    messages: int
    topic: str

    @property
    def n_samples(self) -> int:
        return int(self.count.sum())


def joint_states(bag_path, topic: str, joint_names: list[str]):
    """(t (M,) s, q (M, n), v (M, n) or None, effort (M, n)) of `topic`, columns in
    joint_names order. IdentificationError for a missing topic, joints or efforts."""
    try:
        bag = read_bag(bag_path)
        if topic not in bag:
            have = ", ".join(sorted(bag.topics)) or "none"
            raise IdentificationError(f"{bag_path}: no topic {topic} (topics: {have})")
        js = bag.topic(topic)
    except BagError as exc:
        raise IdentificationError(str(exc)) from None
    if js.count == 0:
        raise IdentificationError(f"{bag_path}: {topic} has no messages")
    if "names" not in js:
        raise IdentificationError(f"{bag_path}: {topic} is {js.msg_type}, not a JointState")
    names = list(js.names)
    missing = [n for n in joint_names if n not in names]
    if missing:
        raise IdentificationError(
            f"{bag_path}: {topic} lacks the robot's joints {missing} (it has {names})"
        )
    cols = [names.index(n) for n in joint_names]
    effort = js.effort
    if effort.shape[1] < len(names) or not np.isfinite(effort[:, cols]).any():
        raise IdentificationError(
            f"{bag_path}: {topic} has no efforts (its effort field is empty); identification "
            "needs the torque that held each pose"
        )
    stamp = js.stamp if "stamp" in js and np.any(js.stamp > 0) else js.t
    velocity = js.velocity[:, cols] if js.velocity.shape[1] >= len(names) else None
    return stamp, js.position[:, cols], velocity, effort[:, cols]


def quasi_static(
    bag_path,
    topic: str,
    joint_names: list[str],
    *,
    velocity_threshold: float = 0.01,
    settle: float = 0.5,
    trim: float = 0.2,
) -> Samples:
    """The still, settled configurations of a bag's joint states (see the module doc).

    velocity_threshold: [rad/s or m/s] every joint slower than this is still; settle: [s]
    still time skipped before a configuration's samples count; trim: [s] left out at the end
    of each still segment (the next move starts slower than the threshold, accelerating).
    """
    t, q, v, effort = joint_states(bag_path, topic, joint_names)
    good = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(effort), axis=1)
    t, q, effort = t[good], q[good], effort[good]
    v = v[good] if v is not None else None
    if v is None or not np.all(np.isfinite(v)):
        v = np.gradient(q, t, axis=0) if len(t) > 1 else np.zeros_like(q)
    still = np.all(np.abs(v) < velocity_threshold, axis=1)
    # Segments of consecutive still messages: start where still begins, end where it stops.
    edges = np.diff(np.concatenate(([0], still.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    Q, TAU, count, mid = [], [], [], []
    for a, b in zip(starts, ends, strict=True):
        span = t[a:b]
        keep = np.arange(a, b)[(span >= span[0] + settle) & (span <= span[-1] - trim)]
        if len(keep) == 0:
            continue
        Q.append(q[keep].mean(axis=0))
        TAU.append(effort[keep].mean(axis=0))
        count.append(len(keep))
        mid.append(float(t[keep].mean()))
    n = len(joint_names)
    Q, TAU = np.array(Q).reshape(-1, n), np.array(TAU).reshape(-1, n)
    Q, TAU, count, mid = _distinct(Q, TAU, np.array(count, dtype=int), np.array(mid))
    return Samples(Q, TAU, count, mid, int(len(t)), topic)


def _distinct(Q, TAU, count, mid):
    """Drop configurations within DISTINCT of an earlier one (the same pose held twice)."""
    keep = []
    for k in range(len(Q)):
        if not keep or np.min(np.max(np.abs(Q[keep] - Q[k]), axis=1)) > DISTINCT:
            keep.append(k)
    keep = np.array(keep, dtype=int)
    return Q[keep], TAU[keep], count[keep], mid[keep]
