"""An arm's recorded signals on one time base, read from a bag: the one reading that
dvrk-analyze, the scenario checks and the figures share (pure: no ROS).

The time base is the arm's ``measured_js`` header stamps (simulated or the arm's clock, s),
else its ``measured_cp`` stamps (a bag with poses only). Every other topic is taken at those
stamps: the sample with that stamp where there is one (of several, the last), else the linear
interpolation of its neighbours, and nothing (NaN, or the given fill) outside its span. A
signal whose topic the bag lacks is NaN (forces: zero) and its ``sources`` entry is None.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dvrk_impedance.bags import Bag, BagError, read_bag
from dvrk_impedance.topics import controller_servo_cf, desired_pose

POSE = "geometry_msgs/msg/PoseStamped"
WRENCH = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"


class TraceError(BagError):
    """The bag lacks what an arm's trace needs (names the file, the arm and the topics)."""


@dataclass
class Trace:
    """A run's recorded signals on the state's time base (header stamps, s)."""

    t: np.ndarray  # (N,) [s]
    q: np.ndarray  # (N, n) [rad] (NaN, n = 0, without measured_js)
    tau: np.ndarray  # (N, n) commanded [N m]
    tip: np.ndarray  # (N, 3) measured tip position [m], base frame
    target: np.ndarray  # (N, 3) desired tip position (setpoint_cp answering the same state)
    push: np.ndarray  # (N, 3) force the simulator applied at the tip [N]
    contact: np.ndarray  # (N, 3) contact force the scene puts on the tip [N]
    tip_velocity: np.ndarray  # (N, 3) [m/s]
    objects: dict  # name -> (N, 3) positions
    peer: Trace | None = None  # teleop: the PSM's trace on the same stamps
    feedback: np.ndarray | None = None  # teleop: (N, 3) feedback force sent to this arm [N]
    sources: dict = field(default_factory=dict)  # signal -> topic it came from, or None

    @property
    def error(self) -> np.ndarray:
        return self.tip - self.target

    @property
    def time(self) -> np.ndarray:
        """Time since the first state [s]."""
        return self.t - self.t[0]

    def span(self, duration: float) -> Trace:
        """The samples stamped within the run's simulated `duration` [s] (stamps from 0): what
        the run simulated, without what the DDS engine's simulator went on recording until it
        was stopped. A verdict is a function of the simulated run alone, on every engine."""
        keep = self.t <= duration + 1e-9
        signals = ("t", "q", "tau", "tip", "target", "push", "contact", "tip_velocity", "feedback")
        return replace(
            self,
            **{k: None if getattr(self, k) is None else getattr(self, k)[keep] for k in signals},
            objects={name: x[keep] for name, x in self.objects.items()},
            peer=None if self.peer is None else self.peer.span(duration),
        )


def sorted_by_stamp(data: Any, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(stamps (N,), values (N, ...)) of a decoded topic, in stamp order."""
    order = np.argsort(data.stamp, kind="stable")
    return data.stamp[order], data[key][order]


def has_messages(bag: Bag, name: str, msg_type: str | None = None) -> bool:
    """The bag holds messages on ``name`` (of ``msg_type``, when given)."""
    info = bag.topics.get(name)
    return bool(info and info.count and (msg_type is None or info.msg_type == msg_type))


def has_wrenches(bag: Bag, name: str) -> bool:
    return has_messages(bag, name, WRENCH)


def find_arms(bag: Bag) -> list[str]:
    """Arm namespaces (without '/') that publish measured_cp at the top level, sorted."""
    arms = []
    for name in bag.topics:
        ns = name[: -len("/measured_cp")] if name.endswith("/measured_cp") else ""
        if ns.count("/") == 1 and ns != "/sim" and has_messages(bag, name, POSE):
            arms.append(ns[1:])
    return sorted(arms)


def at_stamps(stamps_from, values, stamps_to, fill=np.nan) -> np.ndarray:
    """(M, k) ``values`` (N, k) at ``stamps_to`` (M,): the sample with that stamp (matched to the
    microsecond; of several, the last), else interpolated between its neighbours; ``fill``
    outside ``stamps_from``'s span."""
    values = np.asarray(values, dtype=float).reshape(len(stamps_from), -1)
    out = np.full((len(stamps_to), values.shape[1]), fill, dtype=float)
    if len(stamps_from) == 0:
        return out
    order = np.argsort(stamps_from, kind="stable")
    ts, vs = np.asarray(stamps_from, dtype=float)[order], values[order]
    to = np.asarray(stamps_to, dtype=float)
    inside = (to >= ts[0]) & (to <= ts[-1])
    for k in range(vs.shape[1]):
        out[inside, k] = np.interp(to[inside], ts, vs[:, k])
    keys = np.rint(ts * 1e6).astype(np.int64)
    unique, first_reversed = np.unique(keys[::-1], return_index=True)
    last = keys.size - 1 - first_reversed
    wanted = np.rint(to * 1e6).astype(np.int64)
    j = np.minimum(np.searchsorted(unique, wanted), unique.size - 1)
    found = unique[j] == wanted
    out[found] = vs[last[j[found]]]
    return out


def applied_push(bag: Bag, topic: str, t: np.ndarray) -> np.ndarray:
    """(N, 3) push the simulator applied at each stamp of ``t``, held from each message of its
    recorded applied_wrench on (zero before the first)."""
    w = bag.topic(topic)
    # Applied at its stamp when stamped ahead (scheduled), else when it arrived (log time).
    applied = np.maximum(w.stamp, w.t)
    order = np.argsort(applied, kind="stable")
    applied, force = applied[order], w.force[order]
    k = np.searchsorted(applied, t, side="right") - 1
    return np.where((k >= 0)[:, None], force[np.maximum(k, 0)], 0.0)


def read_trace(bag_or_path, arm: str) -> Trace:
    """The signals of arm ``arm`` (namespace without '/') of a bag (path or loaded Bag).

    :raises TraceError: the bag has neither ``/<arm>/measured_js`` nor ``/<arm>/measured_cp``.
    """
    bag = read_bag(bag_or_path)
    ns = f"/{arm}"
    sources: dict[str, str | None] = {}

    def take(signal: str, topic: str | None, msg_type: str) -> str | None:
        sources[signal] = topic if topic and has_messages(bag, topic, msg_type) else None
        return sources[signal]

    js_topic, cp_topic = take("q", f"{ns}/measured_js", JOINT_STATE), f"{ns}/measured_cp"
    if js_topic is None and not has_messages(bag, cp_topic, POSE):
        raise TraceError(
            f"{bag.path}: no messages on {ns}/measured_js or {cp_topic} (is {arm!r} an arm "
            f"of this bag? arms found: {', '.join(find_arms(bag)) or 'none'})"
        )
    if js_topic:
        t, q = sorted_by_stamp(bag.topic(js_topic), "position")
    else:
        t, _ = sorted_by_stamp(bag.topic(cp_topic), "position")
        q = np.full((len(t), 0), np.nan)
    nan3 = np.full((len(t), 3), np.nan)

    def signal(name, topic, msg_type, key, fill=np.nan, default=nan3):
        if take(name, topic, msg_type) is None:
            return default
        data = bag.topic(topic)
        return at_stamps(data.stamp, data[key], t, fill)

    tip = signal("tip", cp_topic, POSE, "position")
    target = signal("target", desired_pose(bag.topics, arm), POSE, "position")
    # A servo_cp-driven arm (a PSM) has no servo_jf.
    tau = signal("tau", f"{ns}/servo_jf", JOINT_STATE, "effort", default=np.full_like(q, np.nan))
    contact = signal("contact", f"{ns}/spatial/measured_cf", WRENCH, "force", 0.0, 0 * nan3)
    velocity = signal("tip_velocity", f"{ns}/measured_cv", "geometry_msgs/msg/TwistStamped",
                      "linear")  # fmt: skip
    push_topic = take("push", f"{ns}/sim/applied_wrench", WRENCH)
    push = applied_push(bag, push_topic, t) if push_topic else np.zeros((len(t), 3))
    objects = {}
    for topic in sorted(bag.topics):
        if topic.startswith("/sim/") and topic.endswith("/measured_cp"):
            obj = bag.topic(topic)
            objects[topic.split("/")[2]] = at_stamps(obj.stamp, obj.position, t)
    return Trace(t, q, tau, tip, target, push, contact, velocity, objects, sources=sources)


def read_teleop_trace(bag_or_path, arm: str, psm: str) -> Trace:
    """The MTM's trace with its PSM's as ``peer`` and the feedback force the MTM was sent."""
    bag = read_bag(bag_or_path)
    tr = read_trace(bag, arm)
    tr.peer = read_trace(bag, psm)
    w = bag.topic(controller_servo_cf(arm))
    tr.feedback = at_stamps(w.stamp, w.force, tr.t, fill=0.0)
    return tr
