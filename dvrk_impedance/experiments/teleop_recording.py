"""The teleoperation run's bag and its worlds' periods (experiments.teleop_inprocess): per arm
the simulator's state messages in its publishing order, the nodes' answers, each world's
step. Two implementations of one interface: `TeleopBag`, the Python reference (World's own
step and measurements, CDR templates filled in Python), and `CompiledTeleopBag`, the same
periods in the compiled core (`_compiled.record_state`, `step_world`: the same MuJoCo model
and data, the same CDR templates, the records handed to the bag in whole spans). Both record
the same messages in the same order (test/test_compiled.py compares their bags).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from dvrk_impedance.bags.cdr import Template, serialize
from dvrk_impedance.experiments.inprocess import (
    JOINT_STATE,
    POSE,
    TWIST,
    WRENCH,
    _shell,
    compiled_template,
)
from dvrk_impedance.ros.conversions import pose_values

STRING = "std_msgs/msg/String"


class TeleopBag:
    """Fixed-layout messages of one bag, per topic a CDR template rewritten in place; the
    worlds stepped by the Python World (the reference)."""

    def __init__(self, bag):
        self.bag, self.template = bag, {}

    def add(self, topic: str, kind: str, frame: str, names=(), efforts_only=False) -> None:
        msg = _shell(frame, kind, names)
        if efforts_only:  # servo_jf carries efforts only, as the controller sends it
            msg.position = msg.velocity = []
        self.template[topic] = Template(msg, kind)
        self.bag.add_topic(topic, kind)

    def add_state(self, ns: str, frame: str, world) -> None:
        """The state topics of the simulator of `world` under namespace ns."""
        for suffix, kind in (("measured_cp", POSE), ("measured_cv", TWIST)):
            self.add(f"{ns}/{suffix}", kind, frame)
        self.add(f"{ns}/spatial/measured_cf", WRENCH, frame)
        for name in world.objects:
            self.add(f"/sim/{name}/measured_cp", POSE, frame)
        self.add(f"{ns}/measured_js", JOINT_STATE, frame, world.joint_names)

    def message(self, topic: str, t_ns: int, values, stamp_ns=None) -> None:
        """A message of one float64 run (a twist, a wrench, servo_jf's efforts) at t_ns."""
        data = self.template[topic].fill(t_ns if stamp_ns is None else stamp_ns, values)
        self.bag.write(topic, data, t_ns)

    def pose(self, topic: str, t_ns: int, T) -> None:
        """A PoseStamped of T (4, 4), as the nodes write it (conversions.fill_pose)."""
        self.message(topic, t_ns, pose_values(T))

    def text(self, topic: str, t_ns: int, text: str) -> None:
        self.bag.write(topic, serialize(SimpleNamespace(data=text), STRING), t_ns)

    def state(self, ns: str, world, t_ns: int):
        """The simulator's state, recorded in its publishing order (measured_js last):
        (T, q, v, cv, cf), copies."""
        T = world.measured_cp()
        self.pose(f"{ns}/measured_cp", t_ns, T)
        cv = world.measured_cv()
        self.message(f"{ns}/measured_cv", t_ns, cv)
        cf = world.measured_cf()
        self.message(f"{ns}/spatial/measured_cf", t_ns, cf)
        for name, T_obj in world.object_poses().items():
            self.pose(f"/sim/{name}/measured_cp", t_ns, T_obj)
        q, v, effort = world.measured_js()
        q, v = q.copy(), v.copy()
        topic = f"{ns}/measured_js"
        self.bag.write(topic, self.template[topic].fill(t_ns, q, v, effort), t_ns)
        return T, q, v, cv, cf

    def set_applied_wrench(self, world, wrench) -> None:
        world.set_applied_wrench(wrench)

    def step(self, world) -> bool:
        """One control period of `world`; False: it went unstable (reset, `instability`)."""
        return world.step()

    def close(self) -> None:
        """Everything recorded is in the bag."""


class CompiledTeleopBag(TeleopBag):
    """`TeleopBag` with the worlds' periods and the fixed-layout messages in the compiled
    core: records collect in one `_compiled.Recording`, in the order they are made, and go to
    the bag at least every chunk span and before any message written in Python."""

    def __init__(self, bag):
        from dvrk_impedance.model.robot_terms import _compiled

        super().__init__(bag)
        self._c = _compiled
        self.recording = _compiled.Recording()
        self.compiled = {}  # topic -> _compiled.MessageTemplate
        self.worlds = {}  # id(world) -> (world, layout, state, StateTopics, MeasuredState)
        self._span = bag.chunk_span_ns or 200_000_000
        self._due = 0

    def add(self, topic: str, kind: str, frame: str, names=(), efforts_only=False) -> None:
        super().add(topic, kind, frame, names, efforts_only)
        self.compiled[topic] = compiled_template(self.bag, topic, self.template[topic])

    def add_state(self, ns: str, frame: str, world) -> None:
        super().add_state(ns, frame, world)
        c, topic = self._c, self.compiled
        layout, state = c.world_layout(*world.compiled_layout()), c.WorldState()
        world.compiled_state(state)
        topics = c.StateTopics(
            topic[f"{ns}/measured_cp"], topic[f"{ns}/measured_cv"],
            topic[f"{ns}/spatial/measured_cf"],
            [topic[f"/sim/{name}/measured_cp"] for name in world.objects],
            topic[f"{ns}/measured_js"],
        )  # fmt: skip
        self.worlds[id(world)] = (world, layout, state, topics, c.MeasuredState())

    def message(self, topic: str, t_ns: int, values, stamp_ns=None) -> None:
        stamp = t_ns if stamp_ns is None else stamp_ns
        self._c.record_message(self.recording, self.compiled[topic], t_ns, stamp, values)

    def pose(self, topic: str, t_ns: int, T) -> None:
        self._c.record_pose(self.recording, self.compiled[topic], t_ns, t_ns, T)

    def text(self, topic: str, t_ns: int, text: str) -> None:
        self._flush()
        super().text(topic, t_ns, text)

    def state(self, ns: str, world, t_ns: int):
        if t_ns >= self._due:
            self._flush()
            self._due = t_ns + self._span
        _, layout, state, topics, measured = self.worlds[id(world)]
        self._c.record_state(layout, state, topics, self.recording, t_ns, measured)
        return measured.oMtip, measured.q, measured.v, measured.cv, measured.cf

    def set_applied_wrench(self, world, wrench) -> None:
        _, layout, state, _, _ = self.worlds[id(world)]
        self._c.set_applied_wrench(layout, state, np.asarray(wrench, dtype=float))

    def step(self, world) -> bool:
        _, layout, state, _, _ = self.worlds[id(world)]
        stable = self._c.step_world(layout, state)
        world.steps = state.steps  # its clock (time_ns), read every period
        if not stable:
            world.adopt_compiled_state(state)
            world.went_unstable()
        return stable

    def close(self) -> None:
        self._flush()
        for world, _, state, _, _ in self.worlds.values():
            world.adopt_compiled_state(state)

    def _flush(self) -> None:
        if len(self.recording):
            self.bag.write_records(*self.recording.take_records())
